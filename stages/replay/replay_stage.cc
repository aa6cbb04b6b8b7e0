#include "stages/replay/replay_stage.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/replay/bddl.h"
#include "stages/replay/entities.h"
#include "stages/replay/frame_filter.h"
#include "stages/replay/hdf5_source.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/render.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kPsnrCapDb = 100.0;
constexpr int kReplaySizeLimit = 1000;  // identical images: PSNR is infinite; JSON needs a number

// Which MuJoCo replayed the episode and which recorded it (as far as the source says), and the
// GL context the views were rendered on. The report warns when the major versions differ.
json SimulatorDoc(const RecordedMujoco& recorded, const Renderer* renderer) {
  json doc = {
      {"mujoco_replayed", mj_versionString()},
      {"mujoco_recorded", recorded.version.empty() ? json(nullptr) : json(recorded.version)},
      {"mujoco_recorded_from", recorded.from.empty() ? json(nullptr) : json(recorded.from)},
      {"renderer", nullptr}};
  if (renderer != nullptr) {
    const GlContextInfo& gl = renderer->gl_context();
    doc["renderer"] = {{"backend", gl.backend},
                       {"platform", gl.platform},
                       {"gl_vendor", gl.gl_vendor},
                       {"gl_renderer", gl.gl_renderer},
                       {"gl_version", gl.gl_version}};
  }
  return doc;
}

// A rendered camera and the source's stored images of it, if any.
struct ViewLayout {
  std::string camera;
  std::string stored_key;  // obs dataset of the source's stored images, "" when none
};

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

// Stored images in upright orientation.
void OrientUpright(ImageStack& s, const std::string& convention) {
  const size_t row = s.width * s.channels;
  const size_t frame = s.height * row;
  for (size_t f = 0; f < s.frames; ++f) {
    uint8_t* img = s.data.data() + f * frame;
    if (convention == "opengl" || convention == "rotate180") {
      for (size_t y = 0; y < s.height / 2; ++y) {
        std::swap_ranges(img + y * row, img + (y + 1) * row, img + (s.height - 1 - y) * row);
      }
    }
    if (convention == "rotate180") {
      for (size_t y = 0; y < s.height; ++y) {
        uint8_t* r = img + y * row;
        for (size_t x = 0; x < s.width / 2; ++x) {
          std::swap_ranges(r + x * s.channels, r + (x + 1) * s.channels,
                           r + (s.width - 1 - x) * s.channels);
        }
      }
    }
  }
}

double Psnr(const uint8_t* a, const uint8_t* b, size_t n) {
  double se = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(a[i]) - static_cast<double>(b[i]);
    se += d * d;
  }
  if (se == 0) return kPsnrCapDb;
  const double mse = se / static_cast<double>(n);
  return std::min(kPsnrCapDb, 10.0 * std::log10(255.0 * 255.0 / mse));
}

double ParseFps(const SourceFile& src) {
  for (const char* key : {"env_info", "env_args", "env_kwargs"}) {
    auto it = src.attributes.find(key);
    if (it == src.attributes.end()) continue;
    json j = json::parse(it->second, nullptr, false);
    if (j.is_discarded()) continue;
    for (const json* node : {&j, j.contains("env_kwargs") ? &j["env_kwargs"] : nullptr}) {
      if (node && node->is_object() && node->contains("control_freq") &&
          (*node)["control_freq"].is_number()) {
        return (*node)["control_freq"].get<double>();
      }
    }
  }
  return 20.0;  // robosuite and LIBERO default control frequency
}

class ReplayStage : public Stage {
 public:
  ReplayStage() {
    info_.name = "replay";
    info_.code_version = kReplayCodeVersion;
    info_.schema_version = kEpisodeSchemaVersion;
    info_.config_keys = {"replay"};
    info_.reads_source = true;
    info_.options_schema = ReplayOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseReplayOptions(LookupDotted(config, "replay")).status();
  }

  Status RunEpisode(EpisodeContext& ctx) override {
    // Episodes of other source kinds (RGB-D folders, for ingest) are not replay's: it writes
    // nothing for them, and later stages read the artifact of whichever root stage wrote one.
    if (ctx.episode.source_config.value("kind", "") != "sim_hdf5") return Status::Ok();
    GP_ASSIGN_OR_RETURN(ReplayOptions options, ParseReplayOptions(ctx.Option("replay")));
    return Replay(ctx, options);
  }

 private:
  Status Replay(EpisodeContext& ctx, const ReplayOptions& opt) const;
  StageInfo info_;
  mutable RendererPool renderers_;
};

Status ReplayStage::Replay(EpisodeContext& ctx, const ReplayOptions& opt) const {
  const EpisodeRef& ep = ctx.episode;
  const std::string path = ep.source_path.string();
  const json& src_cfg = ep.source_config;
  const std::string src_field = "sources." + ep.source_name;
  GP_ASSIGN_OR_RETURN(SourceFile src, OpenSource(path));
  if (ep.item.empty()) {
    return InvalidInput(path + ": holds no demo group under /data (nothing to replay)");
  }
  const std::string demo = ep.item;
  const std::string label = path + " " + demo;
  GP_ASSIGN_OR_RETURN(Matrix states, ReadDemoStates(path, demo));
  GP_ASSIGN_OR_RETURN(Matrix actions, ReadDemoActions(path, demo));
  GP_ASSIGN_OR_RETURN(ModelXml model_xml, ReadDemoModel(path, demo));

  // ---- model
  ModelLoadOptions load;
  for (const auto& root : src_cfg.value("asset_roots", std::vector<std::string>{})) {
    load.asset_roots.push_back((ep.workspace_root / root).lexically_normal().string());
  }
  if (load.asset_roots.empty()) load.asset_roots.push_back(ep.source_path.parent_path().string());
  load.missing_assets = src_cfg.value("missing_assets", "error");
  load.size_limit = kReplaySizeLimit;
  GP_RETURN_IF_ERROR(load.Validate().WithContext(src_field));
  GP_ASSIGN_OR_RETURN(LoadedModel model, LoadModel(model_xml.xml, load, model_xml.origin));
  for (const auto& w : model.warnings()) ctx.sink.Warn(w);
  mjModel* m = model.mutable_model();
  const size_t width = 1 + static_cast<size_t>(m->nq) + static_cast<size_t>(m->nv);
  if (states.cols != width) {
    return InvalidInput(path + ": /data/" + demo + "/states: width " + std::to_string(states.cols) +
                        ", the model needs 1 + nq " + std::to_string(m->nq) + " + nv " +
                        std::to_string(m->nv) + " = " + std::to_string(width));
  }
  m->vis.global.offwidth = opt.width;
  m->vis.global.offheight = opt.height;

  // ---- entities
  std::string instruction = src_cfg.value("instruction", "");
  if (instruction.empty()) instruction = src.instruction;
  std::vector<EntitySpec> specs;
  std::string entities_from;
  const auto listed = src_cfg.value("entities", std::vector<std::string>{});
  if (!listed.empty()) {
    specs = EntitiesFromList(listed);
    entities_from = src_field + ".entities";
  } else if (!src.bddl_content.empty()) {
    GP_ASSIGN_OR_RETURN(BddlTask task, ParseBddl(src.bddl_content, path + ": bddl_file_content"));
    specs = EntitiesFromBddl(task);
    if (instruction.empty()) instruction = task.language;
    entities_from = "bddl";
  } else {
    return InvalidInput(label + ": the source has no BDDL; list its entities in " + src_field +
                        ".entities (robosuite Lift: [cube])");
  }
  std::vector<EndEffectorSpec> ee_specs;
  for (const auto& e : opt.end_effectors)
    ee_specs.push_back({e.name, e.site, e.finger_joints, e.arm, e.thumb_site, e.index_site});
  if (ee_specs.empty()) ee_specs = DefaultEndEffectors(m);
  GP_ASSIGN_OR_RETURN(EntityIndex entities, IndexEntities(m, specs, ee_specs, label));
  for (const auto& w : entities.warnings) ctx.sink.Warn(w);
  const size_t E = entities.num_scene_entities;
  const size_t A = entities.end_effectors.size();

  // ---- cameras
  const std::string convention_cfg = src_cfg.value("image_convention", "auto");
  const std::string convention = convention_cfg != "auto"       ? convention_cfg
                                 : src.image_convention.empty() ? "opengl"
                                                                : src.image_convention;
  auto model_has_camera = [&](const std::string& c) {
    return mj_name2id(m, mjOBJ_CAMERA, c.c_str()) >= 0;
  };
  auto stored_camera_name = [&](const std::string& stored) {
    if (model_has_camera(stored)) return stored;
    if (model_has_camera("robot0_" + stored)) return "robot0_" + stored;  // LIBERO eye_in_hand
    return std::string();
  };
  std::vector<std::string> cameras = src_cfg.value("cameras", std::vector<std::string>{});
  std::string cameras_field = src_field + ".cameras";
  if (cameras.empty()) {
    cameras = opt.cameras;
    cameras_field = "replay.cameras";
  }
  if (cameras.empty()) {
    for (const auto& c : src.cameras) {
      const std::string name = stored_camera_name(c);
      if (!name.empty()) cameras.push_back(name);
    }
    if (cameras.empty() && model_has_camera("agentview")) cameras.emplace_back("agentview");
    if (cameras.empty()) {
      return InvalidInput(label + ": no camera to render: set replay.cameras");
    }
  }
  std::vector<std::string> model_cameras;
  model_cameras.reserve(m->ncam);
  for (int c = 0; c < m->ncam; ++c) model_cameras.emplace_back(mj_id2name(m, mjOBJ_CAMERA, c));
  std::vector<ViewLayout> views;
  for (const auto& c : cameras) {
    if (!model_has_camera(c)) {
      return InvalidInput(cameras_field + ": camera '" + c + "' is not in the model of " + label +
                          " (it has: " + Join(model_cameras) + ")");
    }
    ViewLayout v{c, ""};
    for (size_t k = 0; k < src.cameras.size(); ++k) {
      if (stored_camera_name(src.cameras[k]) == c) v.stored_key = src.camera_obs_keys[k];
    }
    views.push_back(v);
  }
  const size_t V = views.size();

  // ---- success and kept frames
  SuccessEvidence evidence;
  const SourceDemo* demo_info = nullptr;
  for (const auto& d : src.demos) {
    if (d.name == demo) demo_info = &d;
  }
  if (demo_info == nullptr) return NotFound(path + ": /data/" + demo + ": no such demo");
  if (demo_info->has_rewards) {
    GP_ASSIGN_OR_RETURN(evidence.rewards, ReadRewards(path, demo));
  }
  if (demo_info->has_dones) {
    GP_ASSIGN_OR_RETURN(evidence.dones, ReadDones(path, demo));
  }
  auto decided = DecideSuccess(evidence, opt.success_from);
  if (!decided.ok()) return decided.status().WithContext(label + ": replay.success_from");
  const SuccessDecision success = *decided;
  std::vector<int64_t> kept;
  std::string excluded;
  if (opt.drop_unsuccessful && success.success.has_value() && !*success.success) {
    excluded = "unsuccessful (" + success.from + ")";
  } else if (opt.drop_noops) {
    auto k = KeepNonNoopFrames(actions.data, actions.rows, actions.cols, 7, opt.noop_threshold);
    if (!k.ok()) return k.status().WithContext(path + ": /data/" + demo + "/actions");
    kept = *std::move(k);
  } else {
    for (size_t t = 0; t < states.rows; ++t) kept.push_back(static_cast<int64_t>(t));
  }
  const size_t T = kept.size();

  // ---- renderer
  RenderSettings settings;
  if (!opt.geom_groups.empty()) {
    settings.geom_groups.fill(false);
    for (int g : opt.geom_groups) settings.geom_groups[g] = true;
  } else {
    bool visual_group1 = false;
    for (int g = 0; g < m->ngeom && !visual_group1; ++g) {
      visual_group1 =
          m->geom_group[g] == 1 && m->geom_contype[g] == 0 && m->geom_conaffinity[g] == 0;
    }
    settings.geom_groups = {!visual_group1, true, true, false, false, false};
  }
  settings.draw_sites = opt.draw_sites;
  settings.backend = opt.render_backend;
  std::unique_ptr<Renderer> renderer;
  if (T > 0) {
    GP_ASSIGN_OR_RETURN(renderer, renderers_.Acquire(m, settings));
  }
  struct ReturnToPool {
    RendererPool& pool;
    std::unique_ptr<Renderer>& renderer;
    ~ReturnToPool() { pool.Release(std::move(renderer)); }
  } return_to_pool{renderers_, renderer};

  // ---- stored images for the PSNR check
  std::vector<ImageStack> stored(V);
  std::vector<std::string> stored_note(V);
  if (opt.compare_stored_images) {
    for (size_t v = 0; v < V; ++v) {
      if (views[v].stored_key.empty()) continue;
      GP_ASSIGN_OR_RETURN(stored[v], ReadObsImages(path, demo, views[v].stored_key));
      if (stored[v].height != static_cast<size_t>(opt.height) ||
          stored[v].width != static_cast<size_t>(opt.width) || stored[v].channels != 3) {
        stored_note[v] =
            "stored " + std::to_string(stored[v].width) + "x" + std::to_string(stored[v].height) +
            "x" + std::to_string(stored[v].channels) + ", rendered " + std::to_string(opt.width) +
            "x" + std::to_string(opt.height) + "x3: set replay.width/height to compare";
        stored[v] = {};
        continue;
      }
      OrientUpright(stored[v], convention);
    }
  }

  // ---- views file: streamed frame by frame
  const int64_t H = opt.height;
  const int64_t W = opt.width;
  const size_t pixels = static_cast<size_t>(H) * W;
  std::vector<TensorSpec> view_specs;
  for (const auto& v : views) {
    view_specs.push_back({v.camera + "/rgb", DType::kU8, {static_cast<int64_t>(T), H, W, 3}});
    if (opt.depth)
      view_specs.push_back({v.camera + "/depth", DType::kF32, {static_cast<int64_t>(T), H, W}});
    if (opt.segmentation) {
      view_specs.push_back({v.camera + "/instance", DType::kU16, {static_cast<int64_t>(T), H, W}});
    }
  }
  const std::map<std::string, std::string> view_meta = {
      {"schema", "giftprep.episode.views"},
      {"schema_version", "1"},
      {"episode_id", ep.id},
      {"images",
       "upright (row 0 = top); rgb u8 [T,H,W,3]; depth f32 metres along the optical "
       "axis (z-depth); instance u16, 0 = background, else entity index + 1"}};
  GP_ASSIGN_OR_RETURN(
      auto view_writer,
      SafetensorsStreamWriter::Create(ctx.Output("views.safetensors"), view_specs, view_meta));

  // ---- per-frame arrays
  std::vector<double> time(T);
  std::vector<double> world_from_entity(T * E * 7);
  std::vector<double> world_from_ee(T * A * 7);
  std::vector<float> closure(T * A);
  // The recorded gripper command of each arm (robosuite: -1 open .. +1 close, the last of each
  // arm's 7 action values). Finger travel alone cannot tell "half open" from "closed on a 4 cm
  // cube" (the Panda starts half open), so the affordance stage reads both.
  std::vector<float> gripper_command(T * A, std::nanf(""));
  const bool per_arm_actions = actions.cols == 7 * A && A > 0;
  // Dexterous hands: thumb-index fingertip distance (NaN for parallel grippers).
  std::vector<float> fingertip_distance(T * A, std::nanf(""));
  std::vector<uint8_t> contact(T * A * E, 0);
  std::vector<double> cam_from_world(T * V * 12);
  std::vector<double> intrinsics(V * 9, 0);
  std::vector<float> psnr[2] = {std::vector<float>(T * V, std::nanf("")),
                                std::vector<float>(T * V, std::nanf(""))};
  std::vector<int> first_contact_frame(E, -1);
  std::vector<int> first_contact_ee(E, -1);
  std::vector<uint16_t> instance(pixels);
  RenderedView img;
  // The model was compiled with <size njmax/nconmax> capped at kReplaySizeLimit (robosuite
  // declares 5000, which makes MuJoCo size mjData's arena at ~1 GB and zero it for a second, while
  // a replayed state has tens of contacts). Should a frame fill the capped limits (MuJoCo's
  // CONTACTFULL / CNSTRFULL warnings), it is redone with the declared limits (the arena scaled as
  // MuJoCo sizes it, ~njmax²), so no contact is lost.
  const bool capped = model.declared_njmax() > m->njmax || model.declared_nconmax() > m->nconmax;
  bool raised = false;
  std::unique_ptr<mjData, void (*)(mjData*)> data(mj_makeData(m), mj_deleteData);
  if (!data) return Internal(label + ": mj_makeData failed");
  mjData* d = data.get();
  auto forward = [&](const double* s) {
    d->time = s[0];
    mju_copy(d->qpos, s + 1, m->nq);
    mju_copy(d->qvel, s + 1 + m->nq, m->nv);
    mj_forward(m, d);
  };
  auto full = [&]() {
    return d->warning[mjWARN_CONTACTFULL].number > 0 || d->warning[mjWARN_CNSTRFULL].number > 0;
  };
  for (size_t t = 0; t < T; ++t) {
    const auto row = static_cast<size_t>(kept[t]);
    const double* s = states.data.data() + row * states.cols;
    for (size_t i = 0; i < states.cols; ++i) {
      if (!std::isfinite(s[i])) {
        return InvalidInput(path + ": /data/" + demo + "/states: row " + std::to_string(row) +
                            " column " + std::to_string(i) + " is not finite");
      }
    }
    forward(s);
    if (full() && capped && !raised) {
      raised = true;
      // The arena grows as MuJoCo sizes it: with njmax² and with nconmax. -1 (not declared)
      // counts as MuJoCo's defaults, 500 constraints and 100 contacts.
      const int njmax = std::max(m->njmax, model.declared_njmax());
      const int nconmax = std::max(m->nconmax, model.declared_nconmax());
      const double j_scale = static_cast<double>(std::max(njmax, 500)) / std::max(500, m->njmax);
      const double c_scale =
          static_cast<double>(std::max(nconmax, 100)) / std::max(100, m->nconmax);
      m->njmax = njmax;
      m->nconmax = nconmax;
      m->narena = static_cast<size_t>(
          std::min(16e9, static_cast<double>(m->narena) * std::max(j_scale * j_scale, c_scale)));
      data.reset(mj_makeData(m));
      if (!data) return Internal(label + ": mj_makeData failed");
      d = data.get();
      forward(s);
    }
    if (full()) {
      ctx.sink.Warn("frame " + std::to_string(row) +
                    ": MuJoCo's contact or constraint limit is "
                    "full (nconmax " +
                    std::to_string(m->nconmax) + ", njmax " + std::to_string(m->njmax) +
                    "); contacts may be missing");
      d->warning[mjWARN_CONTACTFULL].number = 0;
      d->warning[mjWARN_CNSTRFULL].number = 0;
    }
    time[t] = d->time;
    for (size_t e = 0; e < E; ++e) {
      const auto b = static_cast<size_t>(entities.pose_body[e]);
      double* out = world_from_entity.data() + (t * E + e) * 7;
      mju_copy3(out, d->xpos + 3 * b);
      mju_copy4(out + 3, d->xquat + 4 * b);
    }
    for (size_t a = 0; a < A; ++a) {
      const auto site = static_cast<size_t>(entities.ee_site[a]);
      double* out = world_from_ee.data() + (t * A + a) * 7;
      mju_copy3(out, d->site_xpos + 3 * site);
      mju_mat2Quat(out + 3, d->site_xmat + 9 * site);
      closure[t * A + a] = static_cast<float>(Closure(entities.ee_fingers[a], d->qpos));
      if (per_arm_actions) {
        gripper_command[t * A + a] = static_cast<float>(actions.at(row, 7 * a + 6));
      }
      const auto& tips = entities.ee_fingertips[a];
      if (tips[0] >= 0) {
        fingertip_distance[t * A + a] =
            static_cast<float>(mju_dist3(d->site_xpos + 3 * static_cast<size_t>(tips[0]),
                                         d->site_xpos + 3 * static_cast<size_t>(tips[1])));
      }
    }
    for (int i = 0; i < d->ncon; ++i) {
      const int e1 = entities.geom_entity[d->contact[i].geom1];
      const int e2 = entities.geom_entity[d->contact[i].geom2];
      for (auto [ee, other] : {std::pair{e1, e2}, std::pair{e2, e1}}) {
        if (ee < static_cast<int>(E) || other < 0 || other >= static_cast<int>(E)) continue;
        const size_t a = static_cast<size_t>(ee) - E;
        contact[(t * A + a) * E + other] = 1;
      }
    }
    for (size_t e = 0; e < E; ++e) {
      for (size_t a = 0; a < A && first_contact_frame[e] < 0; ++a) {
        if (contact[(t * A + a) * E + e]) {
          first_contact_frame[e] = static_cast<int>(t);
          first_contact_ee[e] = static_cast<int>(a);
        }
      }
    }
    for (size_t v = 0; v < V; ++v) {
      GP_ASSIGN_OR_RETURN(CameraModel cam, GetCameraModel(m, d, views[v].camera));
      double* cw = cam_from_world.data() + (t * V + v) * 12;
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) cw[r * 4 + c] = cam.cam_from_world_rotation[3 * r + c];
        cw[r * 4 + 3] = cam.cam_from_world_translation[r];
      }
      if (t == 0) {
        double* k = intrinsics.data() + v * 9;
        k[0] = cam.fx, k[2] = cam.cx, k[4] = cam.fy, k[5] = cam.cy, k[8] = 1;
      }
      RenderRequest req{views[v].camera, true, opt.depth, opt.segmentation};
      GP_RETURN_IF_ERROR(renderer->RenderInto(m, d, req, &img));
      const std::string& cname = views[v].camera;
      GP_RETURN_IF_ERROR(
          view_writer->Write(cname + "/rgb", t * pixels * 3, img.rgb.data(), pixels * 3));
      if (opt.depth) {
        GP_RETURN_IF_ERROR(view_writer->Write(cname + "/depth", t * pixels * sizeof(float),
                                              img.depth.data(), pixels * sizeof(float)));
      }
      if (opt.segmentation) {
        for (size_t p = 0; p < pixels; ++p) {
          const int g = img.geom_id[p];
          instance[p] = g < 0 ? 0 : static_cast<uint16_t>(entities.geom_entity[g] + 1);
        }
        GP_RETURN_IF_ERROR(view_writer->Write(cname + "/instance", t * pixels * sizeof(uint16_t),
                                              instance.data(), pixels * sizeof(uint16_t)));
      }
      const ImageStack& st = stored[v];
      for (int o = 0; o < 2; ++o) {
        const size_t srow = row + static_cast<size_t>(o);
        if (st.frames == 0 || srow >= st.frames) continue;
        psnr[o][t * V + v] = static_cast<float>(
            Psnr(img.rgb.data(), st.data.data() + srow * pixels * 3, pixels * 3));
      }
    }
  }
  GP_RETURN_IF_ERROR(view_writer->Finish());

  // ---- stored-image check: the offset (0 or +1) with the higher mean PSNR
  json image_check = json::object();
  std::vector<float> psnr_best(T * V, std::nanf(""));
  for (size_t v = 0; v < V; ++v) {
    json c;
    if (!stored_note[v].empty()) c["skipped"] = stored_note[v];
    if (views[v].stored_key.empty()) c["skipped"] = "the source stores no images of this camera";
    if (!opt.compare_stored_images) c["skipped"] = "replay.compare_stored_images is false";
    double mean[2] = {0, 0};
    size_t n[2] = {0, 0};
    for (int o = 0; o < 2; ++o) {
      for (size_t t = 0; t < T; ++t) {
        const float p = psnr[o][t * V + v];
        if (!std::isnan(p)) mean[o] += p, ++n[o];
      }
      if (n[o]) mean[o] /= static_cast<double>(n[o]);
    }
    if (n[0] + n[1] > 0) {
      const int best = (n[1] > 0 && (n[0] == 0 || mean[1] > mean[0])) ? 1 : 0;
      float lo = std::numeric_limits<float>::infinity();
      for (size_t t = 0; t < T; ++t) {
        psnr_best[t * V + v] = psnr[best][t * V + v];
        if (!std::isnan(psnr[best][t * V + v])) lo = std::min(lo, psnr[best][t * V + v]);
      }
      c = {{"stored_key", views[v].stored_key},
           {"frame_offset", best},
           {"mean_psnr_db", mean[best]},
           {"min_psnr_db", lo},
           {"frames_compared", n[best]},
           {"mean_psnr_db_other_offset", n[1 - best] ? json(mean[1 - best]) : json(nullptr)},
           {"psnr_cap_db", kPsnrCapDb}};
    }
    image_check[views[v].camera] = c;
  }

  // ---- frames file
  const auto Ti = static_cast<int64_t>(T);
  const auto Ei = static_cast<int64_t>(E);
  const auto Ai = static_cast<int64_t>(A);
  const auto Vi = static_cast<int64_t>(V);
  std::vector<TensorView> tensors = {
      MakeTensorView("frame_index", kept, {Ti}),
      MakeTensorView("time", time, {Ti}),
      MakeTensorView("world_from_entity", world_from_entity, {Ti, Ei, 7}),
      MakeTensorView("world_from_ee", world_from_ee, {Ti, Ai, 7}),
      MakeTensorView("closure", closure, {Ti, Ai}),
      MakeTensorView("gripper_command", gripper_command, {Ti, Ai}),
      MakeTensorView("fingertip_distance", fingertip_distance, {Ti, Ai}),
      MakeTensorView("contact", contact, {Ti, Ai, Ei}),
      MakeTensorView("cam_from_world", cam_from_world, {Ti, Vi, 3, 4}),
      MakeTensorView("intrinsics", intrinsics, {Vi, 3, 3}),
      MakeTensorView("psnr", psnr_best, {Ti, Vi})};
  GP_RETURN_IF_ERROR(WriteSafetensors(
      ctx.Output("frames.safetensors"), tensors,
      {{"schema", "giftprep.episode.frames"}, {"schema_version", "1"}, {"episode_id", ep.id}}));

  // ---- episode document
  json doc;
  doc["schema"] = "giftprep.episode";
  doc["schema_version"] = 1;
  doc["episode_id"] = ep.id;
  // Relative to the workspace when inside it, so the artifact (and everything built from it)
  // does not depend on where the workspace lives: two checkouts build identical bytes.
  std::string recorded_path = path;
  if (!ep.workspace_root.empty()) {
    const fs::path rel = ep.source_path.lexically_relative(ep.workspace_root);
    if (!rel.empty() && *rel.begin() != "..") recorded_path = rel.generic_string();
  }
  doc["source"] = {{"path", recorded_path},         {"digest", ctx.source_digest},
                   {"layout", src.layout},          {"demo", demo},
                   {"env", src.env_name},           {"frames", states.rows},
                   {"image_convention", convention}};
  doc["fps"] = ParseFps(src);
  doc["success"] = success.success ? json(*success.success) : json(nullptr);
  doc["success_from"] = success.from;
  doc["excluded"] = excluded.empty() ? json(nullptr) : json(excluded);
  doc["filters"] = {{"drop_unsuccessful", opt.drop_unsuccessful},
                    {"drop_noops", opt.drop_noops},
                    {"noop_threshold", opt.noop_threshold},
                    {"kept_frames", T},
                    {"source_frames", states.rows}};
  doc["instruction"] = instruction;
  doc["entities_from"] = entities_from;
  json ents = json::array();
  for (size_t e = 0; e < entities.entities.size(); ++e) {
    const EntitySpec& s = entities.entities[e];
    json j = {{"name", s.name},         {"kind", s.kind},         {"instance_id", e + 1},
              {"relevant", s.relevant}, {"category", s.category}, {"arm", s.arm},
              {"mesh", nullptr},        {"symmetry", "unknown"}};
    if (e < E) {
      j["pose_body"] = mj_id2name(m, mjOBJ_BODY, entities.pose_body[e]);
      j["first_contact"] =
          first_contact_frame[e] < 0
              ? json(nullptr)
              : json{{"frame", first_contact_frame[e]},
                     {"source_frame", kept[first_contact_frame[e]]},
                     {"end_effector", entities.end_effectors[first_contact_ee[e]].name}};
    }
    ents.push_back(j);
  }
  doc["entities"] = ents;
  json ees = json::array();
  for (size_t a = 0; a < A; ++a) {
    const EndEffectorSpec& s = entities.end_effectors[a];
    ees.push_back({{"name", s.name},
                   {"arm", s.arm},
                   {"site", s.site},
                   {"finger_joints", s.finger_joints},
                   {"thumb_site", s.thumb_site},
                   {"index_site", s.index_site},
                   {"entity_index", entities.ee_entity[a]},
                   {"closure", "0 open .. 1 closed: 1 - mean finger travel from the closed end"}});
  }
  doc["end_effectors"] = ees;
  // The first instruction-relevant entity an end effector touches (a candidate for the affordance
  // anchor).
  json first = nullptr;
  for (size_t t = 0; t < T && first.is_null(); ++t) {
    for (size_t e = 0; e < E && first.is_null(); ++e) {
      if (entities.entities[e].relevant && first_contact_frame[e] == static_cast<int>(t)) {
        first = {{"entity", entities.entities[e].name},
                 {"frame", t},
                 {"source_frame", kept[t]},
                 {"end_effector", entities.end_effectors[first_contact_ee[e]].name}};
      }
    }
  }
  doc["first_contact"] = first;
  json cams = json::array();
  for (size_t v = 0; v < V; ++v) {
    const int id = mj_name2id(m, mjOBJ_CAMERA, views[v].camera.c_str());
    const double* k = intrinsics.data() + v * 9;
    cams.push_back({{"name", views[v].camera},
                    {"width", opt.width},
                    {"height", opt.height},
                    {"fovy_deg", m->cam_fovy[id]},
                    {"K", {{k[0], k[1], k[2]}, {k[3], k[4], k[5]}, {k[6], k[7], k[8]}}},
                    {"moves", m->cam_bodyid[id] != 0 && m->body_mocapid[m->cam_bodyid[id]] < 0},
                    {"image_check", image_check[views[v].camera]}});
  }
  doc["cameras"] = cams;
  doc["model"] = {{"nq", m->nq},
                  {"nv", m->nv},
                  {"declared_njmax", model.declared_njmax()},
                  {"declared_nconmax", model.declared_nconmax()},
                  {"replay_njmax", m->njmax},
                  {"replay_nconmax", m->nconmax},
                  {"dropped_geoms", model.dropped_geoms()},
                  {"warnings", model.warnings()},
                  {"geom_groups_drawn",
                   [&] {
                     json g = json::array();
                     for (int i = 0; i < 6; ++i)
                       if (settings.geom_groups[i]) g.push_back(i);
                     return g;
                   }()},
                  {"sites_drawn", settings.draw_sites}};
  doc["simulator"] = SimulatorDoc(src.recorded_mujoco, renderer.get());
  doc["files"] = {{"frames", "frames.safetensors"}, {"views", "views.safetensors"}};
  doc["conventions"] = {
      {"units", "metres, radians, seconds"},
      {"quaternions", "wxyz (MuJoCo order)"},
      {"world_from_entity", "[T,E,7] x y z qw qx qy qz of the entity's pose body in world"},
      {"world_from_ee", "[T,A,7] grip site in world"},
      {"cam_from_world", "[T,V,3,4] [R|t], OpenCV camera axes (+z forward, y down, x right)"},
      {"intrinsics",
       "K per view, pixel centres at half-integers: f = 0.5*H/tan(fovy*pi/360), cx = W/2, "
       "cy = H/2 for fovy cameras; from focal, sensorsize and principal for MuJoCo 3 intrinsics "
       "cameras (schemas/episode)"},
      {"images", "upright (row 0 = top)"},
      {"frame_index", "row of the source's states for each kept frame"},
      {"instance", "0 background, else entities[i] with instance_id i + 1"}};
  const fs::path doc_path = ctx.Output("episode.json");
  return WriteFileAtomic(doc_path, doc.dump(1) + "\n", doc_path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeReplayStage() { return std::make_unique<ReplayStage>(); }

}  // namespace giftprep::replay

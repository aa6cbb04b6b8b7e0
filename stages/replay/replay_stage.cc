#include "stages/replay/replay_stage.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <utility>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/replay/bddl.h"
#include "stages/replay/demo_reader.h"
#include "stages/replay/entities.h"
#include "stages/replay/frame_filter.h"
#include "stages/replay/hdf5_source.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/render.h"
#include "stages/replay/replay_steps.h"
#include "stages/replay/robocasa_meta.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// <size njmax / nconmax> above this are capped when the model is compiled (raised again for a
// frame that needs more).
constexpr int kReplaySizeLimit = 1000;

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
    info_.schema_version = "episode/" + std::to_string(episode::kEpisodeSchemaVersion);
    info_.config_keys = {"replay"};
    info_.reads_source = true;
    info_.source_kinds = DemoSourceKinds();
    info_.provides_episode = true;
    info_.options_schema = ReplayOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseReplayOptions(LookupDotted(config, "replay")).status();
  }
  std::vector<fs::path> ExtraInputs(const EpisodeRef& episode, const json&) const override {
    return DemoOtherInputs(episode);
  }

  Status RunEpisode(EpisodeContext& ctx) override {
    GP_ASSIGN_OR_RETURN(ReplayOptions options, ParseReplayOptions(ctx.Option("replay")));
    return Replay(ctx, options);
  }

 private:
  Status Replay(EpisodeContext& ctx, const ReplayOptions& opt) const;
  // A missing-assets error told in full once per run: the demos of one file share its model, so
  // a later demo missing the same files gets one line naming the first (and the fix).
  Status ShortenRepeatedMissingAssets(const Status& error, const std::string& label) const;
  StageInfo info_;
  mutable RendererPool renderers_;
  mutable std::mutex missing_mutex_;
  mutable std::map<std::string, std::string> missing_reported_;  // error text after the label
};

Status ReplayStage::ShortenRepeatedMissingAssets(const Status& error,
                                                 const std::string& label) const {
  const std::string& msg = error.message();
  if (error.code() != StatusCode::kInvalidConfig || !msg.starts_with(label + ": ") ||
      msg.find(" asset file(s) missing under the asset roots") == std::string::npos) {
    return error;
  }
  const std::string body = msg.substr(label.size());
  std::string first;
  {
    std::lock_guard<std::mutex> lock(missing_mutex_);
    auto [it, added] = missing_reported_.emplace(body, label);
    if (added) return error;
    first = it->second;
  }
  const std::string count = body.substr(2, body.find(" missing") - 2);  // "7 asset file(s)"
  return InvalidConfig(label + ": the " + count + " missing for " + first +
                       " are missing here too (listed in that error)\n" +
                       body.substr(body.rfind('\n') + 1));
}

// The model of a demo, compiled for rendering at the configured size.
StatusOr<LoadedModel> LoadReplayModel(const EpisodeRef& ep, const ModelXml& xml,
                                      const std::vector<CameraPlacement>& cameras,
                                      const ReplayOptions& opt, OutputSink& sink) {
  ModelLoadOptions load = ReplayModelLoadOptions(ep);
  load.cameras = cameras;
  GP_RETURN_IF_ERROR(load.Validate().WithContext(load.source_field));
  GP_ASSIGN_OR_RETURN(LoadedModel model, LoadModel(xml.xml, load, xml.origin));
  for (const auto& w : model.warnings()) sink.Warn(w);
  mjModel* m = model.mutable_model();
  m->vis.global.offwidth = opt.width;
  m->vis.global.offheight = opt.height;
  return model;
}

// The scene entities and end effectors, from the source entry's list or the embedded BDDL.
struct SceneEntities {
  EntityIndex index;
  std::string instruction;
  std::string entities_from;
};

StatusOr<SceneEntities> ResolveEntities(const EpisodeRef& ep, const SourceFile& src,
                                        const RoboCasaEpisodeMeta* ep_meta, const mjModel* m,
                                        const ReplayOptions& opt, const std::string& label,
                                        OutputSink& sink) {
  const json& src_cfg = ep.source_config();
  const std::string src_field = "sources." + ep.source_name();
  SceneEntities out;
  out.instruction = src_cfg.value("instruction", "");
  if (out.instruction.empty() && ep_meta != nullptr) out.instruction = ep_meta->instruction;
  if (out.instruction.empty()) out.instruction = src.instruction;
  std::vector<EntitySpec> specs;
  const auto listed = src_cfg.value("entities", std::vector<std::string>{});
  if (!listed.empty()) {
    specs = EntitiesFromList(listed);
    out.entities_from = src_field + ".entities";
  } else if (ep_meta != nullptr) {
    specs = ep_meta->entities;
    out.entities_from = "ep_meta";
  } else if (!src.bddl_content.empty()) {
    GP_ASSIGN_OR_RETURN(BddlTask task,
                        ParseBddl(src.bddl_content, src.path + ": bddl_file_content"));
    specs = EntitiesFromBddl(task);
    if (out.instruction.empty()) out.instruction = task.language;
    out.entities_from = "bddl";
  } else if (const std::vector<std::string> free = FreeBodyNames(m); !free.empty()) {
    std::string names;
    for (size_t i = 0; i < free.size() && i < 5; ++i) names += (i ? ", " : "") + free[i];
    if (free.size() > 5) names += ", … (" + std::to_string(free.size()) + " in all)";
    return InvalidConfig(label + ": the source has no BDDL; list its entities in " + src_field +
                         ".entities (the model's free bodies: " + names + ")");
  } else {
    // A scene without objects (robosuite Wipe): nothing moves but the robot, so there is nothing
    // to list; the episode holds the end effectors alone.
    out.entities_from = "none: no BDDL, no " + src_field + ".entities, and no free body";
  }
  std::vector<EndEffectorSpec> ee_specs;
  for (const auto& e : opt.end_effectors)
    ee_specs.push_back({e.name, e.site, e.finger_joints, e.arm, e.thumb_site, e.index_site});
  if (ee_specs.empty()) ee_specs = DefaultEndEffectors(m);
  GP_ASSIGN_OR_RETURN(out.index, IndexEntities(m, specs, ee_specs, label));
  for (const auto& w : out.index.warnings) sink.Warn(w);
  return out;
}

std::vector<std::string> ModelCameras(const mjModel* m) {
  std::vector<std::string> names;
  names.reserve(static_cast<size_t>(m->ncam));
  for (int c = 0; c < m->ncam; ++c) names.emplace_back(mj_id2name(m, mjOBJ_CAMERA, c));
  return names;
}

RenderSettings ChooseRenderSettings(const mjModel* m, const ReplayOptions& opt) {
  bool visual_group1 = false;
  for (int g = 0; g < m->ngeom && !visual_group1; ++g) {
    visual_group1 = m->geom_group[g] == 1 && m->geom_contype[g] == 0 && m->geom_conaffinity[g] == 0;
  }
  RenderSettings settings;
  settings.geom_groups = GeomGroupsToDraw(opt.geom_groups, visual_group1);
  settings.draw_sites = opt.draw_sites;
  settings.rgb_multisamples = opt.rgb_multisamples;
  settings.backend = opt.render_backend;
  return settings;
}

// The source's stored images of each view, upright, for the PSNR check; an empty stack (and a
// note saying why) where there is nothing to compare.
struct StoredViews {
  std::vector<ImageStack> images;
  std::vector<std::string> notes;
};

StoredViews TakeStoredImages(DemoRecord& record, const std::vector<ViewLayout>& views,
                             const ReplayOptions& opt, const std::string& convention) {
  StoredViews out;
  out.images.resize(views.size());
  out.notes.resize(views.size());
  for (size_t v = 0; v < views.size() && opt.compare_stored_images; ++v) {
    auto it = record.stored_images.find(views[v].stored_key);
    if (views[v].stored_key.empty() || it == record.stored_images.end()) continue;
    ImageStack& st = it->second;
    if (st.frames != record.states.rows) {
      // A video cut short (or an obs dataset of another length) is not frame-aligned with the
      // states: comparing its frames to the replay's would measure the misalignment.
      out.notes[v] = "stored " + std::to_string(st.frames) + " frames, the demo has " +
                     std::to_string(record.states.rows) + " states: not compared";
      continue;
    }
    if (st.height != static_cast<size_t>(opt.height) ||
        st.width != static_cast<size_t>(opt.width) || st.channels != 3) {
      out.notes[v] = "stored " + std::to_string(st.width) + "x" + std::to_string(st.height) + "x" +
                     std::to_string(st.channels) + ", rendered " + std::to_string(opt.width) + "x" +
                     std::to_string(opt.height) + "x3: set replay.width/height to compare";
      continue;
    }
    OrientUpright(st, convention);
    out.images[v] = std::move(st);
  }
  return out;
}

// Everything replay records per kept frame (T frames, E scene entities, A end effectors, V
// views), in the layout of frames.safetensors.
struct ReplayedFrames {
  std::vector<double> time;                // [T]
  std::vector<double> world_from_entity;   // [T,E,7]
  std::vector<double> world_from_ee;       // [T,A,7]
  std::vector<float> closure;              // [T,A]
  std::vector<float> gripper_command;      // [T,A]
  std::vector<float> fingertip_distance;   // [T,A]
  std::vector<uint8_t> contact;            // [T,A,E]
  std::vector<double> cam_from_world;      // [T,V,3,4]
  std::vector<double> intrinsics;          // [V,3,3]
  std::array<std::vector<float>, 2> psnr;  // [T,V] at stored-image offsets 0 and 1
  std::vector<int> first_contact_frame;    // [E], -1 = none
  std::vector<int> first_contact_ee;       // [E]

  ReplayedFrames(size_t T, size_t E, size_t A, size_t V)
      : time(T),
        world_from_entity(T * E * 7),
        world_from_ee(T * A * 7),
        closure(T * A),
        gripper_command(T * A, std::nanf("")),
        fingertip_distance(T * A, std::nanf("")),
        contact(T * A * E, 0),
        cam_from_world(T * V * 12),
        intrinsics(V * 9, 0),
        psnr{std::vector<float>(T * V, std::nanf("")), std::vector<float>(T * V, std::nanf(""))},
        first_contact_frame(E, -1),
        first_contact_ee(E, -1) {}
};

// mjData for setting recorded states. The model was compiled with <size njmax/nconmax> capped
// at kReplaySizeLimit (robosuite declares 5000, which makes MuJoCo size mjData's arena at ~1 GB
// and zero it for a second, while a replayed state has tens of contacts). Should a frame fill
// the capped limits (MuJoCo's CONTACTFULL / CNSTRFULL warnings), it is redone with the declared
// limits (the arena scaled as MuJoCo sizes it, ~njmax^2), so no contact is lost.
class StateSetter {
 public:
  StateSetter(LoadedModel& model, std::string label)
      : model_(model), label_(std::move(label)), data_(nullptr, mj_deleteData) {}

  // mj_forward at `state` = [time, qpos, qvel]; warns through `sink` when contacts may be lost.
  [[nodiscard]] StatusOr<mjData*> Forward(const double* state, size_t row, OutputSink& sink) {
    mjModel* m = model_.mutable_model();
    if (!data_) GP_RETURN_IF_ERROR(MakeData());
    SetState(state);
    const bool capped =
        model_.declared_njmax() > m->njmax || model_.declared_nconmax() > m->nconmax;
    if (Full() && capped && !raised_) {
      raised_ = true;
      RaiseLimits();
      GP_RETURN_IF_ERROR(MakeData());
      SetState(state);
    }
    mjData* d = data_.get();
    if (Full()) {
      sink.Warn("frame " + std::to_string(row) +
                ": MuJoCo's contact or constraint limit is full (nconmax " +
                std::to_string(m->nconmax) + ", njmax " + std::to_string(m->njmax) +
                "); contacts may be missing");
      d->warning[mjWARN_CONTACTFULL].number = 0;
      d->warning[mjWARN_CNSTRFULL].number = 0;
    }
    return d;
  }

 private:
  Status MakeData() {
    data_.reset(mj_makeData(model_.mutable_model()));
    if (!data_) return Internal(label_ + ": mj_makeData failed");
    return Status::Ok();
  }
  void SetState(const double* s) {
    const mjModel* m = model_.model();
    mjData* d = data_.get();
    d->time = s[0];
    mju_copy(d->qpos, s + 1, m->nq);
    mju_copy(d->qvel, s + 1 + m->nq, m->nv);
    mj_forward(m, d);
  }
  bool Full() const {
    return data_->warning[mjWARN_CONTACTFULL].number > 0 ||
           data_->warning[mjWARN_CNSTRFULL].number > 0;
  }
  // The arena grows as MuJoCo sizes it: with njmax^2 and with nconmax. -1 (not declared) counts
  // as MuJoCo's defaults, 500 constraints and 100 contacts.
  void RaiseLimits() {
    mjModel* m = model_.mutable_model();
    const int njmax = std::max(m->njmax, model_.declared_njmax());
    const int nconmax = std::max(m->nconmax, model_.declared_nconmax());
    const double j_scale = static_cast<double>(std::max(njmax, 500)) / std::max(500, m->njmax);
    const double c_scale = static_cast<double>(std::max(nconmax, 100)) / std::max(100, m->nconmax);
    m->njmax = njmax;
    m->nconmax = nconmax;
    m->narena = static_cast<size_t>(
        std::min(16e9, static_cast<double>(m->narena) * std::max(j_scale * j_scale, c_scale)));
  }

  LoadedModel& model_;
  std::string label_;
  std::unique_ptr<mjData, void (*)(mjData*)> data_;
  bool raised_ = false;
};

// Poses, closure, command and fingertips of frame t.
void RecordState(const mjData* d, const EntityIndex& entities, const Matrix& actions, size_t row,
                 size_t t, ReplayedFrames& out) {
  const size_t E = entities.num_scene_entities;
  const size_t A = entities.end_effectors.size();
  // The recorded gripper command of each arm (robosuite: -1 open .. +1 close, the last of each
  // arm's 7 action values). Finger travel alone cannot tell "half open" from "closed on a 4 cm
  // cube" (the Panda starts half open), so the affordance stage reads both.
  const bool per_arm_actions = actions.cols == 7 * A && A > 0;
  out.time[t] = d->time;
  for (size_t e = 0; e < E; ++e) {
    const auto b = static_cast<size_t>(entities.pose_body[e]);
    double* pose = out.world_from_entity.data() + (t * E + e) * 7;
    mju_copy3(pose, d->xpos + 3 * b);
    mju_copy4(pose + 3, d->xquat + 4 * b);
  }
  for (size_t a = 0; a < A; ++a) {
    const auto site = static_cast<size_t>(entities.ee_site[a]);
    double* pose = out.world_from_ee.data() + (t * A + a) * 7;
    mju_copy3(pose, d->site_xpos + 3 * site);
    mju_mat2Quat(pose + 3, d->site_xmat + 9 * site);
    out.closure[t * A + a] = static_cast<float>(Closure(entities.ee_fingers[a], d->qpos));
    if (per_arm_actions) {
      out.gripper_command[t * A + a] = static_cast<float>(actions.at(row, 7 * a + 6));
    }
    const auto& tips = entities.ee_fingertips[a];
    if (tips[0] >= 0) {
      out.fingertip_distance[t * A + a] =
          static_cast<float>(mju_dist3(d->site_xpos + 3 * static_cast<size_t>(tips[0]),
                                       d->site_xpos + 3 * static_cast<size_t>(tips[1])));
    }
  }
}

// End effector - entity contacts of frame t (MuJoCo's contact list after mj_forward) and each
// entity's first.
void RecordContacts(const mjData* d, const EntityIndex& entities, size_t t, ReplayedFrames& out) {
  const size_t E = entities.num_scene_entities;
  const size_t A = entities.end_effectors.size();
  for (int i = 0; i < d->ncon; ++i) {
    const int e1 = entities.geom_entity[d->contact[i].geom1];
    const int e2 = entities.geom_entity[d->contact[i].geom2];
    for (auto [ee, other] : {std::pair{e1, e2}, std::pair{e2, e1}}) {
      if (ee < static_cast<int>(E) || other < 0 || other >= static_cast<int>(E)) continue;
      const size_t a = static_cast<size_t>(ee) - E;
      out.contact[(t * A + a) * E + static_cast<size_t>(other)] = 1;
    }
  }
  for (size_t e = 0; e < E; ++e) {
    for (size_t a = 0; a < A && out.first_contact_frame[e] < 0; ++a) {
      if (out.contact[(t * A + a) * E + e]) {
        out.first_contact_frame[e] = static_cast<int>(t);
        out.first_contact_ee[e] = static_cast<int>(a);
      }
    }
  }
}

// What rendering one frame needs besides the simulation state.
struct ViewRendering {
  const std::vector<ViewLayout>& views;
  const StoredViews& stored;
  const EntityIndex& entities;
  const ReplayOptions& opt;
  Renderer& renderer;
  SafetensorsStreamWriter& writer;
};

// Cameras, images and the PSNR against the stored images of frame t (source row `row`).
Status RenderViews(const mjModel* m, mjData* d, size_t row, size_t t, ViewRendering& r,
                   RenderedView& img, std::vector<uint16_t>& instance, ReplayedFrames& out) {
  const size_t V = r.views.size();
  const size_t pixels = static_cast<size_t>(r.opt.height) * static_cast<size_t>(r.opt.width);
  for (size_t v = 0; v < V; ++v) {
    const std::string& cname = r.views[v].camera;
    GP_ASSIGN_OR_RETURN(CameraModel cam, GetCameraModel(m, d, cname));
    double* cw = out.cam_from_world.data() + (t * V + v) * 12;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) cw[i * 4 + j] = cam.cam_from_world_rotation[3 * i + j];
      cw[i * 4 + 3] = cam.cam_from_world_translation[i];
    }
    if (t == 0) {
      double* k = out.intrinsics.data() + v * 9;
      k[0] = cam.fx, k[2] = cam.cx, k[4] = cam.fy, k[5] = cam.cy, k[8] = 1;
    }
    RenderRequest req{cname, true, r.opt.depth, r.opt.segmentation};
    GP_RETURN_IF_ERROR(r.renderer.RenderInto(m, d, req, &img));
    GP_RETURN_IF_ERROR(r.writer.Write(cname + "/rgb", t * pixels * 3, img.rgb.data(), pixels * 3));
    if (r.opt.depth) {
      GP_RETURN_IF_ERROR(r.writer.Write(cname + "/depth", t * pixels * sizeof(float),
                                        img.depth.data(), pixels * sizeof(float)));
    }
    if (r.opt.segmentation) {
      for (size_t p = 0; p < pixels; ++p) {
        const int g = img.geom_id[p];
        instance[p] = g < 0 ? 0 : static_cast<uint16_t>(r.entities.geom_entity[g] + 1);
      }
      GP_RETURN_IF_ERROR(r.writer.Write(cname + "/instance", t * pixels * sizeof(uint16_t),
                                        instance.data(), pixels * sizeof(uint16_t)));
    }
    const ImageStack& st = r.stored.images[v];
    // Offset 1: stored image row - 1 was recorded after the step that led to states[row].
    for (int o = 0; o < 2; ++o) {
      if (row < static_cast<size_t>(o)) continue;
      const size_t srow = row - static_cast<size_t>(o);
      if (st.frames == 0 || srow >= st.frames) continue;
      out.psnr[o][t * V + v] =
          static_cast<float>(Psnr(img.rgb.data(), st.data.data() + srow * pixels * 3, pixels * 3));
    }
  }
  return Status::Ok();
}

StatusOr<std::unique_ptr<SafetensorsStreamWriter>> CreateViewsWriter(
    const fs::path& path, const std::vector<ViewLayout>& views, size_t T, const ReplayOptions& opt,
    const std::string& episode_id) {
  const auto Ti = static_cast<int64_t>(T);
  const int64_t H = opt.height;
  const int64_t W = opt.width;
  std::vector<TensorSpec> specs;
  for (const auto& v : views) {
    specs.push_back({v.camera + "/rgb", DType::kU8, {Ti, H, W, 3}});
    if (opt.depth) specs.push_back({v.camera + "/depth", DType::kF32, {Ti, H, W}});
    if (opt.segmentation) specs.push_back({v.camera + "/instance", DType::kU16, {Ti, H, W}});
  }
  const std::map<std::string, std::string> meta = {
      {"schema", "giftprep.episode.views"},
      {"schema_version", "1"},
      {"episode_id", episode_id},
      {"images",
       "upright (row 0 = top); rgb u8 [T,H,W,3]; depth f32 metres along the optical "
       "axis (z-depth); instance u16, 0 = background, else entity index + 1"}};
  return SafetensorsStreamWriter::Create(path, specs, meta);
}

// The source's actions of the kept rows, as float32: what a policy trained on the episode outputs.
std::vector<float> KeptActions(const Matrix& actions, const std::vector<int64_t>& kept) {
  std::vector<float> out;
  out.reserve(kept.size() * actions.cols);
  for (int64_t row : kept) {
    for (size_t c = 0; c < actions.cols; ++c) {
      out.push_back(static_cast<float>(actions.at(static_cast<size_t>(row), c)));
    }
  }
  return out;
}

Status WriteFrames(const fs::path& path, const ReplayedFrames& f, const std::vector<int64_t>& kept,
                   const Matrix& actions, const std::vector<float>& psnr_best, size_t E, size_t A,
                   size_t V, const std::string& episode_id) {
  const auto Ti = static_cast<int64_t>(kept.size());
  const auto Ei = static_cast<int64_t>(E);
  const auto Ai = static_cast<int64_t>(A);
  const auto Vi = static_cast<int64_t>(V);
  const std::vector<float> kept_actions = KeptActions(actions, kept);
  std::vector<TensorView> tensors = {
      MakeTensorView("frame_index", kept, {Ti}),
      MakeTensorView("time", f.time, {Ti}),
      MakeTensorView("world_from_entity", f.world_from_entity, {Ti, Ei, 7}),
      MakeTensorView("world_from_ee", f.world_from_ee, {Ti, Ai, 7}),
      MakeTensorView("closure", f.closure, {Ti, Ai}),
      MakeTensorView("gripper_command", f.gripper_command, {Ti, Ai}),
      MakeTensorView("fingertip_distance", f.fingertip_distance, {Ti, Ai}),
      MakeTensorView("contact", f.contact, {Ti, Ai, Ei}),
      MakeTensorView("cam_from_world", f.cam_from_world, {Ti, Vi, 3, 4}),
      MakeTensorView("intrinsics", f.intrinsics, {Vi, 3, 3}),
      MakeTensorView("psnr", psnr_best, {Ti, Vi})};
  if (actions.cols > 0) {
    tensors.push_back(
        MakeTensorView("action", kept_actions, {Ti, static_cast<int64_t>(actions.cols)}));
  }
  return WriteSafetensors(
      path, tensors,
      {{"schema", "giftprep.episode.frames"}, {"schema_version", "1"}, {"episode_id", episode_id}});
}

// What the episode document needs from one replay.
struct Replayed {
  const DemoRecord& record;
  const LoadedModel& model;
  const SceneEntities& scene;
  const std::vector<ViewLayout>& views;
  const FrameSelection& selection;
  const ReplayedFrames& frames;
  const ImageCheck& image_check;
  const RenderSettings& settings;
  const Renderer* renderer;
  std::string convention;
};

episode::EpisodeDoc EpisodeDocOf(const EpisodeContext& ctx, const ReplayOptions& opt,
                                 const Replayed& r) {
  const EpisodeRef& ep = ctx.episode;
  const mjModel* m = r.model.model();
  const EntityIndex& entities = r.scene.index;
  const ReplayedFrames& f = r.frames;
  const std::vector<int64_t>& kept = r.selection.kept;
  const size_t T = kept.size();
  const size_t E = entities.num_scene_entities;
  const size_t A = entities.end_effectors.size();
  episode::EpisodeDoc doc;
  doc.episode_id = ep.id;
  doc.source = {episode::WorkspaceRelative(ep.source_path, ep.workspace_root()),
                ctx.source_digest,
                r.record.source.layout,
                ep.item,
                r.record.source.env_name,
                static_cast<int64_t>(r.record.states.rows),
                r.convention};
  doc.fps = ParseFps(r.record.source);
  doc.success = r.selection.success.success;
  doc.success_from = r.selection.success.from;
  if (!r.selection.excluded.empty()) doc.excluded = r.selection.excluded;
  doc.filters = {opt.drop_unsuccessful, opt.drop_noops, opt.noop_threshold, static_cast<int64_t>(T),
                 static_cast<int64_t>(r.record.states.rows)};
  doc.instruction = r.scene.instruction;
  doc.entities_from = r.scene.entities_from;
  for (size_t e = 0; e < entities.entities.size(); ++e) {
    const EntitySpec& s = entities.entities[e];
    episode::EntityDoc d;
    d.name = s.name;
    d.kind = episode::ParseEntityKind(s.kind).value_or(episode::EntityKind::kObject);
    d.instance_id = static_cast<int>(e + 1);
    d.relevant = s.relevant;
    d.category = s.category;
    d.arm = s.arm;
    d.symmetry.type = "unknown";
    if (e < E) {
      if (const char* body = mj_id2name(m, mjOBJ_BODY, entities.pose_body[e])) d.pose_body = body;
      if (!s.part_of.empty()) d.part_of = s.part_of;
      if (!s.mask_rule.empty()) d.mask_rule = s.mask_rule;
      if (f.first_contact_frame[e] >= 0) {
        d.first_contact = episode::ContactDoc{
            f.first_contact_frame[e], kept[static_cast<size_t>(f.first_contact_frame[e])],
            entities.end_effectors[static_cast<size_t>(f.first_contact_ee[e])].name};
      }
    }
    doc.entities.push_back(std::move(d));
  }
  for (size_t a = 0; a < A; ++a) {
    const EndEffectorSpec& s = entities.end_effectors[a];
    doc.end_effectors.push_back({s.name, s.arm, s.thumb_site.empty() ? "parallel" : "dexterous",
                                 s.site, s.finger_joints, s.thumb_site, s.index_site,
                                 entities.ee_entity[a]});
  }
  // The first instruction-relevant entity an end effector touches (a candidate for the affordance
  // anchor).
  for (size_t t = 0; t < T && !doc.first_contact; ++t) {
    for (size_t e = 0; e < E && !doc.first_contact; ++e) {
      if (entities.entities[e].relevant && f.first_contact_frame[e] == static_cast<int>(t)) {
        doc.first_contact = episode::FirstContactDoc{
            entities.entities[e].name,
            {static_cast<int64_t>(t), kept[t],
             entities.end_effectors[static_cast<size_t>(f.first_contact_ee[e])].name}};
      }
    }
  }
  for (size_t v = 0; v < r.views.size(); ++v) {
    const int id = mj_name2id(m, mjOBJ_CAMERA, r.views[v].camera.c_str());
    episode::CameraDoc c;
    c.name = r.views[v].camera;
    c.width = opt.width;
    c.height = opt.height;
    c.fovy_deg = m->cam_fovy[id];
    std::copy_n(f.intrinsics.begin() + static_cast<std::ptrdiff_t>(v * 9), 9, c.K.begin());
    c.pixel_centres = episode::PixelCentres::kHalfInteger;
    c.moves = m->cam_bodyid[id] != 0 && m->body_mocapid[m->cam_bodyid[id]] < 0;
    c.image_check = r.image_check.per_camera[r.views[v].camera];
    doc.cameras.push_back(std::move(c));
  }
  json groups = json::array();
  for (int i = 0; i < 6; ++i) {
    if (r.settings.geom_groups[static_cast<size_t>(i)]) groups.push_back(i);
  }
  doc.model = {{"nq", m->nq},
               {"nv", m->nv},
               {"declared_njmax", r.model.declared_njmax()},
               {"declared_nconmax", r.model.declared_nconmax()},
               {"replay_njmax", m->njmax},
               {"replay_nconmax", m->nconmax},
               {"dropped_geoms", r.model.dropped_geoms()},
               {"warnings", r.model.warnings()},
               {"geom_groups_drawn", groups},
               {"sites_drawn", r.settings.draw_sites}};
  doc.simulator = SimulatorDoc(r.record.source.recorded_mujoco, r.renderer);
  return doc;
}

Status ReplayStage::Replay(EpisodeContext& ctx, const ReplayOptions& opt) const {
  const EpisodeRef& ep = ctx.episode;
  const std::string path = ep.source_path.string();
  const auto source_cameras = ep.source_config().value("cameras", std::vector<std::string>{});
  // Only the rendered cameras' stored images are compared, so only theirs are read.
  const StoredImageRequest stored_images{
      .read = opt.compare_stored_images,
      .rendered = source_cameras.empty() ? opt.cameras : source_cameras};
  GP_ASSIGN_OR_RETURN(DemoRecord record, ReadDemo(ep, stored_images));
  const std::string& demo = ep.item;
  const std::string label = path + " " + demo;
  const SourceFile& src = record.source;
  const Matrix& states = record.states;
  const std::optional<RoboCasaEpisodeMeta>& ep_meta = record.ep_meta;
  if (ep_meta) {
    for (const std::string& w : ep_meta->warnings) ctx.sink.Warn(record.ep_meta_origin + ": " + w);
  }

  StatusOr<LoadedModel> loaded = LoadReplayModel(
      ep, record.model, ep_meta ? ep_meta->cameras : std::vector<CameraPlacement>{}, opt, ctx.sink);
  if (!loaded.ok()) return ShortenRepeatedMissingAssets(loaded.status(), record.model.origin);
  LoadedModel model = std::move(loaded).value();
  mjModel* m = model.mutable_model();
  const size_t width = 1 + static_cast<size_t>(m->nq) + static_cast<size_t>(m->nv);
  if (states.cols != width) {
    return InvalidInput(record.states_origin + ": width " + std::to_string(states.cols) +
                        ", the model needs 1 + nq " + std::to_string(m->nq) + " + nv " +
                        std::to_string(m->nv) + " = " + std::to_string(width));
  }
  GP_ASSIGN_OR_RETURN(SceneEntities scene, ResolveEntities(ep, src, ep_meta ? &*ep_meta : nullptr,
                                                           m, opt, label, ctx.sink));
  const EntityIndex& entities = scene.index;
  const size_t E = entities.num_scene_entities;
  const size_t A = entities.end_effectors.size();

  const std::string convention_cfg = ep.source_config().value("image_convention", "auto");
  const std::string convention = convention_cfg != "auto"       ? convention_cfg
                                 : src.image_convention.empty() ? "opengl"
                                                                : src.image_convention;
  GP_ASSIGN_OR_RETURN(std::vector<ViewLayout> views,
                      ResolveViews(ModelCameras(m), src, source_cameras,
                                   "sources." + ep.source_name(), opt.cameras, label));
  const size_t V = views.size();

  GP_ASSIGN_OR_RETURN(
      FrameSelection selection,
      SelectFrames({record.rewards, record.dones}, record.actions.data, record.actions.rows,
                   record.actions.cols,
                   {opt.success_from, opt.drop_unsuccessful, opt.drop_noops, opt.noop_threshold},
                   label, record.actions_origin));
  const std::vector<int64_t>& kept = selection.kept;
  const size_t T = kept.size();

  const RenderSettings settings = ChooseRenderSettings(m, opt);
  std::unique_ptr<Renderer> renderer;
  if (T > 0) {
    GP_ASSIGN_OR_RETURN(renderer, renderers_.Acquire(m, settings));
  }
  struct ReturnToPool {
    RendererPool& pool;
    std::unique_ptr<Renderer>& renderer;
    ~ReturnToPool() { pool.Release(std::move(renderer)); }
  } return_to_pool{renderers_, renderer};
  const StoredViews stored = TakeStoredImages(record, views, opt, convention);

  GP_ASSIGN_OR_RETURN(auto view_writer,
                      CreateViewsWriter(ctx.Output("views.safetensors"), views, T, opt, ep.id));
  ReplayedFrames frames(T, E, A, V);
  StateSetter setter(model, label);
  RenderedView img;
  std::vector<uint16_t> instance(static_cast<size_t>(opt.height) * static_cast<size_t>(opt.width));
  for (size_t t = 0; t < T; ++t) {
    const auto row = static_cast<size_t>(kept[t]);
    const double* s = states.data.data() + row * states.cols;
    for (size_t i = 0; i < states.cols; ++i) {
      if (!std::isfinite(s[i])) {
        return InvalidInput(record.states_origin + ": row " + std::to_string(row) + " column " +
                            std::to_string(i) + " is not finite");
      }
    }
    GP_ASSIGN_OR_RETURN(mjData * d, setter.Forward(s, row, ctx.sink));
    RecordState(d, entities, record.actions, row, t, frames);
    RecordContacts(d, entities, t, frames);
    ViewRendering rendering{views, stored, entities, opt, *renderer, *view_writer};
    GP_RETURN_IF_ERROR(RenderViews(m, d, row, t, rendering, img, instance, frames));
    ctx.sink.ReportProgress(t + 1, T, "frames");
  }
  GP_RETURN_IF_ERROR(view_writer->Finish());

  const ImageCheck image_check =
      SummarizeImageCheck(frames.psnr, T, views, stored.notes, opt.compare_stored_images);
  GP_RETURN_IF_ERROR(WriteFrames(ctx.Output("frames.safetensors"), frames, kept, record.actions,
                                 image_check.psnr_best, E, A, V, ep.id));
  const Replayed replayed{record, model,       scene,    views,          selection,
                          frames, image_check, settings, renderer.get(), convention};
  return episode::WriteEpisodeDoc(EpisodeDocOf(ctx, opt, replayed), ctx.Output(episode::kDocFile));
}

}  // namespace

ModelLoadOptions ReplayModelLoadOptions(const EpisodeRef& ep) {
  const json& src_cfg = ep.source_config();
  ModelLoadOptions load;
  for (const auto& root : src_cfg.value("asset_roots", std::vector<std::string>{})) {
    load.asset_roots.push_back((ep.workspace_root() / root).lexically_normal().string());
  }
  if (load.asset_roots.empty()) load.asset_roots.push_back(ep.source_path.parent_path().string());
  load.missing_assets = src_cfg.value("missing_assets", "error");
  load.size_limit = kReplaySizeLimit;
  load.source_field = "sources." + ep.source_name();
  return load;
}

std::unique_ptr<Stage> MakeReplayStage() { return std::make_unique<ReplayStage>(); }

}  // namespace giftprep::replay

#include "stages/ingest/ingest_stage.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/json_file.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/episode/pose.h"
#include "stages/ingest/folder_paths.h"
#include "stages/ingest/frame_names.h"
#include "stages/ingest/ingest_options.h"
#include "stages/ingest/masks.h"

namespace giftprep::ingest {
namespace {

namespace fs = std::filesystem;

// Limits checked before anything is sized from a folder's headers: 10^6 frames (nine hours at
// 30 Hz) and 8192 pixels a side (beyond any RGB-D camera), so that a corrupt header cannot make
// the process allocate gigabytes.
constexpr int64_t kMaxFrames = 1'000'000;
constexpr int64_t kMaxImageSide = 8192;
using nlohmann::json;

constexpr const char* kEpisodeSchema = "giftprep.rgbd_episode";

// obj[key] as a string (`fallback` when absent); InvalidInput naming `field` for another type.
StatusOr<std::string> StringField(const json& obj, const char* key, const std::string& fallback,
                                  const std::string& field) {
  if (!obj.is_object() || !obj.contains(key)) return fallback;
  if (!obj[key].is_string()) {
    return InvalidInput(field + "." + key + ": expected a string, got " + obj[key].type_name());
  }
  return obj[key].get<std::string>();
}

// {"translation_m": [..], "rotation_wxyz": [..]} -> isometry; errors name `field`.
StatusOr<Eigen::Isometry3d> ParseTransform(const json& j, const std::string& field) {
  if (!j.is_object() || !j.contains("translation_m") || !j.contains("rotation_wxyz")) {
    return InvalidInput(field + ": expected {translation_m: [x,y,z], rotation_wxyz: [w,x,y,z]}");
  }
  const json& t = j["translation_m"];
  const json& q = j["rotation_wxyz"];
  if (!t.is_array() || t.size() != 3 || !q.is_array() || q.size() != 4) {
    return InvalidInput(field + ": translation_m needs 3 values and rotation_wxyz 4");
  }
  double v[7];
  for (int i = 0; i < 3; ++i) {
    if (!t[i].is_number() || !std::isfinite(t[i].get<double>())) {
      return InvalidInput(field + ".translation_m[" + std::to_string(i) + "] is not finite");
    }
    v[i] = t[i].get<double>();
  }
  for (int i = 0; i < 4; ++i) {
    if (!q[i].is_number() || !std::isfinite(q[i].get<double>())) {
      return InvalidInput(field + ".rotation_wxyz[" + std::to_string(i) + "] is not finite");
    }
    v[3 + i] = q[i].get<double>();
  }
  Eigen::Quaterniond quat(v[3], v[4], v[5], v[6]);
  if (std::abs(quat.norm() - 1.0) > 1e-3) {
    return InvalidInput(field + ".rotation_wxyz: norm " + std::to_string(quat.norm()) +
                        " is not 1 (|norm - 1| must be <= 1e-3)");
  }
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = quat.normalized().toRotationMatrix();
  out.translation() = Eigen::Vector3d(v[0], v[1], v[2]);
  return out;
}

// Everything ingest reads from one folder, parsed and checked.
struct Folder {
  fs::path dir;
  json episode, camera;
  int64_t frames = 0;
  int width = 0, height = 0;
  double depth_scale = 0;
  int depth_invalid = 0;
  std::string rgb_dir, depth_dir;
  FrameNamePattern frame_names;
  std::string camera_name;
  std::array<double, 9> K{};                      // row-major, OpenCV pixel centres
  std::vector<double> distortion;                 // OpenCV coefficients
  std::vector<Eigen::Isometry3d> world_from_cam;  // per frame
  bool camera_moves = false;
  std::vector<std::string> ee_names, ee_arms, ee_grippers;
  std::vector<std::vector<Eigen::Isometry3d>> world_from_ee;  // [frame][ee]
  std::vector<std::vector<float>> closure;                    // [frame][ee]
  std::vector<double> timestamps;
  std::vector<MaskObject> objects;
  std::vector<fs::path> meshes;  // absolute, empty when none
  std::string episode_name, instruction;
  double fps = 20.0;
  json masks = json::object();
};

// obj[key] when it is an object (`fallback` when absent); InvalidInput naming `field` otherwise.
StatusOr<json> ObjectField(const json& obj, const char* key, const std::string& field) {
  if (!obj.contains(key)) return json::object();
  if (!obj[key].is_object()) {
    return InvalidInput(field + "." + key + ": expected an object, got " + obj[key].type_name());
  }
  return obj[key];
}

// episode.json's frame count, image naming and depth storage.
Status ReadFrameLayout(const json& e, const json& source, const std::string& where, Folder& f) {
  if (!e.contains("schema") || e["schema"] != kEpisodeSchema) {
    return InvalidInput(where + ": schema: expected \"" + std::string(kEpisodeSchema) + "\"");
  }
  if (!e.contains("num_frames") || !e["num_frames"].is_number_integer() ||
      e["num_frames"].get<int64_t>() < 1 || e["num_frames"].get<int64_t>() > kMaxFrames) {
    return InvalidInput(where + ": num_frames: expected an integer in 1.." +
                        std::to_string(kMaxFrames));
  }
  f.frames = e["num_frames"].get<int64_t>();
  if (e.contains("frame_name_format") && !e["frame_name_format"].is_string()) {
    return InvalidInput(where + ": frame_name_format: expected a string such as \"%06d.png\"");
  }
  auto names = ParseFrameNamePattern(e.value("frame_name_format", "%06d.png"));
  if (!names.ok()) return names.status().WithContext(where + ": frame_name_format");
  f.frame_names = *std::move(names);
  GP_ASSIGN_OR_RETURN(const json depth, ObjectField(e, "depth", where));
  double scale = 0;
  if (depth.contains("depth_scale") && depth["depth_scale"].is_number()) {
    scale = depth["depth_scale"].get<double>();
  } else if (source.contains("depth_scale") && source["depth_scale"].is_number()) {
    scale = source["depth_scale"].get<double>();
  } else {
    return InvalidInput(where +
                        ": depth.depth_scale is required (metres per stored unit: "
                        "RealSense D435 0.001, D405 0.0001), or set sources[].depth_scale");
  }
  if (!(scale > 0) || !std::isfinite(scale)) {
    return InvalidInput(where + ": depth.depth_scale " + std::to_string(scale) + " must be > 0");
  }
  f.depth_scale = scale;
  if (depth.contains("invalid_value") && !depth["invalid_value"].is_number_integer()) {
    return InvalidInput(where + ": depth.invalid_value: expected an integer");
  }
  f.depth_invalid = depth.value("invalid_value", 0);
  GP_ASSIGN_OR_RETURN(f.depth_dir, StringField(depth, "dir", "depth", where + ": depth"));
  GP_ASSIGN_OR_RETURN(f.rgb_dir,
                      StringField(e.value("rgb", json::object()), "dir", "rgb", where + ": rgb"));
  GP_RETURN_IF_ERROR(PathInFolder(f.dir, f.depth_dir, where + ": depth.dir").status());
  return PathInFolder(f.dir, f.rgb_dir, where + ": rgb.dir").status();
}

// camera.json's size, intrinsics and distortion (`cw` names the file in errors).
Status ReadCameraModel(const json& c, const std::string& cw, Folder& f) {
  if (!c.value("width", json()).is_number_integer() ||
      !c.value("height", json()).is_number_integer()) {
    return InvalidInput(cw + ": width and height must be integers");
  }
  const int64_t width = c["width"].get<int64_t>();
  const int64_t height = c["height"].get<int64_t>();
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide) {
    return InvalidInput(cw + ": width and height must be in 1.." + std::to_string(kMaxImageSide) +
                        ", got " + std::to_string(width) + "x" + std::to_string(height));
  }
  f.width = static_cast<int>(width);
  f.height = static_cast<int>(height);
  const json in = c.value("intrinsics", json::object());
  for (const char* k : {"fx", "fy", "cx", "cy"}) {
    if (!in.contains(k) || !in[k].is_number() || !std::isfinite(in[k].get<double>())) {
      return InvalidInput(cw + ": intrinsics." + k + " must be a finite number");
    }
  }
  if (!(in["fx"].get<double>() > 0 && in["fy"].get<double>() > 0)) {
    return InvalidInput(cw + ": intrinsics.fx and fy must be > 0");
  }
  f.K = {in["fx"].get<double>(),
         0,
         in["cx"].get<double>(),
         0,
         in["fy"].get<double>(),
         in["cy"].get<double>(),
         0,
         0,
         1};
  GP_ASSIGN_OR_RETURN(const json distortion, ObjectField(c, "distortion", cw));
  const json coeffs = distortion.value("coeffs", json::array());
  const size_t nd = coeffs.is_array() ? coeffs.size() : 1;
  if (nd != 0 && nd != 4 && nd != 5 && nd != 8 && nd != 12 && nd != 14) {
    return InvalidInput(cw + ": distortion.coeffs has " + std::to_string(nd) +
                        " values (OpenCV takes 4, 5, 8, 12 or 14)");
  }
  for (const json& d : coeffs) {
    if (!d.is_number() || !std::isfinite(d.get<double>())) {
      return InvalidInput(cw + ": distortion.coeffs: every value must be a finite number");
    }
    f.distortion.push_back(d.get<double>());
  }
  return Status::Ok();
}

// The JSON lines of `path`, each `{"frame": n, ...}` with n counting from 0, one per frame.
StatusOr<std::vector<json>> ReadFrameLines(const fs::path& path, int64_t frames,
                                           const std::string& missing_note) {
  std::ifstream in(path);
  if (!in) return NotFound(path.string() + ": missing (" + missing_note + ")");
  std::vector<json> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const auto n = static_cast<int64_t>(out.size());
    json j = json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object() || j.value("frame", json(-1)) != json(n)) {
      return InvalidInput(path.string() + ": line " + std::to_string(n + 1) +
                          ": expected a JSON line with \"frame\": " + std::to_string(n));
    }
    if (n >= frames) {
      return InvalidInput(path.string() + ": more lines than num_frames " + std::to_string(frames));
    }
    out.push_back(std::move(j));
  }
  if (static_cast<int64_t>(out.size()) != frames) {
    return InvalidInput(path.string() + ": " + std::to_string(out.size()) +
                        " lines for num_frames " + std::to_string(frames));
  }
  return out;
}

// camera.json's extrinsics: one pose, or one per frame from a JSON-lines file.
Status ReadExtrinsics(const json& c, const std::string& cw, Folder& f) {
  GP_ASSIGN_OR_RETURN(const json ext, ObjectField(c, "extrinsics", cw));
  const json mode_json = ext.value("mode", json(""));
  const std::string mode = mode_json.is_string() ? mode_json.get<std::string>() : "";
  if (mode == "static") {
    GP_ASSIGN_OR_RETURN(Eigen::Isometry3d w, ParseTransform(ext.value("world_from_cam", json()),
                                                            cw + ": extrinsics.world_from_cam"));
    f.world_from_cam.assign(static_cast<size_t>(f.frames), w);
    return Status::Ok();
  }
  if (mode != "per_frame") {
    return InvalidInput(cw + ": extrinsics.mode: '" + mode + "' is not static or per_frame");
  }
  f.camera_moves = true;
  GP_ASSIGN_OR_RETURN(const std::string ext_name,
                      StringField(ext, "file", "extrinsics.jsonl", cw + ": extrinsics"));
  GP_ASSIGN_OR_RETURN(const fs::path path, FileInFolder(f.dir, ext_name, cw + ": extrinsics.file"));
  GP_ASSIGN_OR_RETURN(const std::vector<json> lines,
                      ReadFrameLines(path, f.frames, "camera.json extrinsics.mode = per_frame"));
  for (size_t n = 0; n < lines.size(); ++n) {
    GP_ASSIGN_OR_RETURN(
        Eigen::Isometry3d w,
        ParseTransform(lines[n].value("world_from_cam", json()),
                       path.string() + ": line " + std::to_string(n + 1) + ": world_from_cam"));
    f.world_from_cam.push_back(w);
  }
  return Status::Ok();
}

// The end effectors (episode.json) and their per-frame poses and closure (robot.jsonl).
Status ReadRobot(const json& e, const std::string& where, Folder& f) {
  const json ees = e.value("end_effectors", json::array());
  for (size_t a = 0; ees.is_array() && a < ees.size(); ++a) {
    const std::string field = where + ": end_effectors[" + std::to_string(a) + "]";
    GP_ASSIGN_OR_RETURN(std::string name, StringField(ees[a], "name", "", field));
    if (!ees[a].is_object() || name.empty()) {
      return InvalidInput(field + ": expected {\"name\": ..., \"arm\": ..., \"gripper\": ...}");
    }
    GP_ASSIGN_OR_RETURN(std::string arm, StringField(ees[a], "arm", "right", field));
    GP_ASSIGN_OR_RETURN(std::string gripper, StringField(ees[a], "gripper", "parallel", field));
    f.ee_names.push_back(std::move(name));
    f.ee_arms.push_back(std::move(arm));
    f.ee_grippers.push_back(std::move(gripper));
  }
  if (f.ee_names.empty()) return InvalidInput(where + ": end_effectors: at least one is needed");
  GP_ASSIGN_OR_RETURN(const std::string robot_name, StringField(e, "robot", "robot.jsonl", where));
  GP_ASSIGN_OR_RETURN(const fs::path robot_path,
                      FileInFolder(f.dir, robot_name, where + ": robot"));
  GP_ASSIGN_OR_RETURN(const std::vector<json> lines,
                      ReadFrameLines(robot_path, f.frames, "episode.json robot"));
  const double rate = f.fps;
  for (size_t n = 0; n < lines.size(); ++n) {
    const json& j = lines[n];
    const std::string lw = robot_path.string() + ": frame " + std::to_string(n);
    const json ts = j.value("timestamp_s", json(static_cast<double>(n) / rate));
    if (!ts.is_number()) return InvalidInput(lw + ": timestamp_s: expected a number");
    f.timestamps.push_back(ts.get<double>());
    std::vector<Eigen::Isometry3d> poses;
    std::vector<float> closures;
    const json all = j.value("end_effectors", json::object());
    for (const std::string& name : f.ee_names) {
      const json ee = all.is_object() ? all.value(name, json()) : json();
      const std::string ew = lw + " end_effectors['" + name + "']";
      if (!ee.is_object()) return InvalidInput(ew + " is missing");
      GP_ASSIGN_OR_RETURN(Eigen::Isometry3d p,
                          ParseTransform(ee.value("world_from_ee", json()), ew + ".world_from_ee"));
      const json g = ee.value("gripper_closure", json(-1.0));
      if (!g.is_number() || !(g.get<double>() >= 0 && g.get<double>() <= 1)) {
        return InvalidInput(ew + ".gripper_closure must be in [0, 1]");
      }
      poses.push_back(p);
      closures.push_back(static_cast<float>(g.get<double>()));
    }
    f.world_from_ee.push_back(std::move(poses));
    f.closure.push_back(std::move(closures));
  }
  return Status::Ok();
}

// episode.json's objects: names, mask ids and meshes (kept as JSON too, for their role hints,
// kinds and symmetries).
Status ReadObjects(const json& e, const std::string& where, Folder& f) {
  const json objects = e.value("objects", json::array());
  if (!objects.is_array()) return InvalidInput(where + ": objects: expected a list");
  for (size_t i = 0; i < objects.size(); ++i) {
    const json& o = objects[i];
    const std::string field = where + ": objects[" + std::to_string(i) + "]";
    if (!o.is_object() || !o.contains("name") || !o["name"].is_string() || !o.contains("id") ||
        !o["id"].is_number_integer()) {
      return InvalidInput(field + ": every object needs a name (string) and an id in 1..65535");
    }
    const int64_t id = o["id"].get<int64_t>();
    if (o["name"].get<std::string>().empty() || id < 1 || id > 65535) {
      return InvalidInput(field + ": every object needs a name and an id in 1..65535");
    }
    for (const char* key : {"kind", "arm"}) {
      if (o.contains(key) && !o[key].is_string() && !o[key].is_null()) {
        return InvalidInput(field + "." + key + ": expected a string");
      }
    }
    f.objects.push_back(MaskObject{o["name"].get<std::string>(), static_cast<int>(id)});
    fs::path mesh;
    if (o.contains("mesh") && o["mesh"].is_object()) {
      GP_ASSIGN_OR_RETURN(const std::string mesh_name,
                          StringField(o["mesh"], "path", "", field + ".mesh"));
      GP_ASSIGN_OR_RETURN(mesh, FileInFolder(f.dir, mesh_name, field + ".mesh.path"));
    }
    f.meshes.push_back(mesh);
  }
  if (f.objects.empty()) return InvalidInput(where + ": objects: at least one is needed");
  return Status::Ok();
}

// Every frame has its colour and depth image; a count mismatch is named up front.
Status CheckFrameImages(const Folder& f) {
  for (const auto& [dir, what] : {std::pair{f.rgb_dir, "rgb"}, std::pair{f.depth_dir, "depth"}}) {
    for (int64_t t = 0; t < f.frames; ++t) {
      const fs::path p = f.dir / dir / f.frame_names.Name(t);
      // A regular file: a device (a symlink to /dev/zero, say) would hang the image reader.
      if (fs::exists(p) && !fs::is_regular_file(p)) {
        return InvalidInput(p.string() + ": " + what + " image is not a regular file");
      }
      if (!fs::exists(p)) {
        return InvalidInput(p.string() + " is missing: " + what +
                            " must have one image per frame (num_frames " +
                            std::to_string(f.frames) + ")");
      }
    }
  }
  return Status::Ok();
}

// episode.json's free text, rate and mask description, checked here so that the artifact is never
// half written when one of them has the wrong type.
Status ReadDescription(const json& e, const std::string& where, Folder& f) {
  GP_ASSIGN_OR_RETURN(f.episode_name, StringField(e, "episode_name", "", where));
  GP_ASSIGN_OR_RETURN(f.instruction, StringField(e, "instruction", "", where));
  if (e.contains("fps")) {
    if (!e["fps"].is_number() || !(e["fps"].get<double>() > 0) ||
        !std::isfinite(e["fps"].get<double>())) {
      return InvalidInput(where + ": fps: expected a number > 0, got " + e["fps"].dump());
    }
    f.fps = e["fps"].get<double>();
  }
  GP_ASSIGN_OR_RETURN(f.masks, ObjectField(e, "masks", where));
  return Status::Ok();
}

StatusOr<Folder> ReadFolder(const fs::path& episode_json, const json& source) {
  Folder f;
  f.dir = episode_json.parent_path();
  const std::string where = episode_json.string();
  GP_ASSIGN_OR_RETURN(f.episode, ReadJsonFile(episode_json));
  const json& e = f.episode;
  if (!e.is_object()) return InvalidInput(where + ": expected a JSON object");
  GP_RETURN_IF_ERROR(ReadFrameLayout(e, source, where, f));
  GP_RETURN_IF_ERROR(ReadDescription(e, where, f));
  GP_ASSIGN_OR_RETURN(const std::string camera_name,
                      StringField(e, "camera", "camera.json", where));
  GP_ASSIGN_OR_RETURN(const fs::path camera_path,
                      FileInFolder(f.dir, camera_name, where + ": camera"));
  GP_ASSIGN_OR_RETURN(f.camera, ReadJsonFile(camera_path));
  if (!f.camera.is_object()) return InvalidInput(camera_path.string() + ": expected an object");
  GP_ASSIGN_OR_RETURN(f.camera_name, StringField(f.camera, "name", "camera", camera_path.string()));
  GP_RETURN_IF_ERROR(ReadCameraModel(f.camera, camera_path.string(), f));
  GP_RETURN_IF_ERROR(ReadExtrinsics(f.camera, camera_path.string(), f));
  GP_RETURN_IF_ERROR(ReadRobot(e, where, f));
  GP_RETURN_IF_ERROR(ReadObjects(e, where, f));
  GP_RETURN_IF_ERROR(CheckFrameImages(f));
  return f;
}

// The role hints that make an object instruction-relevant.
bool Relevant(const json& object) {
  for (const json& h : object.value("role_hints", json::array())) {
    if (h == "instruction_relevant" || h == "anchor" || h == "target") return true;
  }
  return false;
}

class RgbdSourceAdapter : public SourceAdapter {
 public:
  std::string Kind() const override { return "rgbd_episode"; }
  json ExtraProperties() const override {
    return {{"depth_scale",
             {{"type", "number"},
              {"exclusiveMinimum", 0},
              {"description",
               "Metres per depth unit for folders whose episode.json has none "
               "(RealSense D435 0.001, D405 0.0001)."}}},
            {"instruction",
             {{"type", "string"},
              {"default", ""},
              {"description", "Instruction for folders that store none (overrides theirs)."}}}};
  }
  StatusOr<std::vector<EpisodeRef>> List(const json& source, const fs::path& path,
                                         const std::string& field) const override {
    const std::string name = source["name"].get<std::string>();
    std::error_code ec;
    if (!fs::is_directory(path, ec))
      return NotFound(field + ".path: " + path.string() + " is not a folder");
    std::vector<fs::path> found;
    if (fs::exists(path / "episode.json")) found.push_back(path / "episode.json");
    ec = ForEachEntryBelow(path, [&](const fs::directory_entry& e) {
      if (!e.is_directory() || !fs::exists(e.path() / "episode.json")) return true;
      found.push_back(e.path() / "episode.json");
      return false;  // an episode's own folders hold no episodes
    });
    if (ec) return IoError(field + ".path: " + path.string() + ": cannot list: " + ec.message());
    std::sort(found.begin(), found.end());
    std::vector<EpisodeRef> out;
    for (const fs::path& file : found) {
      const fs::path rel = file.parent_path().lexically_relative(path);
      const std::string id = rel == "." ? name : name + "/" + rel.generic_string();
      out.push_back({id, file, "", nullptr});
    }
    return out;
  }

  std::optional<Detection> Detect(const fs::path& folder) const override {
    auto listed = List({{"name", "detect"}}, folder, "detect");
    if (!listed.ok() || listed->empty()) return std::nullopt;
    return Detection{listed->size(), "",
                     std::to_string(listed->size()) + " RGB-D episode folder(s) (episode.json)"};
  }
};

class IngestStage : public Stage {
 public:
  IngestStage() {
    info_.name = "ingest";
    info_.code_version = kIngestCodeVersion;
    info_.schema_version = "episode/" + std::to_string(episode::kEpisodeSchemaVersion);
    info_.config_keys = {"ingest"};
    info_.reads_source = true;
    info_.source_kinds = {"rgbd_episode"};
    info_.provides_episode = true;
    info_.options_schema = IngestOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  // Every file of the folder it reads: editing a mask or a depth image reruns the episode.
  std::vector<fs::path> ExtraInputs(const EpisodeRef& episode, const json&) const override {
    std::vector<fs::path> files;
    std::error_code ec;
    const fs::path dir = episode.source_path.parent_path();
    for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::end(it);
         it.increment(ec)) {
      const fs::path rel = it->path().lexically_relative(dir);
      if (it->is_directory() && rel == "ground_truth") {
        it.disable_recursion_pending();  // the sample world's answers are not an input
        continue;
      }
      if (it->is_regular_file() && it->path() != episode.source_path) files.push_back(it->path());
    }
    std::sort(files.begin(), files.end());
    return files;
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  StageInfo info_;
};

// One recorded object as a scene entity; instance_id and visible_frames are the caller's.
// Without role hints, every non-fixture object is taken as relevant.
StatusOr<episode::EntityDoc> ObjectEntity(const json& object, const MaskObject& mask_object,
                                          const fs::path& mesh, bool any_relevant,
                                          const fs::path& workspace_root,
                                          const std::string& field) {
  episode::EntityDoc d;
  d.name = mask_object.name;
  const std::string kind = object.contains("kind") && object["kind"].is_string()
                               ? object["kind"].get<std::string>()
                               : "object";
  d.kind = episode::ParseEntityKind(kind).value_or(episode::EntityKind::kObject);
  d.mask_id = mask_object.id;
  d.relevant = any_relevant ? Relevant(object) : kind != "fixture";
  if (object.contains("arm") && object["arm"].is_string()) d.arm = object["arm"];
  if (!mesh.empty()) {
    d.mesh = episode::WorkspaceRelative(mesh, workspace_root);
    // A changed mesh must change the artifact, so object_poses reruns.
    if (auto digest = HashFile(mesh); digest.ok()) d.mesh_digest = *digest;
  }
  GP_ASSIGN_OR_RETURN(
      d.symmetry, episode::ParseSymmetry(object.value("symmetry", json()), field + ".symmetry"));
  for (const json& hint : object.value("role_hints", json::array())) {
    if (hint.is_string()) d.role_hints.push_back(hint.get<std::string>());
  }
  return d;
}

// What converting the images of a recording found, for the episode document.
struct ImageStats {
  std::vector<int64_t> visible_frames;  // per object: frames where its mask shows it
  int64_t depth_holes = 0;              // pixels with the depth's invalid value
};

// One frame's colour image as upright RGB (OpenCV reads BGR).
Status ReadRgb(const fs::path& path, int64_t W, int64_t H, std::vector<uint8_t>& rgb) {
  const cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
  if (bgr.empty()) return InvalidInput(path.string() + ": not a readable colour image");
  if (bgr.cols != W || bgr.rows != H) {
    return InvalidInput(path.string() + ": size " + std::to_string(bgr.cols) + "x" +
                        std::to_string(bgr.rows) + " differs from camera.json " +
                        std::to_string(W) + "x" + std::to_string(H));
  }
  for (int64_t y = 0; y < H; ++y) {
    const auto* row = bgr.ptr<uint8_t>(static_cast<int>(y));
    for (int64_t x = 0; x < W; ++x) {
      const size_t p = static_cast<size_t>(y * W + x) * 3;
      rgb[p] = row[x * 3 + 2];
      rgb[p + 1] = row[x * 3 + 1];
      rgb[p + 2] = row[x * 3];
    }
  }
  return Status::Ok();
}

// One frame's 16-bit depth PNG in metres, NaN at holes; returns the number of holes.
StatusOr<int64_t> ReadDepth(const fs::path& path, const Folder& f, std::vector<float>& depth) {
  const int64_t H = f.height, W = f.width;
  const cv::Mat d = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (d.empty() || d.type() != CV_16UC1) {
    return InvalidInput(path.string() + ": depth must be a 16-bit single-channel PNG");
  }
  if (d.cols != W || d.rows != H) {
    return InvalidInput(path.string() + ": size " + std::to_string(d.cols) + "x" +
                        std::to_string(d.rows) + " differs from camera.json " + std::to_string(W) +
                        "x" + std::to_string(H));
  }
  int64_t holes = 0;
  for (int64_t y = 0; y < H; ++y) {
    const auto* row = d.ptr<uint16_t>(static_cast<int>(y));
    for (int64_t x = 0; x < W; ++x) {
      const uint16_t v = row[x];
      const bool hole = v == f.depth_invalid;
      holes += hole;
      depth[static_cast<size_t>(y * W + x)] =
          hole ? std::nanf("") : static_cast<float>(v * f.depth_scale);
    }
  }
  return holes;
}

// views.safetensors: RGB, depth in metres and instance ids (the mask id remapped to the entity's
// instance id, entity index + 1, as replay numbers entities), frame by frame.
StatusOr<ImageStats> WriteViews(const fs::path& path, const Folder& f, MaskReader& masks,
                                const std::string& episode_id) {
  const int64_t T = f.frames;
  const auto E = f.objects.size();
  const int64_t H = f.height, W = f.width;
  const std::string& cam = f.camera_name;
  std::vector<uint16_t> instance_of(65536, 0);
  for (size_t i = 0; i < E; ++i)
    instance_of[static_cast<size_t>(f.objects[i].id)] = static_cast<uint16_t>(i + 1);
  GP_ASSIGN_OR_RETURN(auto views,
                      SafetensorsStreamWriter::Create(path,
                                                      {{cam + "/rgb", DType::kU8, {T, H, W, 3}},
                                                       {cam + "/depth", DType::kF32, {T, H, W}},
                                                       {cam + "/instance", DType::kU16, {T, H, W}}},
                                                      {{"schema", "giftprep.episode.views"},
                                                       {"schema_version", "1"},
                                                       {"episode_id", episode_id}}));
  const size_t pixels = static_cast<size_t>(H * W);
  std::vector<uint8_t> rgb(pixels * 3);
  std::vector<float> depth(pixels);
  std::vector<uint16_t> ids, instance(pixels);
  ImageStats stats;
  stats.visible_frames.assign(E, 0);
  for (int64_t t = 0; t < T; ++t) {
    GP_RETURN_IF_ERROR(ReadRgb(f.dir / f.rgb_dir / f.frame_names.Name(t), W, H, rgb));
    GP_ASSIGN_OR_RETURN(int64_t holes,
                        ReadDepth(f.dir / f.depth_dir / f.frame_names.Name(t), f, depth));
    stats.depth_holes += holes;
    GP_RETURN_IF_ERROR(masks.Read(t, ids));
    std::vector<uint8_t> seen(E + 1, 0);
    for (size_t p = 0; p < pixels; ++p) {
      instance[p] = instance_of[ids[p]];
      seen[instance[p]] = 1;
    }
    for (size_t e = 0; e < E; ++e) stats.visible_frames[e] += seen[e + 1];
    const auto tt = static_cast<uint64_t>(t);
    GP_RETURN_IF_ERROR(views->Write(cam + "/rgb", tt * pixels * 3, rgb.data(), rgb.size()));
    GP_RETURN_IF_ERROR(views->Write(cam + "/depth", tt * pixels * 4, depth.data(), pixels * 4));
    GP_RETURN_IF_ERROR(
        views->Write(cam + "/instance", tt * pixels * 2, instance.data(), pixels * 2));
  }
  GP_RETURN_IF_ERROR(views->Finish());
  return stats;
}

// frames.safetensors in replay's layout: the recorded end-effector poses and closure and the
// camera's extrinsics; object poses NaN (object_poses estimates them), no contacts, no command.
Status WriteFrames(const fs::path& path, const Folder& f, const std::string& episode_id) {
  const int64_t T = f.frames;
  const auto E = static_cast<int64_t>(f.objects.size());
  const auto A = static_cast<int64_t>(f.ee_names.size());
  std::vector<int64_t> frame_index(static_cast<size_t>(T));
  std::vector<double> world_from_entity(static_cast<size_t>(T * E * 7), std::nan(""));
  std::vector<double> world_from_ee(static_cast<size_t>(T * A * 7));
  std::vector<float> closure(static_cast<size_t>(T * A));
  std::vector<float> nan_ta(static_cast<size_t>(T * A), std::nanf(""));
  std::vector<uint8_t> contact(static_cast<size_t>(T * A * E), 0);
  std::vector<double> cam_from_world(static_cast<size_t>(T * 12));
  std::vector<float> psnr(static_cast<size_t>(T), std::nanf(""));
  for (int64_t t = 0; t < T; ++t) {
    const auto ts = static_cast<size_t>(t);
    frame_index[ts] = t;
    for (int64_t a = 0; a < A; ++a) {
      episode::PoseToXyzWxyz(f.world_from_ee[ts][static_cast<size_t>(a)],
                             &world_from_ee[static_cast<size_t>((t * A + a) * 7)]);
      closure[static_cast<size_t>(t * A + a)] = f.closure[ts][static_cast<size_t>(a)];
    }
    const Eigen::Isometry3d cam_from_world_t = f.world_from_cam[ts].inverse();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c)
        cam_from_world[ts * 12 + static_cast<size_t>(r * 4 + c)] = cam_from_world_t.matrix()(r, c);
  }
  const std::vector<double> K(f.K.begin(), f.K.end());
  return WriteSafetensors(
      path,
      {MakeTensorView("frame_index", frame_index, {T}), MakeTensorView("time", f.timestamps, {T}),
       MakeTensorView("world_from_entity", world_from_entity, {T, E, 7}),
       MakeTensorView("world_from_ee", world_from_ee, {T, A, 7}),
       MakeTensorView("closure", closure, {T, A}),
       MakeTensorView("gripper_command", nan_ta, {T, A}),
       MakeTensorView("fingertip_distance", nan_ta, {T, A}),
       MakeTensorView("contact", contact, {T, A, E}),
       MakeTensorView("cam_from_world", cam_from_world, {T, 1, 3, 4}),
       MakeTensorView("intrinsics", K, {1, 3, 3}), MakeTensorView("psnr", psnr, {T, 1})},
      {{"schema", "giftprep.episode.frames"}, {"schema_version", "1"}, {"episode_id", episode_id}});
}

StatusOr<episode::EpisodeDoc> EpisodeDocOf(const EpisodeContext& ctx, const Folder& f,
                                           const ImageStats& stats, const json& mask_overlaps) {
  const EpisodeRef& ep = ctx.episode;
  const json& e = f.episode;
  const int64_t T = f.frames;
  episode::EpisodeDoc doc;
  doc.episode_id = ep.id;
  doc.source = {episode::WorkspaceRelative(ep.source_path, ep.workspace_root()),
                ctx.source_digest,
                "rgbd_episode",
                f.episode_name,
                "",
                T,
                "upright"};
  doc.fps = f.fps;
  doc.success_from = "none";
  doc.filters = {false, false, std::nullopt, T, T};
  doc.instruction = ep.source_config().value("instruction", "");
  if (doc.instruction.empty()) doc.instruction = f.instruction;
  doc.entities_from = "episode.json objects";
  bool any_relevant = false;
  for (const json& o : e["objects"]) any_relevant |= Relevant(o);
  for (size_t i = 0; i < f.objects.size(); ++i) {
    GP_ASSIGN_OR_RETURN(
        episode::EntityDoc d,
        ObjectEntity(e["objects"][i], f.objects[i], f.meshes[i], any_relevant, ep.workspace_root(),
                     ep.source_path.string() + ": objects[" + std::to_string(i) + "]"));
    d.instance_id = static_cast<int>(i + 1);
    d.visible_frames = stats.visible_frames[i];
    doc.entities.push_back(std::move(d));
  }
  for (size_t a = 0; a < f.ee_names.size(); ++a) {
    const int entity_index = static_cast<int>(f.objects.size() + a);
    doc.end_effectors.push_back(
        {f.ee_names[a], f.ee_arms[a], f.ee_grippers[a], "", {}, "", "", entity_index});
    episode::EntityDoc d;
    d.name = f.ee_names[a];
    d.kind = episode::EntityKind::kEndEffector;
    d.instance_id = entity_index + 1;
    d.arm = f.ee_arms[a];
    doc.entities.push_back(std::move(d));
  }
  doc.contacts_known = false;
  doc.poses_from = episode::PosesFrom::kObjectPoses;
  episode::CameraDoc c;
  c.name = f.camera_name;
  c.width = f.width;
  c.height = f.height;
  c.K = f.K;
  c.distortion = f.distortion;
  c.pixel_centres = episode::PixelCentres::kInteger;
  c.moves = f.camera_moves;
  c.image_check = {{"skipped", "a recording has no reference images to compare with"}};
  doc.cameras.push_back(std::move(c));
  doc.depth = {{"depth_scale", f.depth_scale},
               {"hole_fraction", static_cast<double>(stats.depth_holes) /
                                     static_cast<double>(T * f.height * f.width)}};
  doc.mask_overlaps = mask_overlaps;
  return doc;
}

Status IngestStage::RunEpisode(EpisodeContext& ctx) {
  const EpisodeRef& ep = ctx.episode;
  GP_ASSIGN_OR_RETURN(Folder f, ReadFolder(ep.source_path, ep.source_config()));
  GP_ASSIGN_OR_RETURN(auto masks, OpenMaskReader(f.dir, f.masks, f.objects, f.frames, f.width,
                                                 f.height, ep.source_path.string() + ": masks"));
  GP_ASSIGN_OR_RETURN(const ImageStats stats,
                      WriteViews(ctx.Output(episode::kViewsFile), f, *masks, ep.id));
  GP_RETURN_IF_ERROR(WriteFrames(ctx.Output(episode::kFramesFile), f, ep.id));
  GP_ASSIGN_OR_RETURN(const episode::EpisodeDoc doc,
                      EpisodeDocOf(ctx, f, stats, masks->overlaps()));
  return episode::WriteEpisodeDoc(doc, ctx.Output(episode::kDocFile));
}

}  // namespace

std::unique_ptr<SourceAdapter> MakeRgbdSourceAdapter() {
  return std::make_unique<RgbdSourceAdapter>();
}
std::unique_ptr<Stage> MakeIngestStage() { return std::make_unique<IngestStage>(); }

}  // namespace giftprep::ingest

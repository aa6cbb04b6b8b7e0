#include "stages/lerobot_export/workspace_export.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <optional>
#include <tuple>
#include <utility>

#include "pipeline/half.h"
#include "pipeline/tensor_file.h"
#include "stages/cache/cache_file.h"
#include "stages/episode/episode_doc.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int64_t kTokenWidth = 20;
constexpr int64_t kStatePerEndEffector = 8;

// One episode's inputs, opened and checked against each other.
struct EpisodeInputs {
  episode::EpisodeDoc doc;
  cache::CacheFileHeader header;
  SafetensorsFile frames;
  SafetensorsFile cache;
  std::optional<SafetensorsFile> poses;  // estimated poses (recordings)
  std::vector<int> slot_entity;          // per slot: the scene entity it holds, or -1
};

// Which scene entity each token slot holds, from the cache file's metadata
// (affordance.slot_assignment: index, name, role); -1 for end effectors and padding.
StatusOr<std::vector<int>> SlotEntities(const SafetensorsFile& cache,
                                        const episode::EpisodeDoc& doc, int64_t slots) {
  const std::string where = cache.path().string() + ": metadata.affordance.slot_assignment";
  const auto it = cache.metadata().find("metadata");
  if (it == cache.metadata().end()) return InvalidInput(where + ": missing");
  const json meta = json::parse(it->second, nullptr, false);
  const json* assignment = nullptr;
  if (meta.is_object() && meta.contains("affordance") && meta["affordance"].is_object() &&
      meta["affordance"].contains("slot_assignment")) {
    assignment = &meta["affordance"]["slot_assignment"];
  }
  if (!assignment || !assignment->is_array()) return InvalidInput(where + ": missing");
  std::vector<int> out(static_cast<size_t>(slots), -1);
  for (const json& slot : *assignment) {
    if (!slot.is_object() || !slot.contains("index") || !slot["index"].is_number_integer() ||
        !slot.contains("name") || !slot["name"].is_string() || !slot.contains("role") ||
        !slot["role"].is_number_integer()) {
      return InvalidInput(where + ": an entry without index, name and role");
    }
    const auto index = slot["index"].get<int64_t>();
    if (index < 0 || index >= slots) return InvalidInput(where + ": index out of range");
    const int role = slot["role"].get<int>();
    if (role != 3 && role != 4) continue;  // end effectors
    const int entity = doc.EntityIndex(slot["name"].get<std::string>());
    if (entity < 0 || entity >= static_cast<int>(doc.NumSceneEntities())) {
      return InvalidInput(where + ": '" + slot["name"].get<std::string>() +
                          "' is no scene entity of the episode");
    }
    out[static_cast<size_t>(index)] = entity;
  }
  return out;
}

// What every episode must agree on, with the value of the first episode.
struct Agreement {
  double fps = 0;
  std::vector<std::string> end_effectors;
  cache::DatasetShape shape;
  std::string rotation_layout;
  std::string resample;
  std::vector<std::tuple<std::string, int, int>> cameras;  // name, width, height
};

Agreement AgreementOf(const EpisodeInputs& in) {
  Agreement a{.fps = in.doc.fps,
              .shape = cache::DatasetShape::Of(in.header),
              .rotation_layout = in.header.rotation_layout,
              .resample = in.header.resample};
  for (const auto& ee : in.doc.end_effectors) a.end_effectors.push_back(ee.name);
  for (const auto& cam : in.doc.cameras) a.cameras.emplace_back(cam.name, cam.width, cam.height);
  return a;
}

// The first field in which `b` differs from `a`, or "".
std::string Disagreement(const Agreement& a, const Agreement& b) {
  if (a.fps != b.fps)
    return "fps " + std::to_string(b.fps) + " (not " + std::to_string(a.fps) + ")";
  if (a.end_effectors != b.end_effectors) return "end_effectors";
  if (a.shape.views != b.shape.views) return "views";
  if (a.shape.goal_grid != b.shape.goal_grid) return "goal_grid";
  if (a.shape.geometry_grid != b.shape.geometry_grid) return "geometry_grid";
  if (a.shape.slots != b.shape.slots) return "slots";
  if (a.shape.dim != b.shape.dim) return "teacher dim";
  if (a.shape.teacher_id != b.shape.teacher_id) return "teacher_id";
  if (a.rotation_layout != b.rotation_layout) return "rotation_layout";
  if (a.resample != b.resample) return "resample";
  if (a.cameras != b.cameras) return "cameras (names and sizes)";
  return "";
}

StatusOr<EpisodeInputs> OpenEpisode(const ExportEpisode& e) {
  GP_ASSIGN_OR_RETURN(episode::EpisodeDoc doc, episode::ReadEpisodeDoc(e.episode_doc));
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(e.frames));
  GP_ASSIGN_OR_RETURN(SafetensorsFile cache, SafetensorsFile::Open(e.cache_file));
  GP_ASSIGN_OR_RETURN(cache::CacheFileHeader header,
                      cache::ParseCacheFileHeader(cache.metadata(), e.cache_file.string()));
  const int64_t T = doc.NumFrames();
  if (header.frames != T) {
    return InvalidInput(e.cache_file.string() + ": frames " + std::to_string(header.frames) +
                        ", but " + e.episode_doc.string() + " keeps " + std::to_string(T) +
                        " (the cache is older than the episode: run make)");
  }
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> artifact_rows, frames.Read<int64_t>("frame_index", {T}));
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> cache_rows, cache.Read<int64_t>("frame_index", {T}));
  if (artifact_rows != cache_rows) {
    return InvalidInput(e.cache_file.string() + ": frame_index differs from " + e.frames.string() +
                        " (the cache is older than the episode: run make)");
  }
  std::optional<SafetensorsFile> poses;
  if (doc.poses_from == episode::PosesFrom::kObjectPoses) {
    if (e.poses.empty()) {
      return InvalidInput(e.episode_id + ": its object poses come from the object_poses stage, " +
                          "which has no poses.safetensors on record (run make)");
    }
    GP_ASSIGN_OR_RETURN(SafetensorsFile opened, SafetensorsFile::Open(e.poses));
    poses = std::move(opened);
  }
  GP_ASSIGN_OR_RETURN(std::vector<int> slot_entity, SlotEntities(cache, doc, header.slots));
  return EpisodeInputs{std::move(doc),   std::move(header), std::move(frames),
                       std::move(cache), std::move(poses),  std::move(slot_entity)};
}

// --- features ---

json StateNames(const Agreement& a) {
  json names = json::array();
  for (const std::string& ee : a.end_effectors) {
    for (const char* part : {"x", "y", "z", "qw", "qx", "qy", "qz", "closure"}) {
      names.push_back(ee + "." + part);
    }
  }
  return names;
}

json TokenNames() {
  json names = {"role"};
  for (const char* block : {"p_slot", "r6_slot", "p_ee_in_slot", "r6_ee_in_slot"}) {
    const int n = std::string(block).starts_with("p_") ? 3 : 6;
    for (int i = 0; i < n; ++i) names.push_back(std::string(block) + "." + std::to_string(i));
  }
  names.push_back("closure");
  return names;
}

std::vector<FeatureSpec> Features(const Agreement& a, ElementType geometry_type,
                                  int64_t action_width) {
  const auto V = static_cast<int64_t>(a.shape.views.size());
  const int64_t K = a.shape.slots;
  const auto [gh, gw] = a.shape.geometry_grid;
  const auto [mh, mw] = a.shape.goal_grid;
  const auto A = static_cast<int64_t>(a.end_effectors.size());
  std::vector<FeatureSpec> features = {
      {.name = kStateFeature,
       .type = ElementType::kFloat32,
       .shape = {A * kStatePerEndEffector},
       .names = StateNames(a),
       .info = {{"frame", "world_from_ee"},
                {"units", "m; quaternion w x y z; closure 0 open .. 1 closed"}}},
      {.name = kGoalMaskFeature,
       .type = ElementType::kUInt8,
       .shape = {V, mh, mw},
       .info = {{"axes", {"view", "row", "col"}},
                {"views", a.shape.views},
                {"values", "round(255 * fraction of the cell covered by the goal entities)"}}},
      {.name = kTokensFeature,
       .type = ElementType::kFloat32,
       .shape = {K, kTokenWidth},
       .names = TokenNames(),
       .info = {{"axes", {"slot", "token"}},
                {"rotation_layout", a.rotation_layout},
                {"frames", "slot pose: anchor_from_slot; ee pose: slot_from_ee"},
                {"roles",
                 {{"0", "padding"},
                  {"1", "left end effector"},
                  {"2", "right end effector"},
                  {"3", "anchor object"},
                  {"4", "other instruction-relevant object"}}}}},
      {.name = kTokensValidFeature,
       .type = ElementType::kBool,
       .shape = {K},
       .info = {{"axes", {"slot"}}}},
      {.name = kGeometryFeature,
       .type = geometry_type,
       .shape = {V, gh, gw, a.shape.dim},
       .info = {{"axes", {"view", "row", "col", "channel"}},
                {"views", a.shape.views},
                {"teacher_id", a.shape.teacher_id},
                {"resample", a.resample}}},
      {.name = kGeometryValidFeature,
       .type = ElementType::kBool,
       .shape = {V, gh, gw},
       .info = {{"axes", {"view", "row", "col"}}}},
  };
  features.push_back({.name = kObjectPoseFeature,
                      .type = ElementType::kFloat32,
                      .shape = {K, 7},
                      .names = {"x", "y", "z", "qw", "qx", "qy", "qz"},
                      .info = {{"axes", {"slot", "pose"}},
                               {"frame", "world_from_object, of each slot's object (token order)"},
                               {"from",
                                "simulation: the simulator's poses; recordings: object_poses' "
                                "smoothed estimate (its per-frame quality flags are in "
                                "object_poses/<episode>/poses.safetensors)"},
                               {"units", "m; quaternion w x y z; zeros where not valid"}}});
  features.push_back(
      {.name = kObjectPoseValidFeature,
       .type = ElementType::kBool,
       .shape = {K},
       .info = {{"axes", {"slot"}}, {"meaning", "the slot holds an object whose pose is known"}}});
  if (action_width > 0) {
    features.insert(features.begin() + 1,
                    {.name = kActionFeature,
                     .type = ElementType::kFloat32,
                     .shape = {action_width},
                     .info = {{"from", "the source's actions, the row of each kept frame"}}});
  }
  return features;
}

// --- columns ---

// Names the first non-finite value of a tensor (`per_frame` values per frame) in `file`, or Ok:
// the export never writes one (its stats would be NaN).
template <typename IsFinite>
Status CheckFinite(size_t n, int64_t per_frame, const IsFinite& is_finite,
                   const std::filesystem::path& file, const std::string& tensor) {
  for (size_t i = 0; i < n; ++i) {
    if (!is_finite(i)) {
      return InvalidInput(file.string() + ": " + tensor + " of frame " +
                          std::to_string(static_cast<int64_t>(i) / per_frame) + " is not finite");
    }
  }
  return Status::Ok();
}

Status CheckFiniteFloats(const std::vector<float>& v, int64_t per_frame,
                         const std::filesystem::path& file, const std::string& tensor) {
  return CheckFinite(
      v.size(), per_frame, [&v](size_t i) { return std::isfinite(v[i]); }, file, tensor);
}

StatusOr<Column> StateColumn(const FeatureSpec& f, const EpisodeInputs& in) {
  const int64_t T = in.doc.NumFrames();
  const auto A = static_cast<int64_t>(in.doc.NumEndEffectors());
  GP_ASSIGN_OR_RETURN(std::vector<double> poses,
                      in.frames.Read<double>("world_from_ee", {T, A, 7}));
  GP_ASSIGN_OR_RETURN(std::vector<float> closure, in.frames.Read<float>("closure", {T, A}));
  Column c = EmptyColumnOf(f);
  c.float32_values.reserve(static_cast<size_t>(T * A * kStatePerEndEffector));
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t a = 0; a < A; ++a) {
      for (int64_t k = 0; k < 7; ++k) {
        c.float32_values.push_back(static_cast<float>(poses[(t * A + a) * 7 + k]));
      }
      c.float32_values.push_back(closure[t * A + a]);
    }
  }
  GP_RETURN_IF_ERROR(CheckFiniteFloats(c.float32_values, A * kStatePerEndEffector, in.frames.path(),
                                       "world_from_ee / closure"));
  return c;
}

// A u8 tensor of the cache as a uint8 or bool column.
StatusOr<Column> ByteColumn(const FeatureSpec& f, const EpisodeInputs& in, const std::string& name,
                            const std::vector<int64_t>& shape) {
  GP_ASSIGN_OR_RETURN(std::vector<uint8_t> bytes, in.cache.Read<uint8_t>(name, shape));
  Column c = EmptyColumnOf(f);
  if (f.type == ElementType::kBool) {
    for (uint8_t& b : bytes) b = b != 0;
    c.bool_values = std::move(bytes);
  } else {
    c.uint8_values = std::move(bytes);
  }
  return c;
}

StatusOr<Column> ActionColumn(const FeatureSpec& f, const EpisodeInputs& in) {
  Column c = EmptyColumnOf(f);
  GP_ASSIGN_OR_RETURN(c.float32_values,
                      in.frames.Read<float>("action", {in.doc.NumFrames(), f.shape[0]}));
  GP_RETURN_IF_ERROR(CheckFiniteFloats(c.float32_values, f.shape[0], in.frames.path(), "action"));
  return c;
}

StatusOr<Column> TokensColumn(const FeatureSpec& f, const EpisodeInputs& in) {
  const int64_t T = in.doc.NumFrames();
  Column c = EmptyColumnOf(f);
  GP_ASSIGN_OR_RETURN(c.float32_values,
                      in.cache.Read<float>("affordance/tokens", {T, in.header.slots, kTokenWidth}));
  GP_RETURN_IF_ERROR(CheckFiniteFloats(c.float32_values, in.header.slots * kTokenWidth,
                                       in.cache.path(), "affordance/tokens"));
  return c;
}

// fp16 stays fp16; bf16 (written when fp16 would overflow) becomes float32 when the feature is.
StatusOr<Column> GeometryColumn(const FeatureSpec& f, const EpisodeInputs& in) {
  const cache::CacheFileHeader& h = in.header;
  const std::vector<int64_t> shape = {in.doc.NumFrames(), static_cast<int64_t>(h.views.size()),
                                      h.geometry_grid_height, h.geometry_grid_width, h.dim};
  GP_ASSIGN_OR_RETURN(auto bytes, in.cache.Bytes("geometry/features", h.geometry_dtype, shape));
  const size_t n = bytes.size() / 2;
  std::vector<uint16_t> bits(n);
  if (n > 0) std::memcpy(bits.data(), bytes.data(), bytes.size());
  // All exponent bits set: inf or NaN, in fp16 (5 bits) and bf16 (8 bits).
  const uint16_t exponent = h.geometry_dtype == DType::kF16 ? 0x7C00 : 0x7F80;
  GP_RETURN_IF_ERROR(CheckFinite(
      n, n / static_cast<size_t>(std::max<int64_t>(shape[0], 1)),
      [&](size_t i) { return (bits[i] & exponent) != exponent; }, in.cache.path(),
      "geometry/features"));
  Column c = EmptyColumnOf(f);
  if (f.type == ElementType::kFloat16) {
    c.float16_values = std::move(bits);
    return c;
  }
  c.float32_values.resize(n);
  for (size_t i = 0; i < n; ++i) {
    c.float32_values[i] =
        h.geometry_dtype == DType::kF16 ? HalfToFloat(bits[i]) : Bfloat16ToFloat(bits[i]);
  }
  return c;
}

// The world poses of the slots' objects: [T, K, 7] and their validity [T, K].
StatusOr<std::pair<Column, Column>> ObjectPoseColumns(const FeatureSpec& pose_spec,
                                                      const FeatureSpec& valid_spec,
                                                      const EpisodeInputs& in) {
  const int64_t T = in.doc.NumFrames();
  const auto E = static_cast<int64_t>(in.doc.NumSceneEntities());
  const SafetensorsFile& source = in.poses ? *in.poses : in.frames;
  GP_ASSIGN_OR_RETURN(std::vector<double> poses,
                      source.Read<double>("world_from_entity", {T, E, 7}));
  const auto K = static_cast<int64_t>(in.slot_entity.size());
  Column pose = EmptyColumnOf(pose_spec);
  Column valid = EmptyColumnOf(valid_spec);
  pose.float32_values.assign(static_cast<size_t>(T * K * 7), 0.0f);
  valid.bool_values.assign(static_cast<size_t>(T * K), 0);
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t k = 0; k < K; ++k) {
      const int entity = in.slot_entity[static_cast<size_t>(k)];
      if (entity < 0) continue;
      const double* p = poses.data() + (t * E + entity) * 7;
      if (!std::all_of(p, p + 7, [](double v) { return std::isfinite(v); })) continue;
      for (int i = 0; i < 7; ++i)
        pose.float32_values[(t * K + k) * 7 + i] = static_cast<float>(p[i]);
      valid.bool_values[t * K + k] = 1;
    }
  }
  return std::pair{std::move(pose), std::move(valid)};
}

StatusOr<Column> FeatureColumn(const FeatureSpec& f, const EpisodeInputs& in) {
  const int64_t T = in.doc.NumFrames();
  const cache::CacheFileHeader& h = in.header;
  const auto V = static_cast<int64_t>(h.views.size());
  const std::string& name = f.name;
  if (name == kStateFeature) return StateColumn(f, in);
  if (name == kActionFeature) return ActionColumn(f, in);
  if (name == kGoalMaskFeature) {
    return ByteColumn(f, in, "goal/mask", {T, V, h.goal_grid_height, h.goal_grid_width});
  }
  if (name == kTokensFeature) return TokensColumn(f, in);
  if (name == kTokensValidFeature) return ByteColumn(f, in, "affordance/valid", {T, h.slots});
  if (name == kGeometryFeature) return GeometryColumn(f, in);
  if (name == kGeometryValidFeature) {
    return ByteColumn(f, in, "geometry/valid",
                      {T, V, h.geometry_grid_height, h.geometry_grid_width});
  }
  return Internal("no column for feature " + name);
}

// One episode's columns, read when the writer asks for them (one episode in memory at a time).
StatusOr<std::vector<Column>> ReadEpisodeColumns(const std::vector<FeatureSpec>& features,
                                                 const ExportEpisode& e) {
  GP_ASSIGN_OR_RETURN(EpisodeInputs in, OpenEpisode(e));
  std::vector<Column> columns;
  for (size_t i = 0; i < features.size(); ++i) {
    const FeatureSpec& f = features[i];
    if (f.name == kObjectPoseFeature) {  // with its validity, the next feature
      auto both = ObjectPoseColumns(f, features.at(i + 1), in);
      if (!both.ok()) return both.status().WithContext(e.episode_id);
      columns.push_back(std::move(both->first));
      columns.push_back(std::move(both->second));
      ++i;
      continue;
    }
    auto c = FeatureColumn(f, in);
    if (!c.ok()) return c.status().WithContext(e.episode_id);
    columns.push_back(std::move(*c));
  }
  return columns;
}

// The width of the actions every episode has, or 0 (with why in `note`) when some has none or
// the widths differ.
int64_t ActionWidth(const std::vector<std::pair<std::string, int64_t>>& widths, std::string& note) {
  for (const auto& [id, w] : widths) {
    if (w == 0) {
      note = "action: not exported, " + id + " has no actions (recordings store none)";
      return 0;
    }
    if (w != widths.front().second) {
      note = "action: not exported, " + id + " has " + std::to_string(w) + " values per frame, " +
             widths.front().first + " " + std::to_string(widths.front().second);
      return 0;
    }
  }
  return widths.empty() ? 0 : widths.front().second;
}

// Every camera of the episodes as a video, its frames read from each episode's views.safetensors
// when the writer asks for them.
void AddVideos(const Agreement& a, const std::vector<ExportEpisode>& episodes,
               LeRobotDataset& dataset) {
  std::vector<fs::path> views;
  views.reserve(episodes.size());
  for (const ExportEpisode& e : episodes)
    views.push_back(e.episode_doc.parent_path() / "views.safetensors");
  std::vector<std::string> cameras;
  for (const auto& [name, width, height] : a.cameras) {
    dataset.videos.push_back({.name = kImagesPrefix + name, .width = width, .height = height});
    cameras.push_back(name);
  }
  std::vector<int64_t> lengths;
  for (const EpisodeData& ep : dataset.episodes) lengths.push_back(ep.length);
  // By value: the dataset moves after this returns.
  dataset.video_frames = [views, cameras, lengths, specs = dataset.videos](
                             size_t e, size_t v) -> StatusOr<std::vector<uint8_t>> {
    GP_ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(views[e]));
    return file.Read<uint8_t>(cameras[v] + "/rgb",
                              {lengths[e], specs[v].height, specs[v].width, 3});
  };
}

}  // namespace

StatusOr<WorkspaceExport> BuildWorkspaceExport(const std::vector<ExportEpisode>& episodes,
                                               const ExportOptions& options) {
  if (episodes.empty()) return InvalidInput("no built episode to export");
  // Shapes first, from every header, so that the geometry dtype is known before any column.
  std::optional<Agreement> agreed;
  bool all_fp16 = true;
  std::vector<std::pair<std::string, int64_t>> action_widths;
  std::vector<EpisodeData> heads;  // task and length; the columns come later
  for (const ExportEpisode& e : episodes) {
    GP_ASSIGN_OR_RETURN(EpisodeInputs in, OpenEpisode(e));
    heads.push_back({.task = in.doc.instruction, .length = in.doc.NumFrames()});
    const auto action = in.frames.entries().find("action");
    const bool has_action = action != in.frames.entries().end();
    if (has_action && (action->second.shape.size() != 2 || action->second.shape[1] <= 0)) {
      return InvalidInput(e.frames.string() + ": action has shape " +
                          ShapeString(action->second.shape) +
                          ", not [frames, width] with a positive width");
    }
    action_widths.emplace_back(e.episode_id, has_action ? action->second.shape[1] : 0);
    const Agreement a = AgreementOf(in);
    if (!agreed) agreed = a;
    if (const std::string field = Disagreement(*agreed, a); !field.empty()) {
      return InvalidInput(e.episode_id + ": " + field + " differs from episode " +
                          episodes.front().episode_id +
                          "'s; one LeRobot dataset holds one shape per feature");
    }
    if (in.doc.excluded) {
      return InvalidInput(e.episode_id + ": excluded (" + *in.doc.excluded + ")");
    }
    if (in.doc.NumFrames() <= 0) {
      return InvalidInput(e.episode_doc.string() + ": filters.kept_frames is " +
                          std::to_string(in.doc.NumFrames()) +
                          ": an episode without frames cannot be exported");
    }
    all_fp16 = all_fp16 && in.header.geometry_dtype == DType::kF16;
  }
  WorkspaceExport out;
  LeRobotDataset& dataset = out.dataset;
  dataset.fps = agreed->fps;
  std::string note;
  const int64_t action_width = ActionWidth(action_widths, note);
  if (!note.empty()) out.notes.push_back(note);
  dataset.features =
      Features(*agreed, all_fp16 ? ElementType::kFloat16 : ElementType::kFloat32, action_width);
  dataset.episodes = std::move(heads);
  dataset.episode_columns = [episodes, features = dataset.features](size_t e) {
    return ReadEpisodeColumns(features, episodes[e]);
  };
  if (options.videos) {
    for (const auto& [name, width, height] : agreed->cameras) {
      if (width % 2 || height % 2) {
        return InvalidInput("camera '" + name + "' is " + std::to_string(width) + "x" +
                            std::to_string(height) +
                            ": H.264 video in yuv420p needs even sizes (export without the "
                            "videos: --no-videos)");
      }
    }
    AddVideos(*agreed, episodes, dataset);
  }
  return out;
}

}  // namespace giftprep::lerobot_export

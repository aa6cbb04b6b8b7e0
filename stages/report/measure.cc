#include "stages/report/measure.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/half.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/tokens.h"
#include "stages/episode/episode_doc.h"

namespace giftprep::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char kSchema[] = "schema_conformance";
constexpr char kFrames[] = "frame_counts";
constexpr char kHeaders[] = "artifact_integrity";
constexpr char kCache[] = "cache_integrity";
// The affordance token width, as the signed extent the shape checks take.
constexpr auto kTokens = static_cast<int64_t>(affordance::kTokenWidth);

// Problems found while reading, by the check that reports them. Each message names the file (as
// "<stage>/<file>") and the key or tensor.
class Problems {
 public:
  void Add(const std::string& check, std::string message) {
    json& list = problems_[check];
    if (list.size() < kMaxPerCheck) list.push_back(std::move(message));
  }
  const json& ToJson() const { return problems_; }

 private:
  static constexpr size_t kMaxPerCheck = 20;  // one broken file must not flood the report
  json problems_ = json::object();
};

std::optional<json> LoadJson(const fs::path& path, const std::string& label, Problems& p) {
  auto text = ReadFile(path);
  if (!text.ok()) {
    p.Add(kSchema, label + ": " + text.status().message());
    return std::nullopt;
  }
  json doc = json::parse(*text, nullptr, false);
  if (doc.is_discarded() || !doc.is_object()) {
    p.Add(kSchema, label + ": not a JSON object");
    return std::nullopt;
  }
  return doc;
}

// `kinds`: s string, i integer, n number, a array, o object, b boolean, * anything; a trailing
// '?' also allows null.
bool HasKind(const json& v, const std::string& kinds) {
  if (v.is_null()) return kinds.ends_with('?');
  switch (kinds[0]) {
    case 's':
      return v.is_string();
    case 'i':
      return v.is_number_integer();
    case 'n':
      return v.is_number();
    case 'a':
      return v.is_array();
    case 'o':
      return v.is_object();
    case 'b':
      return v.is_boolean();
    default:
      return true;
  }
}

const char* KindName(char k) {
  switch (k) {
    case 's':
      return "a string";
    case 'i':
      return "an integer";
    case 'n':
      return "a number";
    case 'a':
      return "a list";
    case 'o':
      return "an object";
    case 'b':
      return "a boolean";
    default:
      return "a value";
  }
}

// Checks required keys (dotted for nested objects) and their kinds; returns false when any is
// missing or of the wrong kind.
bool RequireKeys(const json& doc, const std::string& label,
                 const std::vector<std::pair<std::string, std::string>>& keys, Problems& p) {
  bool ok = true;
  for (const auto& [key, kinds] : keys) {
    const json& v = LookupDotted(doc, key);
    const bool present = !v.is_null() || [&] {
      // LookupDotted cannot tell a null value from a missing key; look at the parent.
      const size_t dot = key.rfind('.');
      const json& parent = dot == std::string::npos ? doc : LookupDotted(doc, key.substr(0, dot));
      return parent.is_object() && parent.contains(key.substr(dot + 1));
    }();
    if (!present) {
      p.Add(kSchema, label + ": required key '" + key + "' is missing");
      ok = false;
    } else if (!HasKind(v, kinds)) {
      p.Add(kSchema, label + ": '" + key + "' is " + v.type_name() + ", expected " +
                         KindName(kinds[0]) + (kinds.ends_with('?') ? " or null" : ""));
      ok = false;
    }
  }
  return ok;
}

void RequireSchema(const json& doc, const std::string& label, const std::string& name,
                   Problems& p) {
  if (doc.value("schema", json()) != name) {
    p.Add(kSchema, label + ": 'schema' is " + doc.value("schema", json()).dump() + ", expected \"" +
                       name + "\"");
  }
  const json v = doc.value("schema_version", json());
  if (!v.is_number_integer() || v.get<int64_t>() != 1) {
    p.Add(kSchema, label + ": 'schema_version' is " + v.dump() + ", this report reads version 1");
  }
}

std::string DTypeList(const std::vector<DType>& dtypes) {
  std::string s;
  for (DType d : dtypes) s += (s.empty() ? "" : " or ") + std::string(DTypeName(d));
  return s;
}

std::string ExpectedShape(const std::vector<int64_t>& dims, bool frame_major) {
  std::string s = "[";
  for (size_t i = 0; i < dims.size(); ++i) {
    if (i) s += ",";
    s += (i == 0 && frame_major) ? "T" : dims[i] < 0 ? "*" : std::to_string(dims[i]);
  }
  return s + "]";
}

// A tensor file of one artifact, with the frame count its frame-major tensors must have.
class TensorFile {
 public:
  TensorFile(std::string label, int64_t frames, Problems& p, json& frame_counts,
             const char* open_check = kHeaders)
      : label_(std::move(label)),
        frames_(frames),
        p_(p),
        frame_counts_(frame_counts),
        open_check_(open_check) {}

  bool Open(const fs::path& path) {
    if (path.empty()) {
      p_.Add(kSchema, label_ + ": missing (the stage committed no such file)");
      return false;
    }
    auto f = SafetensorsFile::Open(path);
    if (!f.ok()) {
      p_.Add(open_check_, label_ + ": " + f.status().message());
      return false;
    }
    file_.emplace(std::move(*f));
    return true;
  }
  bool ok() const { return file_.has_value(); }
  const SafetensorsFile& file() const { return *file_; }

  // The tensor, when present with one of `dtypes` and shape `dims` (-1: any; dim 0 of a
  // frame-major tensor must be the episode's frame count, a frame_counts problem otherwise).
  const SafetensorsFile::Entry* Expect(const std::string& name, const std::vector<DType>& dtypes,
                                       const std::vector<int64_t>& dims, bool frame_major = true,
                                       bool required = true) {
    if (!file_) return nullptr;
    auto it = file_->entries().find(name);
    if (it == file_->entries().end()) {
      if (required) p_.Add(kSchema, label_ + ": tensor '" + name + "' is missing");
      return nullptr;
    }
    const SafetensorsFile::Entry& e = it->second;
    if (std::find(dtypes.begin(), dtypes.end(), e.dtype) == dtypes.end()) {
      p_.Add(kSchema, label_ + ": tensor '" + name + "' is " + std::string(DTypeName(e.dtype)) +
                          ", expected " + DTypeList(dtypes));
      return nullptr;
    }
    bool shape_ok = e.shape.size() == dims.size();
    for (size_t i = frame_major ? 1 : 0; shape_ok && i < dims.size(); ++i) {
      shape_ok = dims[i] < 0 || e.shape[i] == dims[i];
    }
    if (!shape_ok) {
      p_.Add(kSchema, label_ + ": tensor '" + name + "' has shape " + ShapeString(e.shape) +
                          ", expected " + ExpectedShape(dims, frame_major));
      return nullptr;
    }
    if (frame_major) {
      if (!frame_counts_.contains(label_)) frame_counts_[label_] = e.shape[0];
      if (e.shape[0] != frames_) {
        p_.Add(kFrames, label_ + ": tensor '" + name + "' has " + std::to_string(e.shape[0]) +
                            " frames, the episode " + std::to_string(frames_));
        return nullptr;
      }
    }
    return &e;
  }

  template <class T>
  std::vector<T> Read(const std::string& name) const {
    auto v = file_->Read<T>(name);
    return v.ok() ? std::move(*v) : std::vector<T>{};
  }
  std::span<const std::byte> Bytes(const std::string& name, DType dtype) const {
    auto b = file_->Bytes(name, dtype);
    return b.ok() ? *b : std::span<const std::byte>{};
  }

 private:
  std::string label_;
  int64_t frames_;
  Problems& p_;
  json& frame_counts_;
  const char* open_check_;
  std::optional<SafetensorsFile> file_;
};

// The two 3-vectors a 6-D rotation stores, in the order Gram-Schmidt takes them.
std::array<std::array<double, 3>, 2> Rot6dVectors(const float* v, const std::string& layout) {
  if (layout == "columns_interleaved") {  // R[:, :2] row-major: col0 = (v0, v2, v4)
    return {{{v[0], v[2], v[4]}, {v[1], v[3], v[5]}}};
  }
  return {{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}}};  // columns (col0, col1) or rows (row0, row1)
}

// max |stored - encode(GramSchmidt(stored))|: 0 for an orthonormal pair, large for garbage.
double Rot6dDecodeError(const float* v, const std::string& layout) {
  auto [a, b] = Rot6dVectors(v, layout);
  const double na = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
  if (!(na > 1e-12)) return std::numeric_limits<double>::infinity();
  std::array<double, 3> x{a[0] / na, a[1] / na, a[2] / na};
  const double d = x[0] * b[0] + x[1] * b[1] + x[2] * b[2];
  std::array<double, 3> y{b[0] - d * x[0], b[1] - d * x[1], b[2] - d * x[2]};
  const double ny = std::sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
  if (!(ny > 1e-12)) return std::numeric_limits<double>::infinity();
  for (double& c : y) c /= ny;
  // Re-encoding puts x and y back where a and b came from, in every layout.
  double err = 0;
  for (int i = 0; i < 3; ++i) {
    err = std::max({err, std::abs(a[i] - x[i]), std::abs(b[i] - y[i])});
  }
  return err;
}

// Rotation angle between two wxyz quaternions.
double QuatAngle(const double* q0, const double* q1) {
  const double n0 = std::sqrt(q0[0] * q0[0] + q0[1] * q0[1] + q0[2] * q0[2] + q0[3] * q0[3]);
  const double n1 = std::sqrt(q1[0] * q1[0] + q1[1] * q1[1] + q1[2] * q1[2] + q1[3] * q1[3]);
  if (!(n0 > 0) || !(n1 > 0)) return std::numeric_limits<double>::quiet_NaN();
  const double dot = std::abs(q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]);
  return 2.0 * std::acos(std::min(1.0, dot / (n0 * n1)));
}

json NotApplicable(const std::string& reason) { return {{"not_applicable", reason}}; }

std::string StageOfRoot(const std::map<std::string, UpstreamOutputs>& up,
                        const UpstreamOutputs& root) {
  for (const auto& [stage, outputs] : up) {
    if (&outputs == &root) return stage;
  }
  return "episode";
}

const UpstreamOutputs* Find(const std::map<std::string, UpstreamOutputs>& up,
                            const std::string& stage) {
  auto it = up.find(stage);
  return it == up.end() ? nullptr : &it->second;
}

// A file of an upstream stage, or an empty path (also when the stage is not upstream at all).
fs::path FileOf(const std::map<std::string, UpstreamOutputs>& up, const std::string& stage,
                const std::string& name) {
  const UpstreamOutputs* u = Find(up, stage);
  return u ? u->Find(name) : fs::path();
}

struct Episode {
  int64_t T = 0;
  std::vector<std::string> cameras;
  std::vector<int64_t> heights, widths;
  std::vector<std::string> entity_names;  // scene entities (objects and fixtures)
  std::vector<bool> relevant;
  std::vector<bool> fixture;  // kind "fixture": furniture, grasped at a part (a drawer handle)
  std::vector<std::string> ee_names;
  bool poses_from_object_poses = false;
};

// Everything the checks read from frames.safetensors (empty vectors when it is unreadable).
struct Frames {
  std::vector<int64_t> frame_index;
  std::vector<double> world_from_entity;  // [T,E,7]
  std::vector<float> closure, command;    // [T,A]
};

void MeasurePoses(const Episode& ep, const Frames& fr,
                  const std::map<std::string, UpstreamOutputs>& up, const MeasureOptions& opt,
                  json& m, Problems& p) {
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  std::vector<double> poses = fr.world_from_entity;
  std::string source = "replay world_from_entity (privileged simulator poses)";
  std::vector<float> inlier, rmse;  // [T,E] when object_poses records its fit quality
  std::vector<uint8_t> flags;       // [T,E] object_poses' per-frame flag (0 = measured)
  const UpstreamOutputs* op = Find(up, "object_poses");
  std::string quality_reason =
      op ? "no object_poses artifact for this episode: its poses are the simulator's privileged "
           "ones, nothing was estimated (object_poses.mode: estimate measures the estimator)"
         : "no object_poses stage in this build: the poses are the simulator's privileged ones";
  if (op) {
    // object_poses: the first tensor file holding world_from_entity [T,E,7], with its
    // per-frame fit quality as inlier_ratio / rmse [T,E] when it estimated the poses.
    for (const fs::path& f : op->files) {
      if (f.extension() != ".safetensors") continue;
      json counts = json::object();
      TensorFile tf("object_poses/" + f.filename().string(), T, p, counts);
      if (!tf.Open(f) || !tf.file().Has("world_from_entity")) continue;
      if (tf.Expect("world_from_entity", {DType::kF64}, {T, E, 7})) {
        if (ep.poses_from_object_poses || poses.empty()) {
          poses = tf.Read<double>("world_from_entity");
          source = "object_poses world_from_entity (estimated)";
        }
      }
      if (tf.Expect("inlier_ratio", {DType::kF32}, {T, E}, true, false))
        inlier = tf.Read<float>("inlier_ratio");
      for (const char* name : {"rmse_m", "rmse"}) {
        if (rmse.empty() && tf.Expect(name, {DType::kF32}, {T, E}, true, false))
          rmse = tf.Read<float>(name);
      }
      if (tf.Expect("flag", {DType::kU8}, {T, E}, true, false)) flags = tf.Read<uint8_t>("flag");
      if (inlier.empty() && rmse.empty())
        quality_reason = tf.file().path().filename().string() + " records no fit quality";
      break;
    }
  } else if (ep.poses_from_object_poses) {
    poses.clear();
  }
  json tracks = {{"source", source}, {"frames", json::array()}, {"entities", json::array()}};
  if (ep.poses_from_object_poses && source.starts_with("replay")) {
    m["poses"] = NotApplicable(
        "the episode's poses come from the object_poses stage (a recording), which " +
        std::string(op ? "wrote no world_from_entity for it" : "is not part of this build yet"));
    m["pose_quality"] = m["poses"];
    m["tracks"] = tracks;
    return;
  }
  if (poses.size() != static_cast<size_t>(T * E * 7) ||
      fr.frame_index.size() != static_cast<size_t>(T)) {
    m["poses"] = NotApplicable("world_from_entity or frame_index could not be read");
    m["pose_quality"] = m["poses"];
    m["tracks"] = tracks;
    return;
  }
  json entities = json::array();
  for (int64_t e = 0; e < E; ++e) {
    double max_t = 0, max_r = 0;
    int64_t at_t = -1, at_r = -1;
    int64_t non_finite = 0;
    for (int64_t t = 0; t < T; ++t) {
      const double* q = &poses[static_cast<size_t>((t * E + e) * 7)];
      bool finite = true;
      for (int i = 0; i < 7; ++i) finite = finite && std::isfinite(q[i]);
      if (!finite) {
        ++non_finite;
        continue;
      }
      if (t == 0) continue;
      const double* q0 = &poses[static_cast<size_t>(((t - 1) * E + e) * 7)];
      bool prev_finite = true;
      for (int i = 0; i < 7; ++i) prev_finite = prev_finite && std::isfinite(q0[i]);
      if (!prev_finite) continue;
      const double steps = static_cast<double>(std::max<int64_t>(
          1, fr.frame_index[static_cast<size_t>(t)] - fr.frame_index[static_cast<size_t>(t - 1)]));
      const double dt =
          std::sqrt((q[0] - q0[0]) * (q[0] - q0[0]) + (q[1] - q0[1]) * (q[1] - q0[1]) +
                    (q[2] - q0[2]) * (q[2] - q0[2])) /
          steps;
      const double dr = QuatAngle(q0 + 3, q + 3) / steps;
      if (dt > max_t) max_t = dt, at_t = t;
      if (dr > max_r) max_r = dr, at_r = t;
    }
    json ent = {{"name", ep.entity_names[static_cast<size_t>(e)]},
                {"relevant", static_cast<bool>(ep.relevant[static_cast<size_t>(e)])},
                {"max_translation_step_m", max_t},
                {"translation_frame", at_t},
                {"max_rotation_step_rad", max_r},
                {"rotation_frame", at_r},
                {"non_finite_frames", non_finite}};
    entities.push_back(std::move(ent));
  }
  m["poses"] = {{"source", source}, {"entities", entities}};

  // Fit quality (object_poses): the worst frame per entity.
  if (inlier.empty() && rmse.empty()) {
    m["pose_quality"] = NotApplicable(quality_reason);
  } else {
    json q = json::array();
    for (int64_t e = 0; e < E; ++e) {
      double lo = std::numeric_limits<double>::infinity(), hi = -1;
      int64_t lo_at = -1, hi_at = -1, frames = 0, unmeasured = 0;
      for (int64_t t = 0; t < T; ++t) {
        const auto i = static_cast<size_t>(t * E + e);
        // Judge only frames that were registered (0 ok, 3 icp_diverged); too few points, no
        // mask and interpolated frames have no fit to judge (schemas/object_poses).
        if (!flags.empty() && flags[i] != 0 && flags[i] != 3) {
          ++unmeasured;
          continue;
        }
        const bool has_i = !inlier.empty() && std::isfinite(inlier[i]);
        const bool has_r = !rmse.empty() && std::isfinite(rmse[i]);
        frames += has_i || has_r;
        if (has_i && inlier[i] < lo) lo = inlier[i], lo_at = t;
        if (has_r && rmse[i] > hi) hi = rmse[i], hi_at = t;
      }
      if (frames == 0) continue;  // an entity the estimator did not track (a fixture)
      q.push_back({{"name", ep.entity_names[static_cast<size_t>(e)]},
                   {"frames", frames},
                   {"unmeasured_frames", unmeasured},
                   {"min_inlier_ratio", lo_at >= 0 ? json(lo) : json()},
                   {"min_inlier_frame", lo_at},
                   {"max_rmse_m", hi_at >= 0 ? json(hi) : json()},
                   {"max_rmse_frame", hi_at}});
    }
    m["pose_quality"] = {{"source", "object_poses inlier_ratio / rmse"}, {"entities", q}};
  }

  // Pose tracks for the plots: the relevant entities (every entity when none is), sampled.
  std::vector<int64_t> sample;
  const int64_t n = std::min<int64_t>(T, opt.max_track_points);
  for (int64_t i = 0; i < n; ++i) sample.push_back(n > 1 ? i * (T - 1) / (n - 1) : 0);
  const bool any_relevant =
      std::find(ep.relevant.begin(), ep.relevant.end(), true) != ep.relevant.end();
  for (int64_t e = 0; e < E; ++e) {
    if (any_relevant && !ep.relevant[static_cast<size_t>(e)]) continue;
    json xyz = json::array(), qi = json::array(), qr = json::array();
    for (int64_t t : sample) {
      const double* q = &poses[static_cast<size_t>((t * E + e) * 7)];
      auto num = [](double v) { return std::isfinite(v) ? json(v) : json(); };
      xyz.push_back({num(q[0]), num(q[1]), num(q[2])});
      const auto i = static_cast<size_t>(t * E + e);
      const bool fitted = flags.empty() || flags[i] == 0 || flags[i] == 3;  // else a gap
      if (!inlier.empty()) qi.push_back(fitted ? num(inlier[i]) : json());
      if (!rmse.empty()) qr.push_back(fitted ? num(rmse[i]) : json());
    }
    tracks["entities"].push_back({{"name", ep.entity_names[static_cast<size_t>(e)]},
                                  {"xyz", xyz},
                                  {"inlier_ratio", inlier.empty() ? json() : qi},
                                  {"rmse_m", rmse.empty() ? json() : qr}});
  }
  tracks["frames"] = sample;
  m["tracks"] = tracks;
}

void MeasureGoalMasks(const Episode& ep, const std::map<std::string, UpstreamOutputs>& up, json& m,
                      json& counts, Problems& p) {
  const int64_t T = ep.T;
  const fs::path doc_path = FileOf(up, "goal_masks", "goal_masks.json");
  if (doc_path.empty()) {
    p.Add(kSchema, "goal_masks/goal_masks.json: missing (the stage committed no such file)");
    m["goal_masks"] = NotApplicable("goal_masks wrote nothing for this episode");
    return;
  }
  auto doc = LoadJson(doc_path, "goal_masks/goal_masks.json", p);
  json grid;
  bool binary = false;
  json per_view_doc = json::object();
  if (doc) {
    RequireSchema(*doc, "goal_masks/goal_masks.json", "giftprep.goal_masks", p);
    if (RequireKeys(*doc, "goal_masks/goal_masks.json",
                    {{"episode_id", "s"},
                     {"views", "a"},
                     {"grid", "a"},
                     {"frames", "i"},
                     {"binary_threshold", "n?"},
                     {"relevant_entities", "a"},
                     {"per_view", "o"}},
                    p)) {
      counts["goal_masks/goal_masks.json"] = (*doc)["frames"];
      if ((*doc)["frames"].get<int64_t>() != T) {
        p.Add(kFrames, "goal_masks/goal_masks.json: 'frames' is " + (*doc)["frames"].dump() +
                           ", the episode has " + std::to_string(T));
      }
      grid = (*doc)["grid"];
      binary = !(*doc)["binary_threshold"].is_null();
      per_view_doc = (*doc)["per_view"];
      if ((*doc)["views"] != json(ep.cameras)) {
        p.Add(kSchema, "goal_masks/goal_masks.json: 'views' " + (*doc)["views"].dump() +
                           " differ from the episode's cameras " + json(ep.cameras).dump());
      }
    }
  }
  TensorFile tf("goal_masks/goal_masks.safetensors", T, p, counts);
  if (!tf.Open(FileOf(up, "goal_masks", "goal_masks.safetensors"))) {
    m["goal_masks"] = NotApplicable("goal_masks.safetensors could not be read");
    return;
  }
  const bool grid_ok = grid.is_array() && grid.size() == 2 && grid[0].is_number_integer() &&
                       grid[1].is_number_integer();
  json views = json::object();
  json area_hist = json::object();
  for (size_t v = 0; v < ep.cameras.size(); ++v) {
    const std::string& cam = ep.cameras[v];
    if (grid_ok) {
      tf.Expect(cam + "/grid", {DType::kU8}, {T, grid[0].get<int64_t>(), grid[1].get<int64_t>()});
      if (binary) {
        tf.Expect(cam + "/grid_binary", {DType::kU8},
                  {T, grid[0].get<int64_t>(), grid[1].get<int64_t>()});
      }
    }
    const int64_t H = ep.heights[v], W = ep.widths[v];
    if (!tf.Expect(cam + "/full", {DType::kU8}, {T, H, W})) continue;
    const std::span<const std::byte> full = tf.Bytes(cam + "/full", DType::kU8);
    const auto plane = static_cast<size_t>(H * W);
    int64_t empty = 0, first_empty = -1, run = 0, longest = 0;
    double area_sum = 0;
    std::vector<int64_t> hist(kAreaLogBins + 1, 0);
    for (int64_t t = 0; t < T; ++t) {
      const auto* px =
          reinterpret_cast<const uint8_t*>(full.data()) + static_cast<size_t>(t) * plane;
      size_t covered = 0;
      for (size_t i = 0; i < plane; ++i) covered += px[i] != 0;
      const double area = plane ? static_cast<double>(covered) / static_cast<double>(plane) : 0;
      area_sum += area;
      ++hist[static_cast<size_t>(AreaBin(area))];
      if (covered == 0) {
        ++empty;
        if (first_empty < 0) first_empty = t;
        longest = std::max(longest, ++run);
      } else {
        run = 0;
      }
    }
    views[cam] = {{"frames", T},
                  {"empty_frames", empty},
                  {"first_empty_frame", first_empty},
                  {"longest_empty_run", longest},
                  {"mean_area_fraction", T ? area_sum / static_cast<double>(T) : 0.0}};
    area_hist[cam] = hist;
    const json& recorded = per_view_doc.value(cam, json::object()).value("empty_frames", json());
    if (recorded.is_number_integer() && recorded.get<int64_t>() != empty) {
      p.Add(kSchema, "goal_masks/goal_masks.json: per_view." + cam + ".empty_frames is " +
                         recorded.dump() + " but '" + cam + "/full' has " + std::to_string(empty) +
                         " empty frames");
    }
  }
  m["goal_masks"] = {{"views", views}};
  m["mask_area_histogram"] = area_hist;
}

void MeasureAffordance(const Episode& ep, const Frames& fr,
                       const std::map<std::string, UpstreamOutputs>& up, json& m, json& counts,
                       Problems& p) {
  const int64_t T = ep.T;
  const auto A = static_cast<int64_t>(ep.ee_names.size());
  const fs::path doc_path = FileOf(up, "affordance", "affordance.json");
  const json na = NotApplicable("affordance wrote nothing readable for this episode");
  m["anchor"] = na;
  m["rot6d"] = na;
  m["grasp"] = na;
  m["closure"] = na;
  if (doc_path.empty()) {
    p.Add(kSchema, "affordance/affordance.json: missing (the stage committed no such file)");
    return;
  }
  const std::string label = "affordance/affordance.json";
  auto doc = LoadJson(doc_path, label, p);
  if (!doc) return;
  RequireSchema(*doc, label, "giftprep.affordance", p);
  if (!RequireKeys(*doc, label,
                   {{"episode_id", "s"},
                    {"frames", "i"},
                    {"slots", "i"},
                    {"rotation_layout", "s"},
                    {"anchor", "o"},
                    {"anchor.entity", "s"},
                    {"anchor.frame", "i"},
                    {"anchor.from", "s"},
                    {"slot_assignment", "a"},
                    {"closure_from", "a"}},
                   p)) {
    return;
  }
  counts[label] = (*doc)["frames"];
  if ((*doc)["frames"].get<int64_t>() != T) {
    p.Add(kFrames, label + ": 'frames' is " + (*doc)["frames"].dump() + ", the episode has " +
                       std::to_string(T));
  }
  const std::string layout = (*doc)["rotation_layout"];
  if (layout != "columns" && layout != "columns_interleaved" && layout != "rows") {
    p.Add(kSchema, label + ": 'rotation_layout' \"" + layout +
                       "\" is none of columns, columns_interleaved, rows");
  }
  const int64_t K = (*doc)["slots"];
  const json& anchor = (*doc)["anchor"];
  const std::string anchor_entity = anchor["entity"];
  const int64_t anchor_frame = anchor["frame"];
  int64_t anchor_index = -1;
  for (size_t e = 0; e < ep.entity_names.size(); ++e) {
    if (ep.entity_names[e] == anchor_entity) anchor_index = static_cast<int64_t>(e);
  }
  if (anchor_index < 0) {
    p.Add(kSchema,
          label + ": anchor.entity '" + anchor_entity + "' is not a scene entity of the episode");
  }
  m["anchor"] = {{"entity", anchor_entity},
                 {"entity_index", anchor_index},
                 {"relevant", anchor_index >= 0 && ep.relevant[static_cast<size_t>(anchor_index)]},
                 {"frame", anchor_frame},
                 {"from", anchor["from"]},
                 {"frames", T}};

  // Slot roles and end effectors as assigned.
  std::vector<int> slot_role(static_cast<size_t>(std::max<int64_t>(K, 0)), 0);
  std::vector<int64_t> slot_ee(slot_role.size(), -1);
  for (const json& s : (*doc)["slot_assignment"]) {
    if (!s.is_object() || !s.value("index", json()).is_number_integer()) {
      p.Add(kSchema, label + ": a slot_assignment entry has no integer 'index'");
      continue;
    }
    const int64_t k = s["index"];
    if (k < 0 || k >= K) {
      p.Add(kSchema, label + ": slot_assignment index " + std::to_string(k) + " is outside [0, " +
                         std::to_string(K) + ")");
      continue;
    }
    slot_role[static_cast<size_t>(k)] = s.value("role", 0);
    const std::string ee = s.value("end_effector", "");
    for (size_t a = 0; a < ep.ee_names.size(); ++a) {
      if (ep.ee_names[a] == ee) slot_ee[static_cast<size_t>(k)] = static_cast<int64_t>(a);
    }
  }

  TensorFile tf("affordance/affordance.safetensors", T, p, counts);
  if (!tf.Open(FileOf(up, "affordance", "affordance.safetensors"))) return;
  const bool have_tokens = tf.Expect("tokens", {DType::kF32}, {T, K, kTokens}) != nullptr;
  const bool have_valid = tf.Expect("valid", {DType::kU8}, {T, K}) != nullptr;
  tf.Expect("closure_binary", {DType::kU8}, {T, A});
  if (!have_tokens || !have_valid) {
    m["rot6d"] = m["grasp"] = m["closure"] =
        NotApplicable("affordance.safetensors has no readable tokens / valid");
    return;
  }
  const std::vector<float> tokens = tf.Read<float>("tokens");
  const std::vector<uint8_t> valid = tf.Read<uint8_t>("valid");

  // 6-D rotations, token layout, histograms.
  double max_err = 0;
  int64_t err_frame = -1, err_slot = -1, non_finite = 0, checked = 0, layout_problems = 0;
  std::string err_block;
  std::string first_layout_problem;
  std::vector<std::vector<int64_t>> hist(kTokenChannels);
  std::vector<int64_t> under(kTokenChannels, 0), over(kTokenChannels, 0);
  for (int c = 0; c < kTokenChannels; ++c)
    hist[static_cast<size_t>(c)].assign(static_cast<size_t>(TokenChannelBins(c).bins), 0);
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t k = 0; k < K; ++k) {
      const float* tok = &tokens[static_cast<size_t>((t * K + k) * kTokens)];
      const uint8_t is_valid = valid[static_cast<size_t>(t * K + k)];
      auto layout_problem = [&](const std::string& what) {
        if (layout_problems++ == 0)
          first_layout_problem =
              "frame " + std::to_string(t) + " slot " + std::to_string(k) + ": " + what;
      };
      if (!is_valid) {
        for (int c = 0; c < 20; ++c) {
          if (tok[c] != 0.0f) {
            layout_problem("a padding slot (valid 0) is not zero");
            break;
          }
        }
        continue;
      }
      bool finite = true;
      for (int c = 0; c < 20; ++c) finite = finite && std::isfinite(tok[c]);
      if (!finite) {
        ++non_finite;
        max_err = std::numeric_limits<double>::infinity();
        if (err_frame < 0) err_frame = t, err_slot = k, err_block = "non-finite value";
        continue;
      }
      for (int c = 0; c < kTokenChannels; ++c) {
        const ChannelBins b = TokenChannelBins(c);
        const double x = (tok[c] - b.lo) / (b.hi - b.lo) * b.bins;
        if (x < 0) {
          ++under[static_cast<size_t>(c)];
        } else if (x >= b.bins) {
          // The top edge is inclusive (f = 1, rotation entries of exactly 1).
          if (tok[c] == b.hi) {
            ++hist[static_cast<size_t>(c)][static_cast<size_t>(b.bins - 1)];
          } else {
            ++over[static_cast<size_t>(c)];
          }
        } else {
          ++hist[static_cast<size_t>(c)][static_cast<size_t>(x)];
        }
      }
      const int role = static_cast<int>(std::lround(tok[0]));
      if (tok[0] != static_cast<float>(role) || role < 1 || role > 4) {
        layout_problem("role " + json(tok[0]).dump() + " is not 1..4 in a valid slot");
      } else if (role != slot_role[static_cast<size_t>(k)]) {
        layout_problem("role " + std::to_string(role) + " differs from slot_assignment's " +
                       std::to_string(slot_role[static_cast<size_t>(k)]));
      } else if (role >= 3 && tok[19] != -1.0f) {
        layout_problem("an object slot has f = " + json(tok[19]).dump() + ", expected -1");
      } else if (role <= 2 && tok[19] != 0.0f && tok[19] != 1.0f) {
        layout_problem("an end-effector slot has f = " + json(tok[19]).dump() +
                       ", expected 0 or 1");
      }
      for (int block : {4, 13}) {
        const double err = Rot6dDecodeError(tok + block, layout);
        ++checked;
        if (err > max_err || err_frame < 0) {
          if (err > max_err) max_err = err;
          err_frame = t, err_slot = k, err_block = block == 4 ? "r6(k|a)" : "r6(e(k)|k)";
        }
      }
    }
  }
  if (layout_problems > 0) {
    p.Add(kSchema, "affordance/affordance.safetensors: " + std::to_string(layout_problems) +
                       " token(s) break the token layout, first at " + first_layout_problem);
  }
  m["rot6d"] = {{"layout", layout},
                {"rotations_checked", checked},
                {"max_error", std::isfinite(max_err) ? json(max_err) : json("inf")},
                {"frame", err_frame},
                {"slot", err_slot},
                {"block", err_block},
                {"non_finite_tokens", non_finite}};
  json hj = json::array();
  for (int c = 0; c < kTokenChannels; ++c) {
    hj.push_back({{"counts", hist[static_cast<size_t>(c)]},
                  {"underflow", under[static_cast<size_t>(c)]},
                  {"overflow", over[static_cast<size_t>(c)]}});
  }
  m["token_histogram"] = hj;

  // End effector in the anchor's frame at the grasp (the anchor frame).
  int64_t anchor_slot = -1;
  for (int64_t k = 0; k < K && anchor_slot < 0; ++k) {
    if (slot_role[static_cast<size_t>(k)] == 3) anchor_slot = k;
  }
  const bool anchor_is_fixture = anchor_index >= 0 && ep.fixture[static_cast<size_t>(anchor_index)];
  if (anchor_slot < 0) {
    m["grasp"] = NotApplicable("no slot has the anchor role");
  } else if (anchor_is_fixture) {
    // Its origin says nothing about where it is grasped: a cabinet's drawer handle is ~0.3 m away.
    m["grasp"] = NotApplicable("the anchor " + anchor_entity +
                               " is a fixture, grasped at a part far from its origin");
  } else if (anchor_frame < 0 || anchor_frame >= T) {
    m["grasp"] =
        NotApplicable("the anchor has no frame (from: " + anchor["from"].get<std::string>() + ")");
  } else if (!valid[static_cast<size_t>(anchor_frame * K + anchor_slot)]) {
    m["grasp"] = NotApplicable("the anchor slot is not valid at the anchor frame");
  } else {
    const float* tok = &tokens[static_cast<size_t>((anchor_frame * K + anchor_slot) * kTokens)];
    const double d =
        std::sqrt(static_cast<double>(tok[10]) * tok[10] + static_cast<double>(tok[11]) * tok[11] +
                  static_cast<double>(tok[12]) * tok[12]);
    const int64_t a = slot_ee[static_cast<size_t>(anchor_slot)];
    m["grasp"] = {{"distance_m", std::isfinite(d) ? json(d) : json("nan")},
                  {"frame", anchor_frame},
                  {"slot", anchor_slot},
                  {"end_effector", a >= 0 ? json(ep.ee_names[static_cast<size_t>(a)]) : json()}};
  }

  // Closure: each end-effector slot's f against the recorded gripper state.
  json slots = json::array();
  for (int64_t k = 0; k < K; ++k) {
    const int role = slot_role[static_cast<size_t>(k)];
    if (role != 1 && role != 2) continue;
    const int64_t a = slot_ee[static_cast<size_t>(k)];
    if (a < 0 || fr.closure.size() != static_cast<size_t>(T * A)) {
      slots.push_back(
          {{"slot", k}, {"not_applicable", "no gripper state for this slot's end effector"}});
      continue;
    }
    bool command = fr.command.size() == static_cast<size_t>(T * A);
    for (int64_t t = 0; t < T && command; ++t)
      command = std::isfinite(fr.command[static_cast<size_t>(t * A + a)]);
    int64_t frames = 0, mismatches = 0, first = -1;
    for (int64_t t = 0; t < T; ++t) {
      if (!valid[static_cast<size_t>(t * K + k)]) continue;
      const auto i = static_cast<size_t>(t * A + a);
      const bool state = command ? fr.command[i] > 0 : fr.closure[i] > 0.5f;
      const float f = tokens[static_cast<size_t>((t * K + k) * kTokens + (kTokens - 1))];
      ++frames;
      if ((f > 0.5f) != state) {
        ++mismatches;
        if (first < 0) first = t;
      }
    }
    slots.push_back({{"slot", k},
                     {"end_effector", ep.ee_names[static_cast<size_t>(a)]},
                     {"state_from", command ? "gripper_command > 0" : "closure > 0.5"},
                     {"frames", frames},
                     {"mismatches", mismatches},
                     {"first_mismatch_frame", first}});
  }
  m["closure"] = slots.empty() ? NotApplicable("no end-effector slot") : json{{"slots", slots}};
}

void MeasureFeatures(const Episode& ep, const Frames& fr,
                     const std::map<std::string, UpstreamOutputs>& up, const MeasureOptions& opt,
                     json& m, json& counts, Problems& p) {
  const int64_t T = ep.T;
  m["features"] = NotApplicable("teacher_features wrote nothing readable for this episode");
  const fs::path doc_path = FileOf(up, "teacher_features", "features.json");
  if (doc_path.empty()) {
    p.Add(kSchema, "teacher_features/features.json: missing (the stage committed no such file)");
    return;
  }
  const std::string label = "teacher_features/features.json";
  auto doc = LoadJson(doc_path, label, p);
  if (!doc) return;
  RequireSchema(*doc, label, "giftprep.teacher_features", p);
  if (!RequireKeys(*doc, label,
                   {{"episode_id", "s"},
                    {"frames", "i"},
                    {"teacher", "s"},
                    {"teacher_id", "s"},
                    {"teacher_grid", "a"},
                    {"dim", "i"},
                    {"grid", "a"},
                    {"views", "a"},
                    {"resample", "s"},
                    {"dtype", "s"},
                    {"fp16_overflow", "o?"},
                    {"per_view", "o"}},
                   p)) {
    return;
  }
  counts[label] = (*doc)["frames"];
  if ((*doc)["frames"].get<int64_t>() != T) {
    p.Add(kFrames, label + ": 'frames' is " + (*doc)["frames"].dump() + ", the episode has " +
                       std::to_string(T));
  }
  const auto V = static_cast<int64_t>((*doc)["views"].size());
  const json& grid = (*doc)["grid"];
  if (grid.size() != 2 || !grid[0].is_number_integer() || !grid[1].is_number_integer()) {
    p.Add(kSchema, label + ": 'grid' is " + grid.dump() + ", expected [h, w]");
    return;
  }
  const int64_t h = grid[0], w = grid[1], D = (*doc)["dim"];
  const std::string dtype_name = (*doc)["dtype"];
  if (dtype_name != "F16" && dtype_name != "BF16") {
    p.Add(kSchema, label + ": 'dtype' \"" + dtype_name + "\" is neither F16 nor BF16");
    return;
  }
  const DType dtype = dtype_name == "F16" ? DType::kF16 : DType::kBF16;
  m["primary_view"] = V > 0 ? (*doc)["views"][0] : json();
  TensorFile tf("teacher_features/features.safetensors", T, p, counts);
  if (!tf.Open(FileOf(up, "teacher_features", "features.safetensors"))) return;
  tf.Expect("valid", {DType::kU8}, {T, V, h, w});
  if (tf.Expect("frame_index", {DType::kI64}, {T}) && !fr.frame_index.empty() &&
      tf.Read<int64_t>("frame_index") != fr.frame_index) {
    p.Add(kFrames,
          "teacher_features/features.safetensors: frame_index differs from the episode's "
          "(built from another episode artifact?)");
  }
  if (!tf.Expect("features", {dtype}, {T, V, h, w, D})) return;
  const std::span<const std::byte> bytes = tf.Bytes("features", dtype);
  const size_t n = bytes.size() / 2;
  const auto* bits = reinterpret_cast<const uint16_t*>(bytes.data());
  const double level = opt.saturation_level * kHalfMax;
  int64_t nan = 0, inf = 0, saturated = 0;
  double max_abs = 0;
  json first_bad;
  std::vector<float> chunk(4096);
  for (size_t begin = 0; begin < n; begin += chunk.size()) {
    const size_t len = std::min(chunk.size(), n - begin);
    if (dtype == DType::kF16) {
      HalvesToFloats(bits + begin, chunk.data(), len);
    } else {
      for (size_t i = 0; i < len; ++i) chunk[i] = Bfloat16ToFloat(bits[begin + i]);
    }
    for (size_t i = 0; i < len; ++i) {
      const float v = chunk[i];
      if (std::isfinite(v)) {
        const double a = std::abs(static_cast<double>(v));
        max_abs = std::max(max_abs, a);
        saturated += dtype == DType::kF16 && a >= level;
        continue;
      }
      (std::isnan(v) ? nan : inf) += 1;
      if (first_bad.is_null()) {
        // Flat index -> (frame, view, row, column, channel).
        size_t idx = begin + i;
        const auto c = static_cast<int64_t>(idx % static_cast<size_t>(D));
        idx /= static_cast<size_t>(D);
        const auto x = static_cast<int64_t>(idx % static_cast<size_t>(w));
        idx /= static_cast<size_t>(w);
        const auto y = static_cast<int64_t>(idx % static_cast<size_t>(h));
        idx /= static_cast<size_t>(h);
        const auto v_i = static_cast<int64_t>(idx % static_cast<size_t>(V));
        first_bad = {{"frame", static_cast<int64_t>(idx / static_cast<size_t>(V))},
                     {"view", (*doc)["views"][static_cast<size_t>(v_i)]},
                     {"row", y},
                     {"column", x},
                     {"channel", c},
                     {"value", std::isnan(v) ? "NaN" : (v > 0 ? "+Inf" : "-Inf")}};
      }
    }
  }
  json invalid = json::object();
  for (const auto& [view, pv] : (*doc)["per_view"].items()) {
    invalid[view] = pv.is_object() ? pv.value("invalid_fraction", json()) : json();
  }
  m["features"] = {{"teacher_id", (*doc)["teacher_id"]},
                   {"dtype", dtype_name},
                   {"values", n},
                   {"nan", nan},
                   {"inf", inf},
                   {"first_non_finite", first_bad},
                   {"max_abs", max_abs},
                   {"saturation_level", opt.saturation_level},
                   {"saturated", saturated},
                   {"fp16_overflow", (*doc)["fp16_overflow"]},
                   {"invalid_fraction", invalid}};
}

void MeasureCache(const Episode& ep, const std::map<std::string, UpstreamOutputs>& up,
                  const UpstreamOutputs& root, json& m, json& counts, Problems& p) {
  const int64_t T = ep.T;
  const UpstreamOutputs* cache = Find(up, "cache");
  fs::path file;
  if (cache) {
    for (const fs::path& f : cache->files)
      if (f.extension() == ".safetensors") file = f;
  }
  if (file.empty()) {
    p.Add(kCache, "cache: no cache file was committed for this episode");
    m["cache"] = nullptr;
    return;
  }
  TensorFile tf("cache/" + file.filename().string(), T, p, counts, kCache);
  if (!tf.Open(file)) {
    m["cache"] = nullptr;
    return;
  }
  const auto& md = tf.file().metadata();
  for (const char* key : {"schema", "schema_version", "episode_id", "frames", "views", "teacher_id",
                          "geometry_grid", "goal_grid", "geometry_dtype", "resample",
                          "rotation_layout", "source_digest", "metadata"}) {
    if (!md.contains(key))
      p.Add(kSchema, "cache file: __metadata__ key '" + std::string(key) + "' is missing");
  }
  auto field = [&](const std::string& key) {
    auto it = md.find(key);
    if (it == md.end()) return json();
    json v = json::parse(it->second, nullptr, false);
    return v.is_discarded() ? json(it->second) : v;
  };
  const json views = field("views"), gg = field("geometry_grid"), mg = field("goal_grid");
  const json meta = field("metadata");
  if (md.contains("schema") && md.at("schema") != "giftprep.cache")
    p.Add(kSchema, "cache file: metadata schema is \"" + md.at("schema") + "\"");
  if (md.contains("frames")) {
    counts["cache file metadata"] = field("frames");
    if (field("frames") != json(T))
      p.Add(kFrames, "cache file: metadata frames " + md.at("frames") + ", the episode has " +
                         std::to_string(T));
  }
  const DType gdtype = md.contains("geometry_dtype") && md.at("geometry_dtype") == "BF16"
                           ? DType::kBF16
                           : DType::kF16;
  if (views.is_array() && gg.is_array() && gg.size() == 2 && mg.is_array() && mg.size() == 2 &&
      meta.is_object()) {
    const auto V = static_cast<int64_t>(views.size());
    const int64_t K = meta.value("affordance", json::object()).value("slots", int64_t{-1});
    const int64_t D = meta.value("teacher", json::object()).value("dim", int64_t{-1});
    tf.Expect("frame_index", {DType::kI64}, {T});
    tf.Expect("goal/mask", {DType::kU8}, {T, V, mg[0].get<int64_t>(), mg[1].get<int64_t>()});
    tf.Expect("affordance/tokens", {DType::kF32}, {T, K, kTokens});
    tf.Expect("affordance/valid", {DType::kU8}, {T, K});
    tf.Expect("geometry/features", {gdtype}, {T, V, gg[0].get<int64_t>(), gg[1].get<int64_t>(), D});
    tf.Expect("geometry/valid", {DType::kU8}, {T, V, gg[0].get<int64_t>(), gg[1].get<int64_t>()});
    // The cache must have been made from the artifacts that are committed now.
    const json built_from = meta.value("upstream", json::object());
    for (const auto& [stage, digest] : built_from.items()) {
      const UpstreamOutputs* u = stage == "episode" ? &root : Find(up, stage);
      if (u && digest.is_string() && digest != u->digest) {
        p.Add(kCache, "cache file: made from another " + stage +
                          " output than the committed one (digest " +
                          digest.get<std::string>().substr(0, 12) + "… vs " +
                          u->digest.substr(0, 12) + "…)");
      }
    }
  } else {
    p.Add(kSchema, "cache file: metadata views / geometry_grid / goal_grid / metadata unreadable");
  }
  m["cache"] = {{"file", file.filename().string()}};
}

}  // namespace

ChannelBins TokenChannelBins(int channel) {
  if (channel == 0) return {-0.5, 4.5, 5};
  if (channel == 19) return {-1.5, 1.5, 3};
  return {-1.0, 1.0, 40};
}

const char* TokenChannelName(int channel) {
  static const char* const kNames[kTokenChannels] = {
      "role",       "p(k|a).x",   "p(k|a).y",   "p(k|a).z",   "r6(k|a)[0]",
      "r6(k|a)[1]", "r6(k|a)[2]", "r6(k|a)[3]", "r6(k|a)[4]", "r6(k|a)[5]",
      "p(e|k).x",   "p(e|k).y",   "p(e|k).z",   "r6(e|k)[0]", "r6(e|k)[1]",
      "r6(e|k)[2]", "r6(e|k)[3]", "r6(e|k)[4]", "r6(e|k)[5]", "f"};
  return channel >= 0 && channel < kTokenChannels ? kNames[channel] : "?";
}

int AreaBin(double fraction) {
  if (!(fraction > 0)) return 0;
  const double x = (std::log10(fraction) + 4.0) * kAreaBinsPerDecade;
  return 1 + std::clamp(static_cast<int>(std::floor(x)), 0, kAreaLogBins - 1);
}

double AreaBinLow(int b) {
  return std::pow(10.0, -4.0 + static_cast<double>(b - 1) / kAreaBinsPerDecade);
}

json MeasureEpisode(const std::string& episode_id, const std::map<std::string, UpstreamOutputs>& up,
                    const MeasureOptions& opt) {
  const UpstreamOutputs& root = RootArtifact(up);
  const fs::path doc_path = root.Find("episode.json");
  if (doc_path.empty()) return nullptr;
  const std::string rs = StageOfRoot(up, root);
  Problems p;
  json counts = json::object();
  json m = {{"schema", "giftprep.report_episode"},
            {"schema_version", kMeasureSchemaVersion},
            {"episode_id", episode_id},
            {"root", rs}};
  auto finish = [&]() -> json {
    m["frame_counts"] = counts;
    m["problems"] = p.ToJson();
    return m;
  };
  try {
    const std::string label = rs + "/episode.json";
    auto json_doc = LoadJson(doc_path, label, p);
    if (!json_doc) return finish();
    m["instruction"] = json_doc->value("instruction", json(""));
    m["excluded"] = json_doc->value("excluded", json());
    m["simulator"] = json_doc->value("simulator", json());
    // The typed reader checks every field the measurements below rely on.
    auto parsed = episode::ParseEpisodeDoc(*json_doc, label);
    if (!parsed.ok()) {
      p.Add(kSchema, parsed.status().message());
      return finish();
    }
    const episode::EpisodeDoc& doc = *parsed;
    if (doc.excluded) return finish();  // no frames: nothing else to measure
    Episode ep;
    ep.T = doc.NumFrames();
    m["frames"] = ep.T;
    counts[label] = ep.T;
    ep.poses_from_object_poses = doc.poses_from == episode::PosesFrom::kObjectPoses;
    for (const episode::CameraDoc& c : doc.cameras) {
      ep.cameras.push_back(c.name);
      ep.widths.push_back(c.width);
      ep.heights.push_back(c.height);
    }
    m["views"] = ep.cameras;
    const size_t A = doc.NumEndEffectors();
    for (size_t e = 0; e < doc.NumSceneEntities(); ++e) {
      ep.entity_names.push_back(doc.entities[e].name);
      ep.relevant.push_back(doc.entities[e].relevant);
      ep.fixture.push_back(doc.entities[e].kind == episode::EntityKind::kFixture);
    }
    for (const episode::EndEffectorDoc& ee : doc.end_effectors) ep.ee_names.push_back(ee.name);
    const auto E = static_cast<int64_t>(ep.entity_names.size());
    const auto Ai = static_cast<int64_t>(A);
    const auto V = static_cast<int64_t>(ep.cameras.size());
    const int64_t T = ep.T;

    // frames.safetensors: the privileged state every later stage was made from.
    Frames fr;
    TensorFile frames(rs + "/frames.safetensors", T, p, counts);
    if (frames.Open(root.Find("frames.safetensors"))) {
      if (frames.Expect("frame_index", {DType::kI64}, {T}))
        fr.frame_index = frames.Read<int64_t>("frame_index");
      if (frames.Expect("world_from_entity", {DType::kF64}, {T, E, 7}))
        fr.world_from_entity = frames.Read<double>("world_from_entity");
      frames.Expect("world_from_ee", {DType::kF64}, {T, Ai, 7});
      if (frames.Expect("closure", {DType::kF32}, {T, Ai}))
        fr.closure = frames.Read<float>("closure");
      if (frames.Expect("gripper_command", {DType::kF32}, {T, Ai}, true, false))
        fr.command = frames.Read<float>("gripper_command");
      frames.Expect("contact", {DType::kU8}, {T, Ai, E}, true, false);
      frames.Expect("cam_from_world", {DType::kF64}, {T, V, 3, 4});
      frames.Expect("intrinsics", {DType::kF64}, {V, 3, 3}, false);
      frames.Expect("time", {DType::kF64}, {T}, true, false);
      frames.Expect("fingertip_distance", {DType::kF32}, {T, Ai}, true, false);
      frames.Expect("psnr", {DType::kF32}, {T, V}, true, false);
    }
    TensorFile views(rs + "/views.safetensors", T, p, counts);
    if (views.Open(root.Find("views.safetensors"))) {
      for (size_t v = 0; v < ep.cameras.size(); ++v) {
        const std::string& cam = ep.cameras[v];
        views.Expect(cam + "/rgb", {DType::kU8}, {T, ep.heights[v], ep.widths[v], 3});
        views.Expect(cam + "/depth", {DType::kF32}, {T, ep.heights[v], ep.widths[v]}, true, false);
        views.Expect(cam + "/instance", {DType::kU16}, {T, ep.heights[v], ep.widths[v]}, true,
                     false);
      }
    }
    MeasureGoalMasks(ep, up, m, counts, p);
    MeasureAffordance(ep, fr, up, m, counts, p);
    MeasureFeatures(ep, fr, up, opt, m, counts, p);
    MeasurePoses(ep, fr, up, opt, m, p);
    MeasureCache(ep, up, root, m, counts, p);
  } catch (const json::exception& e) {
    // A key of an unexpected type that the explicit checks above let through.
    p.Add(kSchema, std::string("unexpected JSON content: ") + e.what());
  }
  return finish();
}

}  // namespace giftprep::report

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
#include "stages/affordance/affordance_doc.h"
#include "stages/affordance/tokens.h"
#include "stages/cache/cache_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/goal_masks/goal_masks_doc.h"
#include "stages/teacher_features/features_doc.h"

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
std::array<std::array<double, 3>, 2> Rot6dVectors(const float* v, affordance::Rot6dLayout layout) {
  if (layout ==
      affordance::Rot6dLayout::kColumnsInterleaved) {  // R[:, :2] row-major: col0 = (v0, v2, v4)
    return {{{v[0], v[2], v[4]}, {v[1], v[3], v[5]}}};
  }
  return {{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}}};  // columns (col0, col1) or rows (row0, row1)
}

// max |stored - encode(GramSchmidt(stored))|: 0 for an orthonormal pair, large for garbage.
double Rot6dDecodeError(const float* v, affordance::Rot6dLayout layout) {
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

// The poses the report judges, with object_poses' fit quality where it recorded one.
struct PoseSource {
  std::vector<double> poses;  // [T,E,7]
  std::string source = "replay world_from_entity (privileged simulator poses)";
  std::vector<float> inlier, rmse;  // [T,E] when object_poses records its fit quality
  std::vector<uint8_t> flags;       // [T,E] object_poses' per-frame flag (0 = measured)
  std::vector<uint8_t> reasons;     // [T,E] why a frame has no measurement (0 = it has one)
  std::vector<float> confidence;    // [T,E] 0 on frames without a confident measurement
  std::string quality_reason;       // why there is no fit quality
};

// object_poses: the first tensor file holding world_from_entity [T,E,7], with its per-frame fit
// quality as inlier_ratio / rmse [T,E] when it estimated the poses; else the privileged ones.
PoseSource ReadPoseSource(const Episode& ep, const Frames& fr,
                          const std::map<std::string, UpstreamOutputs>& up, Problems& p) {
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  PoseSource s;
  s.poses = fr.world_from_entity;
  const UpstreamOutputs* op = Find(up, "object_poses");
  s.quality_reason =
      op ? "no object_poses artifact for this episode: its poses are the simulator's privileged "
           "ones, nothing was estimated (object_poses.mode: estimate measures the estimator)"
         : "no object_poses stage in this build: the poses are the simulator's privileged ones";
  if (!op) {
    if (ep.poses_from_object_poses) s.poses.clear();
    return s;
  }
  for (const fs::path& f : op->files) {
    if (f.extension() != ".safetensors") continue;
    json counts = json::object();
    TensorFile tf("object_poses/" + f.filename().string(), T, p, counts);
    if (!tf.Open(f) || !tf.file().Has("world_from_entity")) continue;
    if (tf.Expect("world_from_entity", {DType::kF64}, {T, E, 7})) {
      if (ep.poses_from_object_poses || s.poses.empty()) {
        s.poses = tf.Read<double>("world_from_entity");
        s.source = "object_poses world_from_entity (estimated)";
      }
    }
    if (tf.Expect("inlier_ratio", {DType::kF32}, {T, E}, true, false))
      s.inlier = tf.Read<float>("inlier_ratio");
    for (const char* name : {"rmse_m", "rmse"}) {
      if (s.rmse.empty() && tf.Expect(name, {DType::kF32}, {T, E}, true, false))
        s.rmse = tf.Read<float>(name);
    }
    if (tf.Expect("flag", {DType::kU8}, {T, E}, true, false)) s.flags = tf.Read<uint8_t>("flag");
    if (tf.Expect("measurement", {DType::kU8}, {T, E}, true, false))
      s.reasons = tf.Read<uint8_t>("measurement");
    if (tf.Expect("confidence", {DType::kF32}, {T, E}, true, false))
      s.confidence = tf.Read<float>("confidence");
    if (s.inlier.empty() && s.rmse.empty())
      s.quality_reason = tf.file().path().filename().string() + " records no fit quality";
    break;
  }
  return s;
}

bool AllFinite(const double* v, int n) {
  return std::all_of(v, v + n, [](double x) { return std::isfinite(x); });
}

// Per entity: the largest translation and rotation step per source frame, and where.
json PoseSteps(const Episode& ep, const Frames& fr, const std::vector<double>& poses) {
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  json entities = json::array();
  for (int64_t e = 0; e < E; ++e) {
    double max_t = 0, max_r = 0;
    int64_t at_t = -1, at_r = -1;
    int64_t non_finite = 0;
    for (int64_t t = 0; t < T; ++t) {
      const double* q = &poses[static_cast<size_t>((t * E + e) * 7)];
      if (!AllFinite(q, 7)) {
        ++non_finite;
        continue;
      }
      if (t == 0) continue;
      const double* q0 = &poses[static_cast<size_t>(((t - 1) * E + e) * 7)];
      if (!AllFinite(q0, 7)) continue;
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
    entities.push_back({{"name", ep.entity_names[static_cast<size_t>(e)]},
                        {"relevant", static_cast<bool>(ep.relevant[static_cast<size_t>(e)])},
                        {"max_translation_step_m", max_t},
                        {"translation_frame", at_t},
                        {"max_rotation_step_rad", max_r},
                        {"rotation_frame", at_r},
                        {"non_finite_frames", non_finite}});
  }
  return entities;
}

// Judge only frames that were registered (0 ok, 3 icp_diverged); too few points, no mask and
// interpolated frames have no fit to judge (schemas/object_poses).
bool Fitted(const std::vector<uint8_t>& flags, size_t i) {
  return flags.empty() || flags[i] == 0 || flags[i] == 3;
}

// object_poses' names of its `measurement` reasons (schemas/object_poses).
std::string ReasonName(uint8_t reason) {
  static const char* const kNames[] = {"ok",           "few_points", "no_mask",      "icp_diverged",
                                       "interpolated", "occluded",   "inconsistent", "uncertain"};
  return reason < std::size(kNames) ? kNames[reason] : "reason " + std::to_string(reason);
}

// The frames without a confident measurement (their share of the episode, the count of each
// reason) and the lowest confidence among the confident ones, where object_poses records them.
void AddConfidence(const Episode& ep, const PoseSource& s, int64_t e, json& entry) {
  if (s.flags.empty()) return;
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  int64_t unconfident = 0, lowest_at = -1;
  double lowest = std::numeric_limits<double>::infinity();
  json reasons = json::object();
  for (int64_t t = 0; t < T; ++t) {
    const auto i = static_cast<size_t>(t * E + e);
    if (s.flags[i] != 0) {
      ++unconfident;
      const std::string why = s.reasons.empty() ? "interpolated" : ReasonName(s.reasons[i]);
      reasons[why] = reasons.value(why, 0) + 1;
    } else if (!s.confidence.empty() && s.confidence[i] < lowest) {
      lowest = s.confidence[i];
      lowest_at = t;
    }
  }
  entry["unconfident_frames"] = unconfident;
  entry["unconfident_fraction"] = T > 0 ? static_cast<double>(unconfident) / T : 0.0;
  entry["unconfident_reasons"] = reasons;
  entry["min_confidence"] = lowest_at >= 0 ? json(lowest) : json();
  entry["min_confidence_frame"] = lowest_at;
}

// Fit quality (object_poses): the worst frame per entity.
json PoseQuality(const Episode& ep, const PoseSource& s) {
  if (s.inlier.empty() && s.rmse.empty()) return NotApplicable(s.quality_reason);
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  json q = json::array();
  for (int64_t e = 0; e < E; ++e) {
    double lo = std::numeric_limits<double>::infinity(), hi = -1;
    int64_t lo_at = -1, hi_at = -1, frames = 0, unmeasured = 0;
    for (int64_t t = 0; t < T; ++t) {
      const auto i = static_cast<size_t>(t * E + e);
      if (!Fitted(s.flags, i)) {
        ++unmeasured;
        continue;
      }
      const bool has_i = !s.inlier.empty() && std::isfinite(s.inlier[i]);
      const bool has_r = !s.rmse.empty() && std::isfinite(s.rmse[i]);
      frames += has_i || has_r;
      if (has_i && s.inlier[i] < lo) lo = s.inlier[i], lo_at = t;
      if (has_r && s.rmse[i] > hi) hi = s.rmse[i], hi_at = t;
    }
    if (frames == 0) continue;  // an entity the estimator did not track (a fixture)
    json entry = {{"name", ep.entity_names[static_cast<size_t>(e)]},
                  {"relevant", static_cast<bool>(ep.relevant[static_cast<size_t>(e)])},
                  {"frames", frames},
                  {"unmeasured_frames", unmeasured},
                  {"min_inlier_ratio", lo_at >= 0 ? json(lo) : json()},
                  {"min_inlier_frame", lo_at},
                  {"max_rmse_m", hi_at >= 0 ? json(hi) : json()},
                  {"max_rmse_frame", hi_at}};
    AddConfidence(ep, s, e, entry);
    q.push_back(std::move(entry));
  }
  return {{"source", "object_poses inlier_ratio / rmse"}, {"entities", q}};
}

// Pose tracks for the plots: the relevant entities (every entity when none is), sampled.
json PoseTracks(const Episode& ep, const PoseSource& s, int max_points) {
  const int64_t T = ep.T;
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  json tracks = {{"source", s.source}, {"frames", json::array()}, {"entities", json::array()}};
  std::vector<int64_t> sample;
  const int64_t n = std::min<int64_t>(T, max_points);
  for (int64_t i = 0; i < n; ++i) sample.push_back(n > 1 ? i * (T - 1) / (n - 1) : 0);
  const bool any_relevant =
      std::find(ep.relevant.begin(), ep.relevant.end(), true) != ep.relevant.end();
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(); };
  for (int64_t e = 0; e < E; ++e) {
    if (any_relevant && !ep.relevant[static_cast<size_t>(e)]) continue;
    json xyz = json::array(), qi = json::array(), qr = json::array();
    for (int64_t t : sample) {
      const double* q = &s.poses[static_cast<size_t>((t * E + e) * 7)];
      xyz.push_back({num(q[0]), num(q[1]), num(q[2])});
      const auto i = static_cast<size_t>(t * E + e);
      const bool fitted = Fitted(s.flags, i);  // else a gap
      if (!s.inlier.empty()) qi.push_back(fitted ? num(s.inlier[i]) : json());
      if (!s.rmse.empty()) qr.push_back(fitted ? num(s.rmse[i]) : json());
    }
    tracks["entities"].push_back({{"name", ep.entity_names[static_cast<size_t>(e)]},
                                  {"xyz", xyz},
                                  {"inlier_ratio", s.inlier.empty() ? json() : qi},
                                  {"rmse_m", s.rmse.empty() ? json() : qr}});
  }
  tracks["frames"] = sample;
  return tracks;
}

void MeasurePoses(const Episode& ep, const Frames& fr,
                  const std::map<std::string, UpstreamOutputs>& up, const MeasureOptions& opt,
                  json& m, Problems& p) {
  const PoseSource s = ReadPoseSource(ep, fr, up, p);
  const auto E = static_cast<int64_t>(ep.entity_names.size());
  json not_applicable;
  if (ep.poses_from_object_poses && s.source.starts_with("replay")) {
    not_applicable =
        NotApplicable("the episode's poses come from the object_poses stage (a recording), which " +
                      std::string(Find(up, "object_poses") ? "wrote no world_from_entity for it"
                                                           : "is not part of this build yet"));
  } else if (s.poses.size() != static_cast<size_t>(ep.T * E * 7) ||
             fr.frame_index.size() != static_cast<size_t>(ep.T)) {
    not_applicable = NotApplicable("world_from_entity or frame_index could not be read");
  }
  if (!not_applicable.is_null()) {
    m["poses"] = m["pose_quality"] = not_applicable;
    m["tracks"] = {{"source", s.source}, {"frames", json::array()}, {"entities", json::array()}};
    return;
  }
  m["poses"] = {{"source", s.source}, {"entities", PoseSteps(ep, fr, s.poses)}};
  m["pose_quality"] = PoseQuality(ep, s);
  m["tracks"] = PoseTracks(ep, s, opt.max_track_points);
}

// A stage's document, read by that stage's own parser. A schema_conformance problem names the
// file (as "<stage>/<file>") and the key when it is missing, not JSON, or does not parse.
template <class Doc>
std::optional<Doc> LoadStageDoc(const std::map<std::string, UpstreamOutputs>& up,
                                const std::string& stage, const std::string& file,
                                StatusOr<Doc> (*parse)(const json&, const std::string&),
                                Problems& p) {
  const std::string label = stage + "/" + file;
  const fs::path path = FileOf(up, stage, file);
  if (path.empty()) {
    p.Add(kSchema, label + ": missing (the stage committed no such file)");
    return std::nullopt;
  }
  std::optional<json> j = LoadJson(path, label, p);
  if (!j) return std::nullopt;
  StatusOr<Doc> doc = parse(*j, label);
  if (!doc.ok()) {
    p.Add(kSchema, doc.status().message());
    return std::nullopt;
  }
  return std::move(*doc);
}

// Records the frame count a document states; a frame_counts problem when it is not the episode's.
void CheckFrames(const std::string& label, int64_t frames, int64_t T, json& counts, Problems& p) {
  counts[label] = frames;
  if (frames != T) {
    p.Add(kFrames, label + ": 'frames' is " + std::to_string(frames) + ", the episode has " +
                       std::to_string(T));
  }
}

// Empty frames and covered area of one view's full-resolution goal mask.
struct MaskStats {
  int64_t empty = 0;
  int64_t first_empty = -1;
  int64_t longest_empty_run = 0;
  double mean_area = 0;
  std::vector<int64_t> area_histogram = std::vector<int64_t>(kAreaLogBins + 1, 0);
};

MaskStats MeasureMask(std::span<const std::byte> full, int64_t T, int64_t H, int64_t W) {
  MaskStats s;
  const auto plane = static_cast<size_t>(H * W);
  int64_t run = 0;
  double area_sum = 0;
  for (int64_t t = 0; t < T; ++t) {
    const auto* px = reinterpret_cast<const uint8_t*>(full.data()) + static_cast<size_t>(t) * plane;
    size_t covered = 0;
    for (size_t i = 0; i < plane; ++i) covered += px[i] != 0;
    const double area = plane ? static_cast<double>(covered) / static_cast<double>(plane) : 0;
    area_sum += area;
    ++s.area_histogram[static_cast<size_t>(AreaBin(area))];
    if (covered == 0) {
      ++s.empty;
      if (s.first_empty < 0) s.first_empty = t;
      s.longest_empty_run = std::max(s.longest_empty_run, ++run);
    } else {
      run = 0;
    }
  }
  s.mean_area = T ? area_sum / static_cast<double>(T) : 0.0;
  return s;
}

void MeasureGoalMasks(const Episode& ep, const std::map<std::string, UpstreamOutputs>& up, json& m,
                      json& counts, Problems& p) {
  using goal_masks::GoalMasksDoc;
  const int64_t T = ep.T;
  const std::string label = std::string("goal_masks/") + goal_masks::kGoalMasksDocFile;
  const std::optional<GoalMasksDoc> doc = LoadStageDoc<GoalMasksDoc>(
      up, "goal_masks", goal_masks::kGoalMasksDocFile, &goal_masks::ParseGoalMasksDoc, p);
  if (FileOf(up, "goal_masks", goal_masks::kGoalMasksDocFile).empty()) {
    m["goal_masks"] = NotApplicable("goal_masks wrote nothing for this episode");
    return;
  }
  if (doc) {
    CheckFrames(label, doc->frames, T, counts, p);
    if (doc->views != ep.cameras) {
      p.Add(kSchema, label + ": 'views' " + json(doc->views).dump() +
                         " differ from the episode's cameras " + json(ep.cameras).dump());
    }
  }
  TensorFile tf(std::string("goal_masks/") + goal_masks::kGoalMasksTensorFile, T, p, counts);
  if (!tf.Open(FileOf(up, "goal_masks", goal_masks::kGoalMasksTensorFile))) {
    m["goal_masks"] = NotApplicable("goal_masks.safetensors could not be read");
    return;
  }
  json views = json::object();
  json area_hist = json::object();
  for (size_t v = 0; v < ep.cameras.size(); ++v) {
    const std::string& cam = ep.cameras[v];
    if (doc) {
      const std::vector<int64_t> grid = {T, doc->grid_height, doc->grid_width};
      tf.Expect(goal_masks::GridTensor(cam), {DType::kU8}, grid);
      if (doc->binary_threshold) tf.Expect(goal_masks::GridBinaryTensor(cam), {DType::kU8}, grid);
    }
    const std::string full = goal_masks::FullMaskTensor(cam);
    if (!tf.Expect(full, {DType::kU8}, {T, ep.heights[v], ep.widths[v]})) continue;
    const MaskStats s = MeasureMask(tf.Bytes(full, DType::kU8), T, ep.heights[v], ep.widths[v]);
    views[cam] = {{"frames", T},
                  {"empty_frames", s.empty},
                  {"first_empty_frame", s.first_empty},
                  {"longest_empty_run", s.longest_empty_run},
                  {"mean_area_fraction", s.mean_area}};
    area_hist[cam] = s.area_histogram;
    const auto recorded = doc ? doc->per_view.find(cam) : decltype(doc->per_view.end()){};
    if (doc && recorded != doc->per_view.end() && recorded->second.empty_frames != s.empty) {
      p.Add(kSchema, label + ": per_view." + cam + ".empty_frames is " +
                         std::to_string(recorded->second.empty_frames) + " but '" + full +
                         "' has " + std::to_string(s.empty) + " empty frames");
    }
  }
  m["goal_masks"] = {{"views", views}};
  if (doc && doc->relevant_entities.empty()) {
    m["goal_masks"] = NotApplicable("the episode has no instruction-relevant entity to mask");
  }
  m["mask_area_histogram"] = area_hist;
}

// The tokens of one episode, [T,K,kTokens] with validity [T,K].
struct TokenGrid {
  const std::vector<float>& tokens;
  const std::vector<uint8_t>& valid;
  int64_t T = 0;
  int64_t K = 0;
  const float* At(int64_t t, int64_t k) const {
    return &tokens[static_cast<size_t>((t * K + k) * kTokens)];
  }
  bool Valid(int64_t t, int64_t k) const { return valid[static_cast<size_t>(t * K + k)] != 0; }
};

// Per slot: the role and the end effector (index into the episode's, -1: none) as assigned.
struct SlotRoles {
  std::vector<int> role;
  std::vector<int64_t> ee;
};

SlotRoles RolesOf(const affordance::AffordanceDoc& doc, const Episode& ep) {
  SlotRoles r{std::vector<int>(static_cast<size_t>(doc.slots), affordance::kPadding),
              std::vector<int64_t>(static_cast<size_t>(doc.slots), -1)};
  for (const affordance::SlotRecord& s : doc.slot_assignment) {
    const auto k = static_cast<size_t>(s.index);
    r.role[k] = s.role;
    for (size_t a = 0; a < ep.ee_names.size(); ++a) {
      if (ep.ee_names[a] == s.end_effector) r.ee[k] = static_cast<int64_t>(a);
    }
  }
  return r;
}

// Why a valid token breaks the layout (role, f), or "" when it does not.
std::string TokenLayoutProblem(const float* tok, int assigned_role) {
  const int role = static_cast<int>(std::lround(tok[0]));
  const float f = tok[kTokens - 1];
  if (tok[0] != static_cast<float>(role) || role < 1 || role > 4) {
    return "role " + json(tok[0]).dump() + " is not 1..4 in a valid slot";
  }
  if (role != assigned_role) {
    return "role " + std::to_string(role) + " differs from slot_assignment's " +
           std::to_string(assigned_role);
  }
  if (role >= affordance::kAnchor && f != -1.0f) {
    return "an object slot has f = " + json(f).dump() + ", expected -1";
  }
  if (role <= affordance::kRightEndEffector && f != 0.0f && f != 1.0f) {
    return "an end-effector slot has f = " + json(f).dump() + ", expected 0 or 1";
  }
  return "";
}

// Per-channel histograms of the valid tokens (TokenChannelBins), with under- and overflow.
class TokenHistogram {
 public:
  TokenHistogram() : hist_(kTokenChannels), under_(kTokenChannels, 0), over_(kTokenChannels, 0) {
    for (int c = 0; c < kTokenChannels; ++c)
      hist_[static_cast<size_t>(c)].assign(static_cast<size_t>(TokenChannelBins(c).bins), 0);
  }
  void Add(const float* tok) {
    for (int c = 0; c < kTokenChannels; ++c) {
      const auto i = static_cast<size_t>(c);
      const ChannelBins b = TokenChannelBins(c);
      const double x = (tok[c] - b.lo) / (b.hi - b.lo) * b.bins;
      if (x < 0) {
        ++under_[i];
      } else if (x < b.bins) {
        ++hist_[i][static_cast<size_t>(x)];
      } else if (tok[c] == b.hi) {  // the top edge is inclusive (f = 1, rotation entries of 1)
        ++hist_[i][static_cast<size_t>(b.bins - 1)];
      } else {
        ++over_[i];
      }
    }
  }
  json ToJson() const {
    json out = json::array();
    for (size_t c = 0; c < hist_.size(); ++c) {
      out.push_back({{"counts", hist_[c]}, {"underflow", under_[c]}, {"overflow", over_[c]}});
    }
    return out;
  }

 private:
  std::vector<std::vector<int64_t>> hist_;
  std::vector<int64_t> under_, over_;
};

// 6-D rotations (decode error), token layout and histograms over every valid token.
void MeasureTokens(const TokenGrid& g, const SlotRoles& roles, affordance::Rot6dLayout layout,
                   json& m, Problems& p) {
  double max_err = 0;
  int64_t err_frame = -1, err_slot = -1, non_finite = 0, checked = 0, layout_problems = 0;
  std::string err_block;
  std::string first_layout_problem;
  TokenHistogram hist;
  auto layout_problem = [&](int64_t t, int64_t k, const std::string& what) {
    if (layout_problems++ == 0) {
      first_layout_problem =
          "frame " + std::to_string(t) + " slot " + std::to_string(k) + ": " + what;
    }
  };
  for (int64_t t = 0; t < g.T; ++t) {
    for (int64_t k = 0; k < g.K; ++k) {
      const float* tok = g.At(t, k);
      if (!g.Valid(t, k)) {
        if (std::any_of(tok, tok + kTokens, [](float x) { return x != 0.0f; })) {
          layout_problem(t, k, "a padding slot (valid 0) is not zero");
        }
        continue;
      }
      if (!std::all_of(tok, tok + kTokens, [](float x) { return std::isfinite(x); })) {
        ++non_finite;
        max_err = std::numeric_limits<double>::infinity();
        if (err_frame < 0) err_frame = t, err_slot = k, err_block = "non-finite value";
        continue;
      }
      hist.Add(tok);
      const std::string problem = TokenLayoutProblem(tok, roles.role[static_cast<size_t>(k)]);
      if (!problem.empty()) layout_problem(t, k, problem);
      for (int block : {4, 13}) {
        const double err = Rot6dDecodeError(tok + block, layout);
        ++checked;
        if (err > max_err || err_frame < 0) {
          max_err = std::max(max_err, err);
          err_frame = t, err_slot = k, err_block = block == 4 ? "r6(k|a)" : "r6(e(k)|k)";
        }
      }
    }
  }
  if (layout_problems > 0) {
    p.Add(kSchema, std::string("affordance/") + affordance::kAffordanceTensorFile + ": " +
                       std::to_string(layout_problems) +
                       " token(s) break the token layout, first at " + first_layout_problem);
  }
  m["rot6d"] = {{"layout", affordance::Rot6dLayoutName(layout)},
                {"rotations_checked", checked},
                {"max_error", std::isfinite(max_err) ? json(max_err) : json("inf")},
                {"frame", err_frame},
                {"slot", err_slot},
                {"block", err_block},
                {"non_finite_tokens", non_finite}};
  m["token_histogram"] = hist.ToJson();
}

// The end effector in the anchor's frame at the grasp (the anchor frame).
json MeasureGrasp(const Episode& ep, const affordance::AffordanceDoc& doc, int64_t anchor_index,
                  const SlotRoles& roles, const TokenGrid& g) {
  const int64_t anchor_slot = doc.AnchorSlot();
  const int64_t frame = doc.anchor.frame;
  if (anchor_slot < 0) return NotApplicable("no slot has the anchor role");
  if (anchor_index >= 0 && ep.fixture[static_cast<size_t>(anchor_index)]) {
    // Its origin says nothing about where it is grasped: a cabinet's drawer handle is ~0.3 m away.
    return NotApplicable("the anchor " + doc.anchor.entity +
                         " is a fixture, grasped at a part far from its origin");
  }
  if (frame < 0 || frame >= g.T) {
    return NotApplicable("the anchor has no frame (from: " + doc.anchor.from + ")");
  }
  if (!g.Valid(frame, anchor_slot)) {
    return NotApplicable("the anchor slot is not valid at the anchor frame");
  }
  const float* tok = g.At(frame, anchor_slot);
  const double d =
      std::sqrt(static_cast<double>(tok[10]) * tok[10] + static_cast<double>(tok[11]) * tok[11] +
                static_cast<double>(tok[12]) * tok[12]);
  const int64_t a = roles.ee[static_cast<size_t>(anchor_slot)];
  return {{"distance_m", std::isfinite(d) ? json(d) : json("nan")},
          {"frame", frame},
          {"slot", anchor_slot},
          {"end_effector", a >= 0 ? json(ep.ee_names[static_cast<size_t>(a)]) : json()}};
}

// Each end-effector slot's f against the recorded gripper state.
json MeasureClosure(const Episode& ep, const Frames& fr, const SlotRoles& roles,
                    const TokenGrid& g) {
  const int64_t T = g.T;
  const auto A = static_cast<int64_t>(ep.ee_names.size());
  json slots = json::array();
  for (int64_t k = 0; k < g.K; ++k) {
    const int role = roles.role[static_cast<size_t>(k)];
    if (role != affordance::kLeftEndEffector && role != affordance::kRightEndEffector) continue;
    const int64_t a = roles.ee[static_cast<size_t>(k)];
    if (a < 0 || fr.closure.size() != static_cast<size_t>(T * A)) {
      slots.push_back(
          {{"slot", k}, {"not_applicable", "no gripper state for this slot's end effector"}});
      continue;
    }
    bool command = fr.command.size() == static_cast<size_t>(T * A);
    bool closure_known = true;
    for (int64_t t = 0; t < T; ++t) {
      const auto i = static_cast<size_t>(t * A + a);
      command = command && std::isfinite(fr.command[i]);
      closure_known = closure_known && std::isfinite(fr.closure[i]);
    }
    if (!command && !closure_known) {
      slots.push_back({{"slot", k},
                       {"not_applicable",
                        "the end effector has no finger joints and no gripper command: its "
                        "closure is unknown"}});
      continue;
    }
    int64_t frames = 0, mismatches = 0, first = -1;
    for (int64_t t = 0; t < T; ++t) {
      if (!g.Valid(t, k)) continue;
      const auto i = static_cast<size_t>(t * A + a);
      const bool state = command ? fr.command[i] > 0 : fr.closure[i] > 0.5f;
      ++frames;
      if ((g.At(t, k)[kTokens - 1] > 0.5f) != state) {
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
  return slots.empty() ? NotApplicable("no end-effector slot") : json{{"slots", slots}};
}

// The anchor as affordance.json names it, located among the episode's scene entities.
int64_t MeasureAnchor(const Episode& ep, const affordance::AffordanceDoc& doc,
                      const std::string& label, json& m, Problems& p) {
  int64_t index = -1;
  if (doc.anchor.entity.empty()) {  // the world: a scene without objects
    m["anchor"] = NotApplicable("the anchor is the world (" + doc.anchor.from + ")");
    return index;
  }
  for (size_t e = 0; e < ep.entity_names.size(); ++e) {
    if (ep.entity_names[e] == doc.anchor.entity) index = static_cast<int64_t>(e);
  }
  if (index < 0) {
    p.Add(kSchema, label + ": anchor.entity '" + doc.anchor.entity +
                       "' is not a scene entity of the episode");
  }
  m["anchor"] = {{"entity", doc.anchor.entity},
                 {"entity_index", index},
                 {"relevant", index >= 0 && ep.relevant[static_cast<size_t>(index)]},
                 {"frame", doc.anchor.frame},
                 {"from", doc.anchor.from},
                 {"frames", ep.T}};
  return index;
}

void MeasureAffordance(const Episode& ep, const Frames& fr,
                       const std::map<std::string, UpstreamOutputs>& up, json& m, json& counts,
                       Problems& p) {
  using affordance::AffordanceDoc;
  const int64_t T = ep.T;
  const auto A = static_cast<int64_t>(ep.ee_names.size());
  const json na = NotApplicable("affordance wrote nothing readable for this episode");
  m["anchor"] = m["rot6d"] = m["grasp"] = m["closure"] = na;
  const std::string label = std::string("affordance/") + affordance::kAffordanceDocFile;
  const std::optional<AffordanceDoc> doc = LoadStageDoc<AffordanceDoc>(
      up, "affordance", affordance::kAffordanceDocFile, &affordance::ParseAffordanceDoc, p);
  if (!doc) return;
  CheckFrames(label, doc->frames, T, counts, p);
  const int64_t anchor_index = MeasureAnchor(ep, *doc, label, m, p);
  const SlotRoles roles = RolesOf(*doc, ep);
  const int64_t K = doc->slots;

  TensorFile tf(std::string("affordance/") + affordance::kAffordanceTensorFile, T, p, counts);
  if (!tf.Open(FileOf(up, "affordance", affordance::kAffordanceTensorFile))) return;
  const bool have_tokens = tf.Expect(affordance::kTokensTensor, {DType::kF32}, {T, K, kTokens});
  const bool have_valid = tf.Expect(affordance::kValidTensor, {DType::kU8}, {T, K});
  tf.Expect(affordance::kClosureTensor, {DType::kU8}, {T, A});
  if (!have_tokens || !have_valid) {
    m["rot6d"] = m["grasp"] = m["closure"] =
        NotApplicable("affordance.safetensors has no readable tokens / valid");
    return;
  }
  const std::vector<float> tokens = tf.Read<float>(affordance::kTokensTensor);
  const std::vector<uint8_t> valid = tf.Read<uint8_t>(affordance::kValidTensor);
  const TokenGrid grid{tokens, valid, T, K};
  MeasureTokens(grid, roles, doc->rotation_layout, m, p);
  m["grasp"] = MeasureGrasp(ep, *doc, anchor_index, roles, grid);
  m["closure"] = MeasureClosure(ep, fr, roles, grid);
}

// Non-finite, saturated and largest values of an F16 / BF16 tensor.
struct HalfScan {
  int64_t nan = 0;
  int64_t inf = 0;
  int64_t saturated = 0;  // F16 values at or above the saturation level
  double max_abs = 0;
  std::optional<size_t> first_bad;  // flat index of the first non-finite value
  float first_bad_value = 0;
};

HalfScan ScanHalves(std::span<const std::byte> bytes, DType dtype, double saturation_level) {
  HalfScan s;
  const size_t n = bytes.size() / 2;
  const auto* bits = reinterpret_cast<const uint16_t*>(bytes.data());
  const double level = saturation_level * kHalfMax;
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
        s.max_abs = std::max(s.max_abs, a);
        s.saturated += dtype == DType::kF16 && a >= level;
        continue;
      }
      (std::isnan(v) ? s.nan : s.inf) += 1;
      if (!s.first_bad) s.first_bad = begin + i, s.first_bad_value = v;
    }
  }
  return s;
}

// Where a flat index of features [T,V,h,w,D] points.
json FeaturePosition(size_t index, const teacher_features::FeaturesDoc& doc, float value) {
  const auto D = static_cast<size_t>(doc.dim);
  const auto w = static_cast<size_t>(doc.grid_width);
  const auto h = static_cast<size_t>(doc.grid_height);
  const size_t V = doc.views.size();
  const size_t c = index % D;
  index /= D;
  const size_t x = index % w;
  index /= w;
  const size_t y = index % h;
  index /= h;
  return {{"frame", static_cast<int64_t>(index / V)},
          {"view", doc.views[index % V]},
          {"row", static_cast<int64_t>(y)},
          {"column", static_cast<int64_t>(x)},
          {"channel", static_cast<int64_t>(c)},
          {"value", std::isnan(value) ? "NaN" : (value > 0 ? "+Inf" : "-Inf")}};
}

void MeasureFeatures(const Episode& ep, const Frames& fr,
                     const std::map<std::string, UpstreamOutputs>& up, const MeasureOptions& opt,
                     json& m, json& counts, Problems& p) {
  using teacher_features::FeaturesDoc;
  const int64_t T = ep.T;
  m["features"] = NotApplicable("teacher_features wrote nothing readable for this episode");
  const std::string label = std::string("teacher_features/") + teacher_features::kFeaturesDocFile;
  const std::optional<FeaturesDoc> doc =
      LoadStageDoc<FeaturesDoc>(up, "teacher_features", teacher_features::kFeaturesDocFile,
                                &teacher_features::ParseFeaturesDoc, p);
  if (!doc) return;
  CheckFrames(label, doc->frames, T, counts, p);
  const auto V = static_cast<int64_t>(doc->views.size());
  const int64_t h = doc->grid_height, w = doc->grid_width, D = doc->dim;
  m["primary_view"] = V > 0 ? json(doc->views[0]) : json();
  TensorFile tf(std::string("teacher_features/") + teacher_features::kFeaturesTensorFile, T, p,
                counts);
  if (!tf.Open(FileOf(up, "teacher_features", teacher_features::kFeaturesTensorFile))) return;
  tf.Expect(teacher_features::kValidTensor, {DType::kU8}, {T, V, h, w});
  if (tf.Expect(teacher_features::kFrameIndexTensor, {DType::kI64}, {T}) &&
      !fr.frame_index.empty() &&
      tf.Read<int64_t>(teacher_features::kFrameIndexTensor) != fr.frame_index) {
    p.Add(kFrames,
          "teacher_features/features.safetensors: frame_index differs from the episode's "
          "(built from another episode artifact?)");
  }
  if (!tf.Expect(teacher_features::kFeaturesTensor, {doc->dtype}, {T, V, h, w, D})) return;
  const std::span<const std::byte> bytes = tf.Bytes(teacher_features::kFeaturesTensor, doc->dtype);
  const HalfScan s = ScanHalves(bytes, doc->dtype, opt.saturation_level);
  json invalid = json::object();
  for (const auto& [view, pv] : doc->per_view) invalid[view] = pv.invalid_fraction;
  m["features"] = {{"teacher_id", doc->teacher_id},
                   {"dtype", std::string(DTypeName(doc->dtype))},
                   {"values", bytes.size() / 2},
                   {"nan", s.nan},
                   {"inf", s.inf},
                   {"first_non_finite",
                    s.first_bad ? FeaturePosition(*s.first_bad, *doc, s.first_bad_value) : json()},
                   {"max_abs", s.max_abs},
                   {"saturation_level", opt.saturation_level},
                   {"saturated", s.saturated},
                   {"fp16_overflow", teacher_features::ToJson(doc->fp16_overflow)},
                   {"invalid_fraction", invalid}};
}

// The cache file's tensors against its header, and the header against the committed artifacts.
void CheckCacheHeader(const cache::CacheFileHeader& h, int64_t T,
                      const std::map<std::string, UpstreamOutputs>& up, const UpstreamOutputs& root,
                      TensorFile& tf, json& counts, Problems& p) {
  counts["cache file metadata"] = h.frames;
  if (h.frames != T) {
    p.Add(kFrames, "cache file: metadata frames " + std::to_string(h.frames) +
                       ", the episode has " + std::to_string(T));
  }
  for (const TensorSpec& spec : cache::CacheTensorSpecs(h)) {
    tf.Expect(spec.name, {spec.dtype}, spec.shape);
  }
  // The cache must have been made from the artifacts that are committed now.
  for (const auto& [stage, digest] : h.upstream) {
    const UpstreamOutputs* u = stage == "episode" ? &root : Find(up, stage);
    if (u && digest != u->digest) {
      p.Add(kCache, "cache file: made from another " + stage +
                        " output than the committed one (digest " + digest.substr(0, 12) + "… vs " +
                        u->digest.substr(0, 12) + "…)");
    }
  }
}

void MeasureCache(const Episode& ep, const std::map<std::string, UpstreamOutputs>& up,
                  const UpstreamOutputs& root, json& m, json& counts, Problems& p) {
  const UpstreamOutputs* cache = Find(up, "cache");
  fs::path file;
  if (cache) {
    for (const fs::path& f : cache->files)
      if (f.extension() == ".safetensors") file = f;
  }
  m["cache"] = nullptr;
  if (file.empty()) {
    p.Add(kCache, "cache: no cache file was committed for this episode");
    return;
  }
  const std::string label = "cache/" + file.filename().string();
  TensorFile tf(label, ep.T, p, counts, kCache);
  if (!tf.Open(file)) return;
  StatusOr<cache::CacheFileHeader> header =
      cache::ParseCacheFileHeader(tf.file().metadata(), label);
  if (header.ok()) {
    CheckCacheHeader(*header, ep.T, up, root, tf, counts, p);
  } else {
    p.Add(kSchema, header.status().message());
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

std::string TokenChannelLabel(int channel) {
  static const char* const kAxes[] = {"x", "y", "z"};
  auto entry = [](int i) { return ", entry " + std::to_string(i + 1) + " of 6"; };
  if (channel == 0) return "role of slot k (1, 2 end effectors; 3 anchor; 4 other object)";
  if (channel >= 1 && channel <= 3) {
    return std::string("position of slot k in the anchor frame, ") + kAxes[channel - 1] + " (m)";
  }
  if (channel >= 4 && channel <= 9)
    return "rotation of slot k in the anchor frame" + entry(channel - 4);
  if (channel >= 10 && channel <= 12) {
    return std::string("position of slot k's end effector in the slot's frame, ") +
           kAxes[channel - 10] + " (m)";
  }
  if (channel >= 13 && channel <= 18) {
    return "rotation of slot k's end effector in the slot's frame" + entry(channel - 13);
  }
  if (channel == kTokenChannels - 1) return "closure f (-1 object; 0 open, 1 closed)";
  return "?";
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
  const fs::path doc_path = root.Find(episode::kDocFile);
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
    const std::string label = rs + "/" + episode::kDocFile;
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
    TensorFile frames(rs + "/" + episode::kFramesFile, T, p, counts);
    if (frames.Open(root.Find(episode::kFramesFile))) {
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
    TensorFile views(rs + "/" + episode::kViewsFile, T, p, counts);
    if (views.Open(root.Find(episode::kViewsFile))) {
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

#include "stages/object_poses/pose_stage.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/episode/pose.h"
#include "stages/object_poses/estimator.h"
#include "stages/object_poses/object_poses_options.h"

namespace giftprep::object_poses {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The estimator's symmetry; "unknown" (simulation) is taken as none.
Symmetry SymmetryOf(const episode::SymmetryDoc& s) {
  const Eigen::Vector3d axis =
      s.axis ? Eigen::Vector3d((*s.axis)[0], (*s.axis)[1], (*s.axis)[2]) : Eigen::Vector3d::UnitZ();
  if (s.type == "continuous") return Symmetry::Continuous(axis);
  if (s.type == "discrete") return Symmetry::Discrete(axis, s.order);
  return Symmetry::None();
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const auto i =
      static_cast<size_t>(std::min<double>(v.size() - 1, std::floor(q * (v.size() - 1) + 0.5)));
  return v[i];
}

class ObjectPosesStage : public Stage {
 public:
  ObjectPosesStage() {
    info_.name = "object_poses";
    info_.code_version = kObjectPosesCodeVersion;
    info_.schema_version = "object_poses/1";
    info_.config_keys = {"object_poses"};
    info_.upstream = {"replay", "ingest"};
    // Every source kind: recordings need their poses estimated, and `mode: estimate` estimates a
    // simulation's too, to measure the estimator against the privileged poses.
    info_.options_schema = ObjectPosesOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseObjectPosesOptions(LookupDotted(config, "object_poses")).status();
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  StageInfo info_;
};

// The camera to estimate from: `object_poses.camera`, else the episode's first.
StatusOr<size_t> ChooseCamera(const episode::EpisodeDoc& doc, const std::string& wanted,
                              const std::string& episode_id, const fs::path& doc_path) {
  if (doc.cameras.empty()) {
    return InvalidInput(doc_path.string() + ": cameras: the episode has none");
  }
  if (wanted.empty()) return size_t{0};
  const int found = doc.CameraIndex(wanted);
  if (found < 0) {
    return InvalidConfig("object_poses.camera: '" + wanted + "' is not a camera of episode " +
                         episode_id);
  }
  return static_cast<size_t>(found);
}

// The estimator's view of an episode: camera v's depth and instance ids (pointing into `views`,
// which must outlive it), its intrinsics with the estimator's integer pixel centres, the
// camera's pose per frame, the end effectors and the scene objects.
StatusOr<EpisodeInput> EstimatorInputOf(const episode::EpisodeDoc& doc, size_t v,
                                        const SafetensorsFile& frames, const SafetensorsFile& views,
                                        const fs::path& workspace_root) {
  const episode::CameraDoc& cam = doc.cameras[v];
  const auto V = static_cast<int64_t>(doc.cameras.size());
  const int64_t T = doc.NumFrames();
  const int64_t H = cam.height;
  const int64_t W = cam.width;
  const size_t A = doc.NumEndEffectors();
  GP_ASSIGN_OR_RETURN(auto depth, views.Bytes(cam.name + "/depth", DType::kF32, {T, H, W}));
  GP_ASSIGN_OR_RETURN(auto instance, views.Bytes(cam.name + "/instance", DType::kU16, {T, H, W}));
  GP_ASSIGN_OR_RETURN(auto K, frames.Read<double>("intrinsics", {V, 3, 3}));
  GP_ASSIGN_OR_RETURN(auto cam_from_world, frames.Read<double>("cam_from_world", {T, V, 3, 4}));
  GP_ASSIGN_OR_RETURN(auto world_from_ee,
                      frames.Read<double>("world_from_ee", {T, static_cast<int64_t>(A), 7}));
  GP_ASSIGN_OR_RETURN(auto closure, frames.Read<float>("closure", {T, static_cast<int64_t>(A)}));

  EpisodeInput input;
  input.camera.width = static_cast<int>(W);
  input.camera.height = static_cast<int>(H);
  const double* k = &K[v * 9];
  input.camera.fx = k[0];
  input.camera.fy = k[4];
  input.camera.cx = k[2];
  input.camera.cy = k[5];
  if (cam.pixel_centres == episode::PixelCentres::kHalfInteger) {
    // Half-integer centres (MuJoCo: cx = W/2) sit +0.5 from the estimator's integer ones
    // (OpenCV).
    input.camera.cx -= 0.5;
    input.camera.cy -= 0.5;
  }
  input.camera.distortion = cam.distortion;
  const auto* depth_m = reinterpret_cast<const float*>(depth.data());
  const auto* ids = reinterpret_cast<const uint16_t*>(instance.data());
  const auto pixels = static_cast<size_t>(H * W);
  for (size_t t = 0; t < static_cast<size_t>(T); ++t) {
    FrameObservation f;
    f.depth_m = depth_m + t * pixels;
    f.instance = ids + t * pixels;
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    const double* c = &cam_from_world[(t * static_cast<size_t>(V) + v) * 12];
    for (int r = 0; r < 3; ++r)
      for (int cc = 0; cc < 4; ++cc) m(r, cc) = c[r * 4 + cc];
    f.world_from_cam = Eigen::Isometry3d(m).inverse();
    input.frames.push_back(f);
    RobotFrame rf;
    for (size_t a = 0; a < A; ++a) {
      rf.world_from_ee.push_back(episode::PoseFromXyzWxyz(&world_from_ee[(t * A + a) * 7]));
      const float g = closure[t * A + a];
      rf.gripper_closure.push_back(std::isfinite(g) ? g : 0.0);
    }
    input.robot.push_back(std::move(rf));
  }
  for (size_t e = 0; e < doc.NumSceneEntities(); ++e) {
    const episode::EntityDoc& entity = doc.entities[e];
    ObjectSpec o;
    o.name = entity.name;
    o.instance_id = static_cast<uint16_t>(entity.instance_id);
    if (entity.mesh && !entity.mesh->empty()) {
      const fs::path mesh(*entity.mesh);
      o.mesh = mesh.is_absolute() ? mesh : workspace_root / mesh;
    }
    o.symmetry = SymmetryOf(entity.symmetry);
    input.objects.push_back(std::move(o));
  }
  return input;
}

// The poses and per-frame quality of every entity, [T, E, ...] frame-major.
struct PoseTensors {
  std::vector<double> poses, raw;  // [T,E,7]
  std::vector<float> inliers, rmse, visible_fraction, confidence;
  std::vector<int32_t> visible;
  std::vector<uint8_t> flags, measurement, held;
  std::vector<float> ee_surface;  // [T,E,A]
};

PoseTensors TensorsOf(const EpisodeResult& result, int64_t T, size_t E, size_t A) {
  PoseTensors p;
  const size_t n = static_cast<size_t>(T) * E;
  p.poses.resize(n * 7);
  p.raw.resize(n * 7);
  p.inliers.resize(n);
  p.rmse.resize(n);
  p.visible.resize(n);
  p.visible_fraction.resize(n);
  p.confidence.resize(n);
  p.flags.resize(n);
  p.measurement.resize(n);
  p.held.resize(n);
  p.ee_surface.assign(n * A, std::nanf(""));
  for (size_t e = 0; e < E; ++e) {
    const ObjectTrack& track = result.objects[e];
    for (int64_t t = 0; t < T; ++t) {
      const size_t i = static_cast<size_t>(t) * E + e;
      episode::PoseToXyzWxyz(track.world_from_object[static_cast<size_t>(t)], &p.poses[i * 7]);
      episode::PoseToXyzWxyz(track.world_from_object_raw[static_cast<size_t>(t)], &p.raw[i * 7]);
      const FrameQuality& q = track.quality[static_cast<size_t>(t)];
      p.inliers[i] = static_cast<float>(q.inlier_ratio);
      p.rmse[i] = static_cast<float>(q.rmse_m);
      p.visible[i] = q.visible_points;
      p.visible_fraction[i] = static_cast<float>(q.visible_fraction);
      p.confidence[i] = static_cast<float>(q.confidence);
      p.flags[i] = static_cast<uint8_t>(q.flag);
      p.measurement[i] = static_cast<uint8_t>(q.measurement);
      p.held[i] = q.held ? 1 : 0;
      const std::vector<double>& surface = track.ee_surface_distance_m[static_cast<size_t>(t)];
      for (size_t a = 0; a < A && a < surface.size(); ++a)
        p.ee_surface[i * A + a] = static_cast<float>(surface[a]);
    }
  }
  return p;
}

Status WritePoseTensors(const fs::path& path, const PoseTensors& p, int64_t T, size_t E, size_t A,
                        const std::string& episode_id) {
  const auto Ei = static_cast<int64_t>(E);
  return WriteSafetensors(
      path,
      {MakeTensorView("world_from_entity", p.poses, {T, Ei, 7}),
       MakeTensorView("world_from_entity_raw", p.raw, {T, Ei, 7}),
       MakeTensorView("inlier_ratio", p.inliers, {T, Ei}),
       MakeTensorView("rmse_m", p.rmse, {T, Ei}),
       MakeTensorView("visible_points", p.visible, {T, Ei}),
       MakeTensorView("visible_fraction", p.visible_fraction, {T, Ei}),
       MakeTensorView("confidence", p.confidence, {T, Ei}),
       MakeTensorView("flag", p.flags, {T, Ei}),
       MakeTensorView("measurement", p.measurement, {T, Ei}),
       MakeTensorView("held", p.held, {T, Ei}),
       MakeTensorView("ee_surface_distance_m", p.ee_surface, {T, Ei, static_cast<int64_t>(A)})},
      {{"schema", "giftprep.object_poses"}, {"schema_version", "1"}, {"episode_id", episode_id}});
}

// A simulated episode's estimate against its privileged poses ([T,E,7]): translation and
// rotation (modulo symmetry) errors of a model-based track; model-free, the tracking error of
// the first observed centroid (estimator.h).
json ErrorVsPrivileged(const ObjectTrack& track, size_t e, size_t E,
                       const std::vector<double>& privileged, const Symmetry& symmetry) {
  std::vector<double> t_err, r_err, c_err;
  for (size_t t = 0; t < track.world_from_object.size(); ++t) {
    const Eigen::Isometry3d gt = episode::PoseFromXyzWxyz(&privileged[(t * E + e) * 7]);
    const Eigen::Isometry3d& est = track.world_from_object[t];
    if (track.model_based) {
      t_err.push_back((est.translation() - gt.translation()).norm());
      r_err.push_back(RotationErrorModuloSymmetry(est.linear(), gt.linear(), symmetry));
    } else if (track.first_observed_frame >= 0) {
      const auto t0 = static_cast<size_t>(track.first_observed_frame);
      const Eigen::Isometry3d gt0 = episode::PoseFromXyzWxyz(&privileged[(t0 * E + e) * 7]);
      const Eigen::Vector3d c0 = track.world_from_object[t0].translation();
      c_err.push_back((est.translation() - gt * gt0.inverse() * c0).norm());
    }
  }
  if (track.model_based) {
    return {
        {"translation_m", {{"median", Percentile(t_err, 0.5)}, {"p95", Percentile(t_err, 0.95)}}},
        {"rotation_deg_modulo_symmetry",
         {{"median", Percentile(r_err, 0.5) * 180 / M_PI},
          {"p95", Percentile(r_err, 0.95) * 180 / M_PI}}}};
  }
  return {{"centroid_tracking_m",
           {{"median", Percentile(c_err, 0.5)}, {"p95", Percentile(c_err, 0.95)}}}};
}

// One entity's entry in poses.json: method, measured frames and the count of each flag.
json EntryOf(const ObjectTrack& track) {
  json counts = json::object();
  json reasons = json::object();
  for (const FrameQuality& q : track.quality) {
    const std::string flag = PoseFlagName(q.flag);
    counts[flag] = counts.value(flag, 0) + 1;
    const std::string reason = PoseFlagName(q.measurement);
    reasons[reason] = reasons.value(reason, 0) + 1;
  }
  json entry = {{"name", track.name},
                {"method", track.model_based ? "model_based" : "model_free"},
                {"observed_frames", track.observed_frames},
                {"first_observed_frame", track.first_observed_frame},
                {"flags", counts},
                {"measurements", reasons}};
  if (!track.smoothing_error.empty()) entry["smoothing_error"] = track.smoothing_error;
  return entry;
}

// Warnings for the run log: a failed smoother, a relevant entity mostly unmeasured.
void WarnAbout(const ObjectTrack& track, bool relevant, int64_t T, double fraction_warn,
               OutputSink& sink) {
  if (!track.smoothing_error.empty()) {
    sink.Warn("object_poses: " + track.name + ": smoothing failed (" + track.smoothing_error +
              "); its poses are the unsmoothed measurements");
  }
  const int64_t unmeasured = T - track.observed_frames;
  if (relevant && T > 0 &&
      static_cast<double>(unmeasured) / static_cast<double>(T) > fraction_warn) {
    sink.Warn("object_poses: " + track.name + " has no usable measurement in " +
              std::to_string(unmeasured) + " of " + std::to_string(T) +
              " frames (filled by the smoother, flagged)");
  }
}

json PosesDoc(const std::string& episode_id, int64_t T, const std::string& camera, bool recording,
              json per_entity) {
  return {{"schema", "giftprep.object_poses"},
          {"schema_version", 1},
          {"episode_id", episode_id},
          {"frames", T},
          {"camera", camera},
          {"source", recording ? "recording" : "simulation (estimate on rendered depth)"},
          {"entities", std::move(per_entity)},
          {"flags",
           "0 ok, 1 few_points, 2 no_mask, 3 icp_diverged, 4 interpolated, 5 occluded, "
           "6 inconsistent"},
          {"conventions",
           {{"world_from_entity", "x y z qw qx qy qz, metres; NaN for an entity never measured"},
            {"raw", "per-frame registration before smoothing (NaN where unmeasured)"}}}};
}

Status ObjectPosesStage::RunEpisode(EpisodeContext& ctx) {
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact
  const episode::EpisodeDoc& doc = artifact->doc;
  GP_ASSIGN_OR_RETURN(const ObjectPosesOptions opt,
                      ParseObjectPosesOptions(ctx.Option("object_poses")));
  const bool recording = doc.poses_from == episode::PosesFrom::kObjectPoses;
  const bool estimate_sim = opt.mode == ObjectPosesOptions::Mode::kEstimate;
  if (!recording && !estimate_sim) return Status::Ok();  // privileged poses serve as they are
  if (doc.excluded) return Status::Ok();
  const EstimatorOptions& options = opt.estimator;

  GP_ASSIGN_OR_RETURN(const size_t v,
                      ChooseCamera(doc, opt.camera, ctx.episode.id, artifact->doc_path));
  const std::string& camera = doc.cameras[v].name;
  const int64_t T = doc.NumFrames();
  const size_t A = doc.NumEndEffectors();
  const size_t E = doc.NumSceneEntities();
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(artifact->frames_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile views, SafetensorsFile::Open(artifact->views_path));
  GP_ASSIGN_OR_RETURN(const EpisodeInput input,
                      EstimatorInputOf(doc, v, frames, views, ctx.episode.workspace_root()));
  auto estimated = EstimateEpisode(input, options, [&ctx](uint64_t done, uint64_t total) {
    ctx.sink.ReportProgress(done, total, "object-frames");
  });
  if (!estimated.ok())
    return estimated.status().WithContext("object_poses: episode " + ctx.episode.id);
  const EpisodeResult& result = *estimated;

  std::vector<double> privileged;
  if (!recording) {
    GP_ASSIGN_OR_RETURN(privileged,
                        frames.Read<double>("world_from_entity", {T, static_cast<int64_t>(E), 7}));
  }
  json per_entity = json::array();
  json timings = json::object();  // per entity, for the run log
  for (size_t e = 0; e < E; ++e) {
    const ObjectTrack& track = result.objects[e];
    json entry = EntryOf(track);
    if (!recording && track.observed_frames > 0) {
      entry["error_vs_privileged"] =
          ErrorVsPrivileged(track, e, E, privileged, input.objects[e].symmetry);
    }
    timings[track.name] = {{"cleanup", track.cleanup_ms},
                           {"init", track.init_ms},
                           {"track", track.track_ms},
                           {"smooth", track.smooth_ms}};
    WarnAbout(track, doc.entities[e].relevant, T, opt.warn_interpolated_fraction, ctx.sink);
    per_entity.push_back(std::move(entry));
  }
  GP_RETURN_IF_ERROR(WritePoseTensors(ctx.Output("poses.safetensors"), TensorsOf(result, T, E, A),
                                      T, E, A, ctx.episode.id));
  const json out = PosesDoc(ctx.episode.id, T, camera, recording, std::move(per_entity));
  // Timings vary from run to run: the run log gets them, the artifact stays reproducible.
  ctx.sink.Metrics({{"total_ms", result.total_ms}, {"timing_ms", timings}});
  const fs::path path = ctx.Output("poses.json");
  return WriteFileAtomic(path, out.dump(1) + "\n", path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeObjectPosesStage() { return std::make_unique<ObjectPosesStage>(); }

}  // namespace giftprep::object_poses

#include "stages/object_poses/pose_stage.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/object_poses/estimator.h"
#include "stages/object_poses/object_poses_options.h"

namespace giftprep::object_poses {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

Eigen::Isometry3d PoseFrom7(const double* p) {
  Eigen::Isometry3d x = Eigen::Isometry3d::Identity();
  x.translation() = Eigen::Vector3d(p[0], p[1], p[2]);
  x.linear() = Eigen::Quaterniond(p[3], p[4], p[5], p[6]).normalized().toRotationMatrix();
  return x;
}

void PoseTo7(const Eigen::Isometry3d& x, double* out) {
  Eigen::Quaterniond q(x.linear());
  if (q.w() < 0) q.coeffs() *= -1;
  const Eigen::Vector3d t = x.translation();
  const double v[7] = {t.x(), t.y(), t.z(), q.w(), q.x(), q.y(), q.z()};
  std::copy(v, v + 7, out);
}

StatusOr<Symmetry> ParseSymmetry(const json& s, const std::string& field) {
  const std::string type = s.is_object() ? s.value("type", "none") : "none";
  if (type == "none") return Symmetry::None();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  if (s.contains("axis")) {
    const json& a = s["axis"];
    if (!a.is_array() || a.size() != 3) return InvalidInput(field + ".axis: expected [x, y, z]");
    axis = Eigen::Vector3d(a[0].get<double>(), a[1].get<double>(), a[2].get<double>());
    if (!(axis.norm() > 0)) return InvalidInput(field + ".axis: must not be zero");
  }
  if (type == "continuous") return Symmetry::Continuous(axis);
  if (type == "discrete") {
    const int order = s.value("order", 0);
    if (order < 2)
      return InvalidInput(field + ".order: " + std::to_string(order) + " must be >= 2");
    return Symmetry::Discrete(axis, order);
  }
  return InvalidInput(field + ".type: '" + type + "' is not none, continuous or discrete");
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

Status ObjectPosesStage::RunEpisode(EpisodeContext& ctx) {
  const UpstreamOutputs& root = RootArtifact(ctx.upstream);
  const fs::path doc_path = root.Find("episode.json");
  if (doc_path.empty()) return Status::Ok();
  GP_ASSIGN_OR_RETURN(std::string text, ReadFile(doc_path));
  const json doc = json::parse(text, nullptr, false);
  if (doc.is_discarded()) return InvalidInput(doc_path.string() + ": not JSON");
  GP_ASSIGN_OR_RETURN(const ObjectPosesOptions opt,
                      ParseObjectPosesOptions(ctx.Option("object_poses")));
  const bool recording = doc.value("poses_from", "") == "object_poses";
  const bool estimate_sim = opt.mode == ObjectPosesOptions::Mode::kEstimate;
  if (!recording && !estimate_sim) return Status::Ok();  // privileged poses serve as they are
  if (!doc.value("excluded", json()).is_null()) return Status::Ok();
  const EstimatorOptions& options = opt.estimator;

  // The camera: `object_poses.camera`, else the episode's first.
  const json& cameras = doc.at("cameras");
  std::string camera = opt.camera;
  size_t v = 0;
  if (!camera.empty()) {
    while (v < cameras.size() && cameras[v].at("name") != camera) ++v;
    if (v == cameras.size()) {
      return InvalidInput("object_poses.camera: '" + camera + "' is not a camera of episode " +
                          ctx.episode.id);
    }
  }
  camera = cameras[v].at("name");
  const auto V = static_cast<int64_t>(cameras.size());
  const int64_t T = doc.at("filters").at("kept_frames").get<int64_t>();
  const auto H = cameras[v].at("height").get<int64_t>();
  const auto W = cameras[v].at("width").get<int64_t>();
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames,
                      SafetensorsFile::Open(root.Find("frames.safetensors")));
  GP_ASSIGN_OR_RETURN(SafetensorsFile views, SafetensorsFile::Open(root.Find("views.safetensors")));
  GP_ASSIGN_OR_RETURN(auto depth, views.Bytes(camera + "/depth", DType::kF32, {T, H, W}));
  GP_ASSIGN_OR_RETURN(auto instance, views.Bytes(camera + "/instance", DType::kU16, {T, H, W}));
  GP_ASSIGN_OR_RETURN(auto K, frames.Read<double>("intrinsics", {V, 3, 3}));
  GP_ASSIGN_OR_RETURN(auto cam_from_world, frames.Read<double>("cam_from_world", {T, V, 3, 4}));
  const size_t A = doc.at("end_effectors").size();
  const size_t E = doc.at("entities").size() - A;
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
  if (!recording) {
    // MuJoCo's cx = W/2 puts pixel centres at +0.5; the estimator's are at integers (OpenCV).
    input.camera.cx -= 0.5;
    input.camera.cy -= 0.5;
  }
  for (const json& d : cameras[v].value("distortion", json::array()))
    input.camera.distortion.push_back(d);
  const auto* depth_m = reinterpret_cast<const float*>(depth.data());
  const auto* ids = reinterpret_cast<const uint16_t*>(instance.data());
  const auto pixels = static_cast<size_t>(H * W);
  for (int64_t t = 0; t < T; ++t) {
    FrameObservation f;
    f.depth_m = depth_m + static_cast<size_t>(t) * pixels;
    f.instance = ids + static_cast<size_t>(t) * pixels;
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    const double* c = &cam_from_world[(static_cast<size_t>(t) * static_cast<size_t>(V) + v) * 12];
    for (int r = 0; r < 3; ++r)
      for (int cc = 0; cc < 4; ++cc) m(r, cc) = c[r * 4 + cc];
    f.world_from_cam = Eigen::Isometry3d(m).inverse();
    input.frames.push_back(f);
    RobotFrame rf;
    for (size_t a = 0; a < A; ++a) {
      rf.world_from_ee.push_back(PoseFrom7(&world_from_ee[(static_cast<size_t>(t) * A + a) * 7]));
      const float g = closure[static_cast<size_t>(t) * A + a];
      rf.gripper_closure.push_back(std::isfinite(g) ? g : 0.0);
    }
    input.robot.push_back(std::move(rf));
  }
  const json& ents = doc.at("entities");
  for (size_t e = 0; e < E; ++e) {
    ObjectSpec o;
    o.name = ents[e].at("name");
    o.instance_id = static_cast<uint16_t>(ents[e].at("instance_id").get<int>());
    if (ents[e].contains("mesh") && ents[e]["mesh"].is_string() &&
        !ents[e]["mesh"].get<std::string>().empty()) {
      const fs::path mesh(ents[e]["mesh"].get<std::string>());
      o.mesh = mesh.is_absolute() ? mesh : ctx.episode.workspace_root / mesh;
    }
    GP_ASSIGN_OR_RETURN(o.symmetry,
                        ParseSymmetry(ents[e].value("symmetry", json()),
                                      doc_path.string() + ": entities[" + o.name + "].symmetry"));
    input.objects.push_back(std::move(o));
  }
  auto estimated = EstimateEpisode(input, options);
  if (!estimated.ok())
    return estimated.status().WithContext("object_poses: episode " + ctx.episode.id);
  const EpisodeResult& result = *estimated;

  // ---- outputs
  std::vector<double> poses(static_cast<size_t>(T) * E * 7), raw(poses.size());
  std::vector<float> inliers(static_cast<size_t>(T) * E), rmse(inliers.size());
  std::vector<int32_t> visible(inliers.size());
  std::vector<uint8_t> flags(inliers.size()), held(inliers.size());
  std::vector<float> ee_surface(inliers.size() * A, std::nanf(""));
  std::vector<double> privileged;
  if (!recording) {
    GP_ASSIGN_OR_RETURN(privileged,
                        frames.Read<double>("world_from_entity", {T, static_cast<int64_t>(E), 7}));
  }
  json per_entity = json::array();
  json timings = json::object();  // per entity, for the run log
  const double fraction_warn = opt.warn_interpolated_fraction;
  for (size_t e = 0; e < E; ++e) {
    const ObjectTrack& track = result.objects[e];
    json counts = json::object();
    std::vector<double> t_err, r_err, c_err;
    for (int64_t t = 0; t < T; ++t) {
      const size_t i = static_cast<size_t>(t) * E + e;
      PoseTo7(track.world_from_object[static_cast<size_t>(t)], &poses[i * 7]);
      PoseTo7(track.world_from_object_raw[static_cast<size_t>(t)], &raw[i * 7]);
      const FrameQuality& q = track.quality[static_cast<size_t>(t)];
      inliers[i] = static_cast<float>(q.inlier_ratio);
      rmse[i] = static_cast<float>(q.rmse_m);
      visible[i] = q.visible_points;
      flags[i] = static_cast<uint8_t>(q.flag);
      held[i] = q.held ? 1 : 0;
      const std::vector<double>& surface = track.ee_surface_distance_m[static_cast<size_t>(t)];
      for (size_t a = 0; a < A && a < surface.size(); ++a)
        ee_surface[i * A + a] = static_cast<float>(surface[a]);
      const std::string flag = PoseFlagName(q.flag);
      counts[flag] = counts.value(flag, 0) + 1;
      if (!recording && track.observed_frames > 0) {
        const Eigen::Isometry3d gt = PoseFrom7(&privileged[i * 7]);
        const Eigen::Isometry3d& est = track.world_from_object[static_cast<size_t>(t)];
        if (track.model_based) {
          t_err.push_back((est.translation() - gt.translation()).norm());
          r_err.push_back(
              RotationErrorModuloSymmetry(est.linear(), gt.linear(), input.objects[e].symmetry));
        } else if (track.first_observed_frame >= 0) {
          // Model-free: the tracking error of the first observed centroid (estimator.h).
          const auto t0 = static_cast<size_t>(track.first_observed_frame);
          const Eigen::Isometry3d gt0 = PoseFrom7(&privileged[(t0 * E + e) * 7]);
          const Eigen::Vector3d c0 = track.world_from_object[t0].translation();
          c_err.push_back((est.translation() - gt * gt0.inverse() * c0).norm());
        }
      }
    }
    json entry = {{"name", track.name},
                  {"method", track.model_based ? "model_based" : "model_free"},
                  {"observed_frames", track.observed_frames},
                  {"first_observed_frame", track.first_observed_frame},
                  {"flags", counts}};
    timings[track.name] = {{"cleanup", track.cleanup_ms},
                           {"init", track.init_ms},
                           {"track", track.track_ms},
                           {"smooth", track.smooth_ms}};
    if (!recording && track.observed_frames > 0) {
      if (track.model_based) {
        entry["error_vs_privileged"] = {
            {"translation_m",
             {{"median", Percentile(t_err, 0.5)}, {"p95", Percentile(t_err, 0.95)}}},
            {"rotation_deg_modulo_symmetry",
             {{"median", Percentile(r_err, 0.5) * 180 / M_PI},
              {"p95", Percentile(r_err, 0.95) * 180 / M_PI}}}};
      } else {
        entry["error_vs_privileged"] = {
            {"centroid_tracking_m",
             {{"median", Percentile(c_err, 0.5)}, {"p95", Percentile(c_err, 0.95)}}}};
      }
    }
    if (!track.smoothing_error.empty()) {
      entry["smoothing_error"] = track.smoothing_error;
      ctx.sink.Warn("object_poses: " + track.name + ": smoothing failed (" + track.smoothing_error +
                    "); its poses are the unsmoothed measurements");
    }
    const int64_t unmeasured = T - track.observed_frames;
    const bool relevant = ents[e].value("relevant", false);
    if (relevant && T > 0 &&
        static_cast<double>(unmeasured) / static_cast<double>(T) > fraction_warn) {
      ctx.sink.Warn("object_poses: " + track.name + " has no usable measurement in " +
                    std::to_string(unmeasured) + " of " + std::to_string(T) +
                    " frames (filled by the smoother, flagged)");
    }
    per_entity.push_back(std::move(entry));
  }
  const auto Ei = static_cast<int64_t>(E);
  GP_RETURN_IF_ERROR(WriteSafetensors(
      ctx.Output("poses.safetensors"),
      {MakeTensorView("world_from_entity", poses, {T, Ei, 7}),
       MakeTensorView("world_from_entity_raw", raw, {T, Ei, 7}),
       MakeTensorView("inlier_ratio", inliers, {T, Ei}), MakeTensorView("rmse_m", rmse, {T, Ei}),
       MakeTensorView("visible_points", visible, {T, Ei}), MakeTensorView("flag", flags, {T, Ei}),
       MakeTensorView("held", held, {T, Ei}),
       MakeTensorView("ee_surface_distance_m", ee_surface, {T, Ei, static_cast<int64_t>(A)})},
      {{"schema", "giftprep.object_poses"},
       {"schema_version", "1"},
       {"episode_id", ctx.episode.id}}));
  json out = {
      {"schema", "giftprep.object_poses"},
      {"schema_version", 1},
      {"episode_id", ctx.episode.id},
      {"frames", T},
      {"camera", camera},
      {"source", recording ? "recording" : "simulation (estimate on rendered depth)"},
      {"entities", per_entity},
      {"flags", "0 ok, 1 few_points, 2 no_mask, 3 icp_diverged, 4 interpolated"},
      {"conventions",
       {{"world_from_entity", "x y z qw qx qy qz, metres; NaN for an entity never measured"},
        {"raw", "per-frame registration before smoothing (NaN where unmeasured)"}}}};
  // Timings vary from run to run: the run log gets them, the artifact stays reproducible.
  ctx.sink.Metrics({{"total_ms", result.total_ms}, {"timing_ms", timings}});
  const fs::path path = ctx.Output("poses.json");
  return WriteFileAtomic(path, out.dump(1) + "\n", path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeObjectPosesStage() { return std::make_unique<ObjectPosesStage>(); }

}  // namespace giftprep::object_poses

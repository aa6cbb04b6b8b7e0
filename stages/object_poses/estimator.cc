#include "stages/object_poses/estimator.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <map>
#include <set>
#include <sstream>

#include "pipeline/format.h"
#include "stages/object_poses/cloud_ops.h"
#include "stages/object_poses/geometry.h"
#include "stages/object_poses/grasp_consistency.h"
#include "stages/object_poses/observation.h"
#include "stages/object_poses/registration.h"
#include "stages/object_poses/smoother.h"
#include "stages/object_poses/visibility.h"

namespace giftprep::object_poses {
namespace {

using Clock = std::chrono::steady_clock;

// How far past the mask's bounding box the silhouette distance map reaches.
constexpr int kSilhouetteMarginPx = 40;
// A frame whose inlier ratio falls below this fraction of the recent ones is re-initialised.
constexpr double kLostFraction = 0.75;

// Frame-to-frame motion (metres at the object's radius) above which an object counts as moving.
constexpr double kMovingM = 0.003;

double Speed(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double radius) {
  return (b.translation() - a.translation()).norm() +
         radius * RotationAngle(a.linear(), b.linear());
}

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

std::string Num(double v) { return FormatNumber(v, 6); }

// Collects the first failed check; messages read "prefix.field: value rule".
class Checker {
 public:
  explicit Checker(std::string prefix) : prefix_(std::move(prefix)) {}

  void InRange(const std::string& field, double v, double lo, double hi) {
    if (!(v >= lo && v <= hi))
      Fail(field, Num(v) + " is not in [" + Num(lo) + ", " + Num(hi) + "]");
  }
  void Positive(const std::string& field, double v) {
    if (!(v > 0) || !std::isfinite(v)) Fail(field, Num(v) + " must be finite and > 0");
  }
  void NonNegative(const std::string& field, double v) {
    if (!(v >= 0) || !std::isfinite(v)) Fail(field, Num(v) + " must be finite and >= 0");
  }
  void Finite(const std::string& field, const Eigen::Vector3d& v) {
    if (!v.allFinite()) Fail(field, "is not finite");
  }
  void Fail(const std::string& field, const std::string& rule) {
    if (status_.ok()) status_ = InvalidInput(Name(field) + ": " + rule);
  }
  // The field's full name: a rule that names a second field names it as the first.
  std::string Name(const std::string& field) const {
    return prefix_ + (prefix_.empty() ? "" : ".") + field;
  }
  Status status() const { return status_; }

 private:
  std::string prefix_;
  Status status_;
};

// Symmetry-relabelled measurement (R' = R·S): its information in the new body frame.
Matrix6d RotateInformation(const Matrix6d& information, const Eigen::Matrix3d& s) {
  Matrix6d b = Matrix6d::Zero();
  b.topLeftCorner<3, 3>() = s.transpose();
  b.bottomRightCorner<3, 3>() = s.transpose();
  return b * information * b.transpose();
}

// The model-free object frame: centroid, principal axes (z = least spread, towards the camera;
// x = most spread), and the cloud in that frame with normals facing the camera.
struct ModelFreeFrame {
  Eigen::Isometry3d world_from_object = Eigen::Isometry3d::Identity();
  PointCloud model;
};

ModelFreeFrame BuildModelFreeFrame(const Points& world, const Eigen::Vector3d& camera_world) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : world) centroid += p.cast<double>();
  centroid /= static_cast<double>(world.size());
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  for (const auto& p : world) {
    const Eigen::Vector3d d = p.cast<double>() - centroid;
    covariance += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(covariance);
  Eigen::Vector3d z = eigen.eigenvectors().col(0);
  Eigen::Vector3d x = eigen.eigenvectors().col(2);
  if (z.dot(camera_world - centroid) < 0) z = -z;
  if (x.dot(Eigen::Vector3d::UnitX()) < 0) x = -x;
  ModelFreeFrame out;
  out.world_from_object.linear() << x, z.cross(x), z;
  out.world_from_object.translation() = centroid;
  const Eigen::Isometry3f object_from_world = out.world_from_object.inverse().cast<float>();
  out.model.points.reserve(world.size());
  for (const auto& p : world) out.model.points.push_back(object_from_world * p);
  out.model.normals = EstimateNormals(
      out.model.points, 16, (out.world_from_object.inverse() * camera_world).cast<float>());
  return out;
}

struct ObjectContext {
  const EpisodeInput& input;
  const EstimatorOptions& options;
  const std::vector<Eigen::Vector2f>& rays;
  // Called with the frame just registered; empty when nobody listens.
  std::function<void(int frame)> frame_done;
};

// The closest closed gripper within reach of `object_center` at frame k, or -1.
int HoldingGripper(const EpisodeInput& input, const EstimatorOptions& options, int k,
                   const Eigen::Vector3d& object_center) {
  if (input.robot.empty()) return -1;
  const RobotFrame& robot = input.robot[k];
  int best = -1;
  double best_distance = options.grasp.max_ee_distance_m;
  for (size_t e = 0; e < robot.world_from_ee.size(); ++e) {
    if (robot.gripper_closure[e] < options.grasp.closure_threshold) continue;
    const double d = (robot.world_from_ee[e].translation() - object_center).norm();
    if (d <= best_distance) {
      best_distance = d;
      best = static_cast<int>(e);
    }
  }
  return best;
}

// ObjectTrack::ee_surface_distance_m from the final poses.
void FillSurfaceDistances(const EpisodeInput& input, const ModelIndex* model, ObjectTrack* track) {
  const size_t n = track->world_from_object.size();
  track->ee_surface_distance_m.assign(n, {});
  for (size_t k = 0; k < n && k < input.robot.size(); ++k) {
    const std::vector<Eigen::Isometry3d>& ees = input.robot[k].world_from_ee;
    std::vector<double>& out = track->ee_surface_distance_m[k];
    out.assign(ees.size(), std::nan(""));
    const Eigen::Isometry3d& world_from_object = track->world_from_object[k];
    if (model == nullptr || model->cloud().points.empty() ||
        !world_from_object.matrix().allFinite())
      continue;
    const Eigen::Isometry3d object_from_world = world_from_object.inverse();
    for (size_t a = 0; a < ees.size(); ++a) {
      int index = 0;
      float dist2 = 0;
      const Eigen::Vector3f query = (object_from_world * ees[a].translation()).cast<float>();
      if (model->tree().Search(query, 1, &index, &dist2) != 1) continue;
      // Behind the nearest surface point (against its outward normal) and within the object's
      // reach: inside, as a gripper closed round a thick object is.
      const Eigen::Vector3f offset = query - model->cloud().points[static_cast<size_t>(index)];
      const bool inside = offset.dot(model->cloud().normals[static_cast<size_t>(index)]) < 0 &&
                          std::sqrt(dist2) < model->radius();
      out[a] = inside ? 0.0 : std::sqrt(dist2);
    }
  }
}

// Clean-up of every frame first: the counts decide which frames get measured.
std::vector<Points> CleanFrames(const ObjectContext& ctx, const ObjectSpec& spec,
                                ObjectTrack& track) {
  const EpisodeInput& input = ctx.input;
  const auto start = Clock::now();
  std::vector<Points> clouds(input.frames.size());
  for (size_t k = 0; k < input.frames.size(); ++k) {
    CleanupCounts counts;
    clouds[k] = CleanObservation(input.camera, ctx.rays, input.frames[k], spec.instance_id,
                                 ctx.options.cleanup, &counts)
                    .points;
    FrameQuality& q = track.quality[k];
    q.mask_pixels = counts.mask_pixels;
    q.visible_points = counts.points;
    q.measurement = counts.mask_pixels == 0                          ? PoseFlag::kNoMask
                    : counts.points < ctx.options.min_visible_points ? PoseFlag::kFewPoints
                                                                     : PoseFlag::kOk;
  }
  track.cleanup_ms = MsSince(start);
  return clouds;
}

// The frame-by-frame registration's state. `current` is the best guess of every frame from the
// first measurement on: the measurement, or the prediction where there is none.
struct TrackState {
  explicit TrackState(int n) : information(n), current(n, NanIsometry()), holder(n, -1) {}
  std::vector<std::optional<Matrix6d>> information;  // set on measured frames
  std::vector<Eigen::Isometry3d> current;
  std::vector<int> holder;    // the end effector holding the object, -1 when none
  int last = -1;              // the latest measured frame
  int before_last = -1;       // and the one before it
  double recent_inliers = 0;  // running mean of the measured frames' inlier ratios
};

struct Prediction {
  Eigen::Isometry3d pose = NanIsometry();
  std::optional<Eigen::Isometry3d> alternative;  // also tried: the object standing still
};

// Prediction from the latest estimate: the gripper's motion while it holds the object, else
// constant velocity while it clearly moves, else its last pose.
Prediction Predict(const EpisodeInput& input, const TrackState& s, int k, double object_radius) {
  Prediction p;
  if (s.last < 0) return p;
  const Eigen::Isometry3d& previous = s.current[k - 1];
  const int e = s.holder[k - 1];
  if (e >= 0 && !input.robot.empty()) {
    p.pose =
        input.robot[k].world_from_ee[e] * input.robot[k - 1].world_from_ee[e].inverse() * previous;
  } else if (s.last == k - 1 && s.before_last == k - 2 &&
             Speed(s.current[s.before_last], s.current[s.last], object_radius) > kMovingM) {
    // Constant velocity only for an object that is clearly moving: extrapolating the noise of a
    // still object walks it along its least constrained direction. The still guess is tried too
    // (a re-initialised track "moves" by its correction, once).
    p.pose = s.current[s.last] * (s.current[s.before_last].inverse() * s.current[s.last]);
    p.alternative = previous;
  } else {
    p.pose = previous;
  }
  if (!IsValidIsometry(p.pose, 1e-4)) p.pose = s.current[s.last];
  return p;
}

// The first measurement: the model-free frame defined by the cloud, or the model's global
// initialisation. Times go to track.init_ms.
RegistrationResult RegisterFirst(const ObjectContext& ctx, const ObjectSpec& spec,
                                 const Points& points, const Eigen::Vector3d& camera,
                                 const Silhouette* silhouette, int k,
                                 std::unique_ptr<ModelIndex>& model, ObjectTrack& track) {
  const EstimatorOptions& options = ctx.options;
  const auto t0 = Clock::now();
  RegistrationResult fit;
  if (!model) {
    ModelFreeFrame frame = BuildModelFreeFrame(points, camera);
    model = std::make_unique<ModelIndex>(std::move(frame.model));
    track.first_observed_frame = k;
    fit = RegisterPointToPlane(*model, points, camera, frame.world_from_object, options.icp,
                               options.icp.max_iterations, silhouette);
    if (fit.inlier_ratio < options.icp.min_inlier_ratio) {
      // Not a usable object frame: the next measured frame defines it afresh.
      model.reset();
      track.first_observed_frame = -1;
    }
  } else {
    fit = InitializePose(*model, points, camera, options, silhouette, spec.symmetry);
  }
  track.init_ms += MsSince(t0);
  return fit;
}

// A fit with the frame's evidence about it.
struct JudgedFit {
  RegistrationResult fit;
  ModelVisibility visibility;
};

JudgedFit Judge(const ObjectContext& ctx, const ObjectSpec& spec, const ModelIndex& model,
                const FrameObservation& frame, RegistrationResult fit) {
  const ModelVisibility visibility =
      MeasureVisibility(model.cloud(), model.spacing(), ctx.input.camera, frame, spec.instance_id,
                        fit.world_from_object, ctx.options.icp.free_space_margin_m);
  return {std::move(fit), visibility};
}

bool SeesThrough(const EstimatorOptions& options, const JudgedFit& j) {
  return j.visibility.free_space_fraction() > options.quality.max_free_space_fraction;
}

// A later measurement, warm-started from the prediction. Times go to track.track_ms.
JudgedFit RegisterNext(const ObjectContext& ctx, const ObjectSpec& spec, const ModelIndex& model,
                       const Points& points, const FrameObservation& frame,
                       const Silhouette* silhouette, const Prediction& prediction,
                       double recent_inliers, ObjectTrack& track) {
  const EstimatorOptions& options = ctx.options;
  const Eigen::Vector3d camera = frame.world_from_cam.translation();
  const auto t0 = Clock::now();
  RegistrationResult fit = RegisterPointToPlane(model, points, camera, prediction.pose, options.icp,
                                                options.icp.max_iterations, silhouette);
  if (prediction.alternative) {
    RegistrationResult still =
        RegisterPointToPlane(model, points, camera, *prediction.alternative, options.icp,
                             options.icp.max_iterations, silhouette);
    if (still.score < fit.score) fit = still;
  }
  JudgedFit judged = Judge(ctx, spec, model, frame, std::move(fit));
  // Lost (too few inliers, or far fewer than lately: a dropped object, a bad warm start), or
  // contradicted by the depth (the warm start slid it where the camera sees through it): start
  // again from every hypothesis and keep whichever explains the frame better.
  const double inliers = judged.fit.inlier_ratio;
  if (inliers < std::max(options.icp.min_inlier_ratio, kLostFraction * recent_inliers) ||
      SeesThrough(options, judged)) {
    JudgedFit again = Judge(ctx, spec, model, frame,
                            InitializePose(model, points, camera, options, silhouette,
                                           spec.symmetry, &prediction.pose));
    const bool fixes_free_space = SeesThrough(options, judged) && !SeesThrough(options, again);
    if (fixes_free_space || again.fit.score < judged.fit.score) judged = std::move(again);
  }
  track.track_ms += MsSince(t0);
  return judged;
}

// FrameQuality::rotation_sigma_rad of a fit's information.
double RotationSigma(const Matrix6d& information, const Symmetry& symmetry) {
  const Matrix6d info = 0.5 * (information + information.transpose());
  const double eps = 1e-9 * std::max(info.trace(), 1e-12);
  const Matrix6d covariance = (info + eps * Matrix6d::Identity()).inverse();
  Eigen::Matrix3d rotation = covariance.topLeftCorner<3, 3>();
  if (symmetry.kind == Symmetry::Kind::kContinuous) {
    const Eigen::Matrix3d off_axis =
        Eigen::Matrix3d::Identity() - symmetry.axis * symmetry.axis.transpose();
    rotation = off_axis * rotation * off_axis;
  }
  const double largest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(rotation).eigenvalues()(2);
  return std::isfinite(largest) ? std::sqrt(std::max(largest, 0.0)) : std::nan("");
}

// Whether frame k's fit counts as a measurement, and if not why.
PoseFlag Verdict(const EstimatorOptions& options, const JudgedFit& j, double innovation_m,
                 double allowed_innovation_m) {
  if (j.fit.inlier_ratio < options.icp.min_inlier_ratio ||
      !IsValidIsometry(j.fit.world_from_object, 1e-4)) {
    return PoseFlag::kIcpDiverged;
  }
  const double visible = j.visibility.visible_fraction();
  if (visible < options.quality.min_visible_fraction) return PoseFlag::kOccluded;
  if (SeesThrough(options, j)) return PoseFlag::kInconsistent;
  if (innovation_m > allowed_innovation_m && visible < options.quality.jump_min_visible_fraction) {
    return PoseFlag::kInconsistent;
  }
  return PoseFlag::kOk;
}

// Frame k's fit: its evidence in the quality, and the measurement when the verdict is kOk.
void AcceptFit(const ObjectContext& ctx, const ObjectSpec& spec, const JudgedFit& judged,
               const Prediction& prediction, bool initial, double radius, int k, TrackState& s,
               ObjectTrack& track) {
  FrameQuality& q = track.quality[k];
  const RegistrationResult& fit = judged.fit;
  q.inlier_ratio = fit.inlier_ratio;
  q.rmse_m = fit.rmse_m;
  q.visible_fraction = judged.visibility.visible_fraction();
  q.rotation_sigma_rad = RotationSigma(fit.information, spec.symmetry);
  q.free_space_fraction = judged.visibility.free_space_fraction();
  Eigen::Isometry3d pose = fit.world_from_object;
  Matrix6d info = fit.information;
  if (!initial && IsValidIsometry(pose, 1e-4)) {
    // One representative of a symmetric object's poses: the one nearest the prediction.
    const Eigen::Isometry3d relabelled =
        ClosestSymmetricEquivalent(pose, prediction.pose, spec.symmetry);
    info = RotateInformation(info, pose.linear().transpose() * relabelled.linear());
    pose = relabelled;
    q.innovation_m = Speed(prediction.pose, pose, radius);
  }
  // The prediction is only as good as its last measurement, unless a gripper carries it.
  const bool carried = k > 0 && s.holder[k - 1] >= 0;
  const double allowed = ctx.options.quality.max_innovation_m * (carried ? 1 : k - s.last);
  q.measurement = Verdict(ctx.options, judged, initial ? 0.0 : q.innovation_m, allowed);
  if (q.measurement != PoseFlag::kOk) return;
  if (!(q.rotation_sigma_rad <= ctx.options.quality.max_rotation_sigma_rad)) {
    q.measurement = PoseFlag::kUncertain;
  } else {
    q.confidence = q.visible_fraction * (1 - q.free_space_fraction);
  }
  track.world_from_object_raw[k] = pose;
  // Evidence weighs by how much of the object backs it.
  s.information[k] = info;
  s.recent_inliers = initial ? fit.inlier_ratio : 0.8 * s.recent_inliers + 0.2 * fit.inlier_ratio;
  s.current[k] = pose;
  s.before_last = s.last;
  s.last = k;
}

// Registration, frame by frame; `model` is made on the way for a model-free object.
TrackState RegisterFrames(const ObjectContext& ctx, const ObjectSpec& spec,
                          const std::vector<Points>& clouds, std::unique_ptr<ModelIndex>& model,
                          ObjectTrack& track) {
  const EpisodeInput& input = ctx.input;
  const int n = static_cast<int>(input.frames.size());
  TrackState s(n);
  const auto center_of = [&](const Eigen::Isometry3d& world_from_object) {
    return model ? Eigen::Vector3d(world_from_object * model->center())
                 : Eigen::Vector3d(world_from_object.translation());
  };
  for (int k = 0; k < n; ++k) {
    FrameQuality& q = track.quality[k];
    const Eigen::Vector3d camera = input.frames[k].world_from_cam.translation();
    const double radius = model ? model->radius() : 0.05;
    const Prediction prediction = Predict(input, s, k, radius);
    const FrameObservation& frame = input.frames[k];
    if (q.measurement == PoseFlag::kOk && s.last >= 0 &&
        VisibleFractionBound(model->cloud(), model->spacing(), input.camera, frame,
                             spec.instance_id,
                             prediction.pose) < ctx.options.quality.min_visible_fraction) {
      q.measurement = PoseFlag::kOccluded;  // no pose could show enough of it: not worth a fit
    }
    if (q.measurement == PoseFlag::kOk) {
      const Silhouette built =
          BuildSilhouette(input.camera, frame, spec.instance_id, kSilhouetteMarginPx);
      // The free-space term takes the mask for the object's silhouette: a frame whose mask stops
      // short of the object's edge goes without it.
      const Silhouette* silhouette = MaskFollowsEdge(built) ? &built : nullptr;
      const bool initial = s.last < 0;
      if (initial) {
        RegistrationResult fit =
            RegisterFirst(ctx, spec, clouds[k], camera, silhouette, k, model, track);
        if (model) {
          AcceptFit(ctx, spec, Judge(ctx, spec, *model, frame, std::move(fit)), prediction, true,
                    model->radius(), k, s, track);
        } else {
          q.inlier_ratio = fit.inlier_ratio;
          q.measurement = PoseFlag::kIcpDiverged;
        }
      } else {
        AcceptFit(ctx, spec,
                  RegisterNext(ctx, spec, *model, clouds[k], frame, silhouette, prediction,
                               s.recent_inliers, track),
                  prediction, false, radius, k, s, track);
      }
      if (s.last < 0 && track.first_observed_frame >= 0 && !spec.mesh) {
        // A model-free object frame whose first fit was refused: the next frame defines it.
        model.reset();
        track.first_observed_frame = -1;
      }
    }
    if (s.last >= 0 && !s.information[k]) s.current[k] = prediction.pose;
    if (s.last >= 0) {
      s.holder[k] = HoldingGripper(input, ctx.options, k, center_of(s.current[k]));
      q.held = s.holder[k] >= 0;
    }
    if (ctx.frame_done) ctx.frame_done(k);
  }
  return s;
}

// The measured frames of [begin, end), held by gripper `e`, checked against the grasp most of
// them agree on (grasp_consistency.h). A frame that leaves it loses its measurement
// (inconsistent); it and the stretch's other unmeasured frames start the smoother from the grasp.
void CheckHeldStretch(const ObjectContext& ctx, const ObjectSpec& spec,
                      const Eigen::Vector3d& object_center, int e, int begin, int end,
                      TrackState& s, ObjectTrack& track) {
  const EstimatorOptions::Quality& options = ctx.options.quality;
  const std::vector<RobotFrame>& robot = ctx.input.robot;
  std::vector<int> measured;
  std::vector<HeldFit> fits;
  for (int k = begin; k < end; ++k) {
    if (!s.information[k]) continue;
    measured.push_back(k);
    fits.push_back({robot[k].world_from_ee[e].inverse() * track.world_from_object_raw[k],
                    track.quality[k].rotation_sigma_rad});
  }
  const GraspConsistency check =
      CheckGraspConsistency(fits, object_center, spec.symmetry, options.max_grasp_deviation_rad,
                            options.max_grasp_deviation_m);
  if (!check.has_consensus) return;
  for (size_t i = 0; i < measured.size(); ++i) {
    if (!check.leaves[i]) continue;
    const int k = measured[i];
    FrameQuality& q = track.quality[k];
    q.measurement = PoseFlag::kInconsistent;
    q.confidence = 0;
    s.information[k].reset();
    track.world_from_object_raw[k] = NanIsometry();
  }
  for (int k = begin; k < end; ++k) {
    if (!s.information[k]) s.current[k] = robot[k].world_from_ee[e] * check.grasp;
  }
}

// Every held stretch of the track through CheckHeldStretch; the latest measured frames are
// found again after.
void CheckHeldStretches(const ObjectContext& ctx, const ObjectSpec& spec,
                        const Eigen::Vector3d& object_center, TrackState& s, ObjectTrack& track) {
  if (ctx.input.robot.empty()) return;
  const int n = static_cast<int>(s.holder.size());
  for (int begin = 0; begin < n;) {
    int end = begin + 1;
    while (end < n && s.holder[end] == s.holder[begin]) ++end;
    if (s.holder[begin] >= 0) {
      CheckHeldStretch(ctx, spec, object_center, s.holder[begin], begin, end, s, track);
    }
    begin = end;
  }
  s.last = s.before_last = -1;
  for (int k = 0; k < n; ++k) {
    if (!s.information[k]) continue;
    s.before_last = s.last;
    s.last = k;
  }
}

// Starting values in [first, last]: measurements; gaps carried by the gripper while it holds
// the object, else interpolated between the measurements around them.
std::vector<SmootherFrame> SmootherFramesOf(const ObjectContext& ctx, const TrackState& s,
                                            const ObjectTrack& track, int first) {
  const int last = s.last;
  std::vector<SmootherFrame> frames(last - first + 1);
  for (int k = first; k <= last; ++k) {
    SmootherFrame& f = frames[k - first];
    if (s.information[k]) {
      f.measurement =
          TrackMeasurement{track.world_from_object_raw[k],
                           MeasurementSqrtInformation(*s.information[k], ctx.options.smoothing)};
      f.initial = track.world_from_object_raw[k];
    } else if (s.holder[k] >= 0) {
      f.initial = s.current[k];
    } else {
      int prev = k;
      int next = k;
      while (!s.information[prev]) --prev;
      while (!s.information[next]) ++next;
      f.initial = Interpolate(s.current[prev], s.current[next],
                              static_cast<double>(k - prev) / (next - prev));
    }
    if (k < last && s.holder[k] >= 0 && s.holder[k] == s.holder[k + 1]) {
      f.latch_to_next = std::make_pair(ctx.input.robot[k].world_from_ee[s.holder[k]],
                                       ctx.input.robot[k + 1].world_from_ee[s.holder[k]]);
    }
  }
  return frames;
}

// The smoothed poses of [first, last]. A solver failure leaves the measurements and their
// interpolation, not a lost episode; the stage warns and records it.
std::vector<Eigen::Isometry3d> Smooth(const std::vector<SmootherFrame>& frames,
                                      const EstimatorOptions::Smoothing& options,
                                      ObjectTrack& track) {
  const auto start = Clock::now();
  std::vector<Eigen::Isometry3d> smoothed;
  if (options.enabled) {
    auto solved = SmoothTrack(frames, options);
    if (solved.ok()) {
      smoothed = std::move(solved).value();
    } else {
      track.smoothing_error = solved.status().message();
    }
  }
  if (smoothed.empty()) {
    for (const auto& f : frames) smoothed.push_back(f.initial);
  }
  track.smooth_ms = MsSince(start);
  return smoothed;
}

// Outside the measured span [first, last]: held still, or carried by the gripper that holds the
// object (a held frame before the first measurement: one whose fit left the grasp).
void ExtendOutsideSpan(const EpisodeInput& input, const TrackState& s, int first,
                       ObjectTrack& track) {
  const int n = static_cast<int>(track.world_from_object.size());
  // The pose at `k` from that at `from`, moved with the gripper holding the object at both.
  const auto carried = [&](int k, int from) {
    const int e = s.holder[k];
    return e >= 0 && e == s.holder[from]
               ? input.robot[k].world_from_ee[e] * input.robot[from].world_from_ee[e].inverse() *
                     track.world_from_object[from]
               : track.world_from_object[from];
  };
  for (int k = first - 1; k >= 0; --k) track.world_from_object[k] = carried(k, k + 1);
  for (int k = s.last + 1; k < n; ++k) track.world_from_object[k] = carried(k, k - 1);
}

// Final flags: kOk where measured, the measurement's reason elsewhere. Returns the first
// measured frame, -1 when none.
int FlagFrames(const TrackState& s, ObjectTrack& track) {
  int first = -1;
  for (size_t k = 0; k < track.quality.size(); ++k) {
    if (s.information[k]) {
      if (first < 0) first = static_cast<int>(k);
      ++track.observed_frames;
      track.quality[k].flag = track.quality[k].measurement;  // kOk or kUncertain
    } else {
      track.quality[k].flag = track.quality[k].measurement;
    }
  }
  return first;
}

StatusOr<ObjectTrack> EstimateObject(const ObjectContext& ctx, const ObjectSpec& spec) {
  const int n = static_cast<int>(ctx.input.frames.size());
  ObjectTrack track;
  track.name = spec.name;
  track.model_based = spec.mesh.has_value();
  track.world_from_object.assign(n, NanIsometry());
  track.world_from_object_raw.assign(n, NanIsometry());
  track.quality.assign(n, FrameQuality{});

  std::unique_ptr<ModelIndex> model;
  if (spec.mesh) {
    GP_ASSIGN_OR_RETURN(MeshModel mesh, LoadMeshModel(*spec.mesh));
    model = std::make_unique<ModelIndex>(BuildModelCloud(mesh, ctx.options.model));
  }
  const std::vector<Points> clouds = CleanFrames(ctx, spec, track);
  TrackState state = RegisterFrames(ctx, spec, clouds, model, track);
  if (model) CheckHeldStretches(ctx, spec, model->center(), state, track);
  const int first = FlagFrames(state, track);
  if (first < 0) {  // never measured: NaN poses, every frame flagged with its reason
    FillSurfaceDistances(ctx.input, nullptr, &track);
    return track;
  }
  const std::vector<Eigen::Isometry3d> smoothed =
      Smooth(SmootherFramesOf(ctx, state, track, first), ctx.options.smoothing, track);
  for (int k = first; k <= state.last; ++k) track.world_from_object[k] = smoothed[k - first];
  ExtendOutsideSpan(ctx.input, state, first, track);
  for (FrameQuality& q : track.quality) {
    if (q.flag != PoseFlag::kOk && q.flag != PoseFlag::kUncertain) q.flag = PoseFlag::kInterpolated;
  }
  FillSurfaceDistances(ctx.input, model.get(), &track);
  return track;
}

Status ValidateInput(const EpisodeInput& input) {
  GP_RETURN_IF_ERROR(ValidateCamera(input.camera));
  if (input.frames.empty()) return InvalidInput("the episode has no frames");
  for (size_t k = 0; k < input.frames.size(); ++k) {
    const FrameObservation& f = input.frames[k];
    const std::string where = "frame " + std::to_string(k) + " ";
    if (f.depth_m == nullptr) return InvalidInput(where + "depth_m is missing");
    if (f.instance == nullptr) return InvalidInput(where + "instance is missing");
    if (!f.world_from_cam.matrix().allFinite()) {
      return InvalidInput(where + "world_from_cam is not finite");
    }
    if (!IsValidIsometry(f.world_from_cam, 1e-4)) {
      return InvalidInput(where +
                          "world_from_cam is not a rigid transform (rotation not orthonormal)");
    }
  }
  if (!input.robot.empty()) {
    if (input.robot.size() != input.frames.size()) {
      return InvalidInput("robot has " + std::to_string(input.robot.size()) +
                          " frames, the observations " + std::to_string(input.frames.size()));
    }
    const size_t arms = input.robot[0].world_from_ee.size();
    for (size_t k = 0; k < input.robot.size(); ++k) {
      const RobotFrame& r = input.robot[k];
      const std::string where = "frame " + std::to_string(k) + " robot ";
      if (r.world_from_ee.size() != arms || r.gripper_closure.size() != arms) {
        return InvalidInput(where + "end-effector count differs from frame 0 (" +
                            std::to_string(arms) + ")");
      }
      for (size_t e = 0; e < arms; ++e) {
        const std::string ee = "[" + std::to_string(e) + "]";
        if (!IsValidIsometry(r.world_from_ee[e], 1e-4)) {
          return InvalidInput(where + "world_from_ee" + ee + " is not a finite rigid transform");
        }
        if (!(r.gripper_closure[e] >= 0 && r.gripper_closure[e] <= 1)) {
          return InvalidInput(where + "gripper_closure" + ee + ": " + Num(r.gripper_closure[e]) +
                              " is not in [0, 1]");
        }
      }
    }
  }
  std::set<std::string> names;
  std::set<uint16_t> ids;
  for (const ObjectSpec& o : input.objects) {
    const std::string where = "object '" + o.name + "' ";
    if (o.name.empty()) return InvalidInput("an object has an empty name");
    if (!names.insert(o.name).second) return InvalidInput(where + "is listed twice");
    if (o.instance_id == 0) return InvalidInput(where + "instance_id: 0 is the background");
    if (!ids.insert(o.instance_id).second) {
      return InvalidInput(where + "instance_id: " + std::to_string(o.instance_id) +
                          " is used by another object");
    }
    if (o.symmetry.kind != Symmetry::Kind::kNone &&
        (!o.symmetry.axis.allFinite() || o.symmetry.axis.norm() < 1e-9)) {
      return InvalidInput(where + "symmetry.axis is not a finite non-zero vector");
    }
    if (o.symmetry.kind == Symmetry::Kind::kDiscrete && o.symmetry.order < 1) {
      return InvalidInput(where + "symmetry.order: " + std::to_string(o.symmetry.order) +
                          " must be >= 1");
    }
  }
  return Status::Ok();
}

}  // namespace

Status ValidateCamera(const CameraModel& camera) {
  Checker c("camera");
  c.InRange("width", camera.width, 1, 1 << 15);
  c.InRange("height", camera.height, 1, 1 << 15);
  c.Positive("fx", camera.fx);
  c.Positive("fy", camera.fy);
  if (!std::isfinite(camera.cx)) c.Fail("cx", "is not finite");
  if (!std::isfinite(camera.cy)) c.Fail("cy", "is not finite");
  const size_t d = camera.distortion.size();
  if (d != 0 && d != 4 && d != 5 && d != 8 && d != 12 && d != 14) {
    c.Fail("distortion", std::to_string(d) + " coefficients; OpenCV takes 4, 5, 8, 12 or 14");
  }
  for (size_t i = 0; i < d; ++i) {
    if (!std::isfinite(camera.distortion[i]))
      c.Fail("distortion[" + std::to_string(i) + "]", "is not finite");
  }
  return c.status();
}

StatusOr<RobustLoss> ParseRobustLoss(const std::string& name, const std::string& field) {
  static const std::map<std::string, RobustLoss> kNames = {{"none", RobustLoss::kNone},
                                                           {"huber", RobustLoss::kHuber},
                                                           {"cauchy", RobustLoss::kCauchy},
                                                           {"tukey", RobustLoss::kTukey}};
  const auto it = kNames.find(name);
  if (it == kNames.end()) {
    return InvalidInput(field + ": '" + name + "' is not one of none, huber, cauchy, tukey");
  }
  return it->second;
}

const char* RobustLossName(RobustLoss loss) {
  switch (loss) {
    case RobustLoss::kNone:
      return "none";
    case RobustLoss::kHuber:
      return "huber";
    case RobustLoss::kCauchy:
      return "cauchy";
    case RobustLoss::kTukey:
      return "tukey";
  }
  return "?";
}

const char* PoseFlagName(PoseFlag flag) {
  switch (flag) {
    case PoseFlag::kOk:
      return "ok";
    case PoseFlag::kFewPoints:
      return "few_points";
    case PoseFlag::kNoMask:
      return "no_mask";
    case PoseFlag::kIcpDiverged:
      return "icp_diverged";
    case PoseFlag::kInterpolated:
      return "interpolated";
    case PoseFlag::kOccluded:
      return "occluded";
    case PoseFlag::kInconsistent:
      return "inconsistent";
    case PoseFlag::kUncertain:
      return "uncertain";
  }
  return "?";
}

Status EstimatorOptions::Validate(const std::string& prefix) const {
  Checker c(prefix);
  c.InRange("cleanup.mask_erosion_px", cleanup.mask_erosion_px, 0, 50);
  c.NonNegative("cleanup.flying_pixel_threshold_m", cleanup.flying_pixel_threshold_m);
  c.NonNegative("cleanup.min_depth_m", cleanup.min_depth_m);
  c.Positive("cleanup.max_depth_m", cleanup.max_depth_m);
  if (cleanup.min_depth_m >= cleanup.max_depth_m) {
    c.Fail("cleanup.min_depth_m", Num(cleanup.min_depth_m) + " must be < " +
                                      c.Name("cleanup.max_depth_m") + " (" +
                                      Num(cleanup.max_depth_m) + ")");
  }
  c.InRange("cleanup.voxel_size_m", cleanup.voxel_size_m, 0, 0.1);
  c.InRange("cleanup.max_points", cleanup.max_points, 10, 1e7);
  c.InRange("cleanup.outlier_k", cleanup.outlier_k, 0, 1000);
  c.Positive("cleanup.outlier_std", cleanup.outlier_std);
  c.InRange("model.sample_spacing_m", model.sample_spacing_m, 1e-4, 0.1);
  c.InRange("model.max_sample_points", model.max_sample_points, 200, 1e7);
  c.InRange("icp.max_iterations", icp.max_iterations, 1, 1000);
  c.Positive("icp.loss_scale_m", icp.loss_scale_m);
  c.Positive("icp.max_correspondence_m", icp.max_correspondence_m);
  c.Positive("icp.convergence_m", icp.convergence_m);
  c.Positive("icp.inlier_threshold_m", icp.inlier_threshold_m);
  c.InRange("icp.min_inlier_ratio", icp.min_inlier_ratio, 0, 1);
  c.NonNegative("icp.silhouette_weight", icp.silhouette_weight);
  c.NonNegative("icp.free_space_margin_m", icp.free_space_margin_m);
  c.InRange("init.hypotheses", init.hypotheses, 1, 10000);
  c.Finite("init.up_world", init.up_world);
  c.NonNegative("init.tie_tolerance", init.tie_tolerance);
  c.Positive("smoothing.measurement_weight", smoothing.measurement_weight);
  c.Positive("smoothing.measurement_loss_scale", smoothing.measurement_loss_scale);
  c.Positive("smoothing.measurement_floor_sigma_m", smoothing.measurement_floor_sigma_m);
  c.Positive("smoothing.measurement_floor_sigma_rad", smoothing.measurement_floor_sigma_rad);
  c.Positive("smoothing.constant_velocity_sigma_m", smoothing.constant_velocity_sigma_m);
  c.Positive("smoothing.constant_velocity_sigma_rad", smoothing.constant_velocity_sigma_rad);
  c.Positive("smoothing.grasp_latch_sigma_m", smoothing.grasp_latch_sigma_m);
  c.Positive("smoothing.grasp_latch_sigma_rad", smoothing.grasp_latch_sigma_rad);
  c.InRange("smoothing.max_iterations", smoothing.max_iterations, 1, 10000);
  c.InRange("grasp.closure_threshold", grasp.closure_threshold, 0, 1);
  c.NonNegative("grasp.max_ee_distance_m", grasp.max_ee_distance_m);
  c.InRange("quality.min_visible_fraction", quality.min_visible_fraction, 0, 1);
  c.InRange("quality.max_free_space_fraction", quality.max_free_space_fraction, 0, 1);
  c.Positive("quality.max_innovation_m", quality.max_innovation_m);
  c.InRange("quality.jump_min_visible_fraction", quality.jump_min_visible_fraction, 0, 1);
  c.Positive("quality.max_rotation_sigma_rad", quality.max_rotation_sigma_rad);
  c.Positive("quality.max_grasp_deviation_rad", quality.max_grasp_deviation_rad);
  c.Positive("quality.max_grasp_deviation_m", quality.max_grasp_deviation_m);
  c.InRange("min_visible_points", min_visible_points, 6, 1e7);
  return c.status();
}

StatusOr<EpisodeResult> EstimateEpisode(const EpisodeInput& input, const EstimatorOptions& options,
                                        const EstimateProgress& progress) {
  const auto start = Clock::now();
  GP_RETURN_IF_ERROR(options.Validate());
  GP_RETURN_IF_ERROR(ValidateInput(input));
  GP_ASSIGN_OR_RETURN(const std::vector<Eigen::Vector2f> rays, ComputePixelRays(input.camera));
  EpisodeResult result;
  const uint64_t frames = input.frames.size();
  const uint64_t total = frames * input.objects.size();
  for (size_t o = 0; o < input.objects.size(); ++o) {
    const ObjectSpec& spec = input.objects[o];
    ObjectContext ctx{input, options, rays, {}};
    if (progress) {
      ctx.frame_done = [&progress, o, frames, total](int k) {
        progress(o * frames + static_cast<uint64_t>(k) + 1, total);
      };
    }
    auto track = EstimateObject(ctx, spec);
    if (!track.ok()) return track.status().WithContext("object '" + spec.name + "'");
    result.objects.push_back(std::move(track).value());
  }
  result.total_ms = MsSince(start);
  return result;
}

}  // namespace giftprep::object_poses

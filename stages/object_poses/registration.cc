#include "stages/object_poses/registration.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "stages/object_poses/geometry.h"

namespace giftprep::object_poses {
namespace {

// A model point counts as facing the camera when its normal is not turned away from the ray by
// more than this cosine (tolerates noisy model-free normals at grazing angles).
constexpr float kBackFaceCos = 0.2f;

double RobustWeight(RobustLoss loss, double r, double scale) {
  const double u = std::abs(r) / scale;
  switch (loss) {
    case RobustLoss::kNone:
      return 1;
    case RobustLoss::kHuber:
      return u <= 1 ? 1 : 1 / u;
    case RobustLoss::kCauchy:
      return 1 / (1 + u * u);
    case RobustLoss::kTukey:
      return u < 1 ? (1 - u * u) * (1 - u * u) : 0;
  }
  return 1;
}

struct Correspondence {
  int model = -1;
  float dist2 = 0;
};

// The nearest camera-facing model point of `x` (object frame), or model = -1.
Correspondence Match(const ModelIndex& model, const Eigen::Vector3f& x,
                     const Eigen::Vector3f& camera_object, float max_dist2) {
  int idx[8];
  float d2[8];
  const Eigen::Vector3f ray = (x - camera_object).normalized();
  int found = model.tree().Search(x, 1, idx, d2);
  if (found == 0 || d2[0] > max_dist2) return {};
  if (model.cloud().normals[idx[0]].dot(ray) < kBackFaceCos) return {idx[0], d2[0]};
  // The nearest is a back face (thin walls, the far side of a small object): look a bit further.
  found = model.tree().Search(x, 8, idx, d2);
  for (int i = 1; i < found && d2[i] <= max_dist2; ++i) {
    if (model.cloud().normals[idx[i]].dot(ray) < kBackFaceCos) return {idx[i], d2[i]};
  }
  return {};
}

// Centroid (object frame) of the model surface a camera looking along `view_object` would see:
// an orthographic z-buffer on a coarse grid keeps the front-most camera-facing point per cell.
Eigen::Vector3d VisibleCentroid(const ModelIndex& model, const Eigen::Vector3d& view_object) {
  const Eigen::Vector3d d = view_object.normalized();
  const Eigen::Vector3d u = d.unitOrthogonal(), v = d.cross(u);
  constexpr int kCells = 24;
  const double cell = 2 * std::max(model.radius(), 1e-3) / kCells;
  std::vector<int> front(kCells * kCells, -1);
  std::vector<double> depth(kCells * kCells, 1e300);
  const auto& points = model.cloud().points;
  for (size_t i = 0; i < points.size(); ++i) {
    if (model.cloud().normals[i].cast<double>().dot(d) >= 0) continue;
    const Eigen::Vector3d p = points[i].cast<double>() - model.center();
    const int a =
        std::clamp(static_cast<int>(std::floor(p.dot(u) / cell)) + kCells / 2, 0, kCells - 1);
    const int b =
        std::clamp(static_cast<int>(std::floor(p.dot(v) / cell)) + kCells / 2, 0, kCells - 1);
    const double z = p.dot(d);
    if (z < depth[a * kCells + b]) {
      depth[a * kCells + b] = z;
      front[a * kCells + b] = static_cast<int>(i);
    }
  }
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int count = 0;
  for (const int i : front) {
    if (i < 0) continue;
    sum += points[i].cast<double>();
    ++count;
  }
  return count > 0 ? Eigen::Vector3d(sum / count) : model.center();
}

constexpr size_t kRefinedCandidates = 12;

}  // namespace

bool ModelMapsOntoItself(const ModelIndex& model, const Eigen::Isometry3d& object_from_moved) {
  const auto& points = model.cloud().points;
  const auto& normals = model.cloud().normals;
  const size_t stride = std::max<size_t>(1, points.size() / 800);
  const float threshold = static_cast<float>(std::max(0.003, 2 * model.spacing()));
  const Eigen::Isometry3f s = object_from_moved.cast<float>();
  const float spacing2 = static_cast<float>(model.spacing() * model.spacing());
  int off = 0, total = 0;
  for (size_t i = 0; i < points.size(); i += stride) {
    int idx;
    float d2;
    ++total;
    // Near an edge the nearest sample may lie on the other face: normals count only when the
    // point is not right on the surface.
    if (model.tree().Search(s * points[i], 1, &idx, &d2) == 0 || d2 > threshold * threshold ||
        (d2 > spacing2 && normals[idx].dot(s.linear() * normals[i]) < 0.5f)) {
      ++off;
    }
  }
  return off <= 0.05 * total;
}

ModelIndex::ModelIndex(PointCloud cloud) : cloud_(std::move(cloud)), tree_(cloud_.points) {
  Eigen::AlignedBox3d box;
  for (const auto& p : cloud_.points) box.extend(p.cast<double>());
  center_ = cloud_.points.empty() ? Eigen::Vector3d::Zero().eval() : Eigen::Vector3d(box.center());
  radius_ = cloud_.points.empty() ? 0 : 0.5 * box.diagonal().norm();
  // Mean distance from a sample to its nearest other sample.
  double sum = 0;
  int count = 0;
  const size_t stride = std::max<size_t>(1, cloud_.points.size() / 500);
  for (size_t i = 0; i < cloud_.points.size(); i += stride) {
    int idx[2];
    float d2[2];
    if (tree_.Search(cloud_.points[i], 2, idx, d2) == 2) {
      sum += std::sqrt(d2[1]);
      ++count;
    }
  }
  spacing_ = count > 0 ? sum / count : 0.002;
}

Points Subsample(const Points& points, int count) {
  if (static_cast<int>(points.size()) <= count) return points;
  Points out;
  out.reserve(count);
  const double stride = static_cast<double>(points.size()) / count;
  for (int k = 0; k < count; ++k) out.push_back(points[static_cast<size_t>(k * stride)]);
  return out;
}

namespace {

// One Gauss-Newton linearisation at `object_from_world`, with the statistics of that pose.
struct Pass {
  Matrix6d hessian = Matrix6d::Zero();
  Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();
  double weighted_r2 = 0, weight_sum = 0, inlier_r2 = 0, score = 0;
  double depth_score = 0;  // `score` without the seen-through fraction
  int matched = 0, inliers = 0;
  int silhouette_points = 0, silhouette_violations = 0;
};

// Bilinear sample of the distance map and its gradient (pixels), at image coordinates (u, v).
// Outside the map: the distance to the map's border plus the way to the mask centre.
double SampleDistance(const Silhouette& s, double u, double v, Eigen::Vector2d* gradient) {
  const double x = u - s.u0, y = v - s.v0;
  if (x < 0 || y < 0 || x > s.width - 1 || y > s.height - 1) {
    const Eigen::Vector2d d = Eigen::Vector2d(u, v) - s.mask_center_px;
    *gradient = d.normalized();
    const double cx = std::clamp(x, 0.0, s.width - 1.0), cy = std::clamp(y, 0.0, s.height - 1.0);
    return s.distance_px[static_cast<size_t>(cy) * s.width + static_cast<size_t>(cx)] +
           std::hypot(x - cx, y - cy);
  }
  const int x0 = std::min(static_cast<int>(x), s.width - 2),
            y0 = std::min(static_cast<int>(y), s.height - 2);
  const double fx = x - x0, fy = y - y0;
  const float* row0 = &s.distance_px[static_cast<size_t>(y0) * s.width + x0];
  const float* row1 = row0 + s.width;
  const double d00 = row0[0], d10 = row0[1], d01 = row1[0], d11 = row1[1];
  (*gradient) << (1 - fy) * (d10 - d00) + fy * (d11 - d01),
      (1 - fx) * (d01 - d00) + fx * (d11 - d10);
  return (1 - fy) * ((1 - fx) * d00 + fx * d10) + fy * ((1 - fx) * d01 + fx * d11);
}

// The free-space term (see Silhouette): residual = the model point's distance off the mask
// (beyond half a pixel, where the true edge lies on average) in metres at its depth.
void AddSilhouette(const ModelIndex& model, const Silhouette& s,
                   const Eigen::Isometry3d& object_from_world, const EstimatorOptions::Icp& options,
                   size_t max_points, Pass& pass) {
  const Eigen::Isometry3d world_from_object = object_from_world.inverse();
  const Eigen::Isometry3d cam_from_object = s.cam_from_world * world_from_object;
  const Eigen::Matrix3d r_cw = s.cam_from_world.linear(), r_wo = world_from_object.linear();
  const Eigen::Matrix3d r_co = cam_from_object.linear();
  const CameraModel& cam = s.camera;
  const double f = 0.5 * (cam.fx + cam.fy);
  const auto& points = model.cloud().points;
  const auto& normals = model.cloud().normals;
  // A subset of the model per pass: the term needs the silhouette band, not every sample.
  const size_t stride = std::max<size_t>(1, points.size() / max_points);
  for (size_t i = 0; i < points.size(); i += stride) {
    const Eigen::Vector3d q = points[i].cast<double>();
    const Eigen::Vector3d pc = cam_from_object * q;
    if (pc.z() < 0.05 || (r_co * normals[i].cast<double>()).dot(pc) >= 0) continue;
    const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
    const Eigen::Vector2d xd = DistortNormalized(cam.distortion, x, y);
    const double u = cam.fx * xd.x() + cam.cx, v = cam.fy * xd.y() + cam.cy;
    if (!(u > -0.5 && v > -0.5 && u < cam.width - 0.5 && v < cam.height - 0.5)) continue;  // unseen
    const int ui = static_cast<int>(u + 0.5), vi = static_cast<int>(v + 0.5);
    ++pass.silhouette_points;
    Eigen::Vector2d grad;
    const double d = SampleDistance(s, u, v, &grad);
    if (d <= 0.5) continue;
    // Free space only where the camera measured something behind the model point; nearer depth
    // is an occluder (a gripper), equal depth a touching surface (the table), none a hole.
    if (ui < s.u0 || vi < s.v0 || ui >= s.u0 + s.width || vi >= s.v0 + s.height) {
      // Off the region: far from the mask, free space unless depth says otherwise (unknown here).
      ++pass.silhouette_violations;
      continue;
    }
    const float z = s.depth_m[static_cast<size_t>(vi - s.v0) * s.width + (ui - s.u0)];
    if (!(std::isfinite(z) && z > 0 && z > pc.z() + options.free_space_margin_m)) continue;
    ++pass.silhouette_violations;
    const double scale = pc.z() / f;  // pixels -> metres at the point's depth
    const double r = (d - 0.5) * scale;
    // d(u, v)/d(p_cam) (pinhole), d(p_cam)/dξ for x' = exp(ξ)·object_from_world.
    Eigen::Matrix<double, 2, 3> duv;
    duv << cam.fx / pc.z(), 0, -cam.fx * x / pc.z(), 0, cam.fy / pc.z(), -cam.fy * y / pc.z();
    Eigen::Matrix<double, 3, 6> dp;
    Eigen::Matrix3d qx;
    qx << 0, -q.z(), q.y(), q.z(), 0, -q.x(), -q.y(), q.x(), 0;
    dp.leftCols<3>() =
        r_cw * r_wo * qx;  // p_w' = p_w - R_wo (ω × q + v) = p_w + R_wo [q]× ω - R_wo v
    dp.rightCols<3>() = -r_cw * r_wo;
    const Eigen::Matrix<double, 1, 6> j = scale * grad.transpose() * duv * dp;
    const double w =
        options.silhouette_weight * RobustWeight(options.loss, r, options.loss_scale_m);
    pass.hessian.selfadjointView<Eigen::Lower>().rankUpdate(j.transpose(), w);
    pass.gradient += w * r * j.transpose();
  }
}

Pass Linearize(const ModelIndex& model, const Points& observed_world,
               const Eigen::Vector3d& camera_world, const Eigen::Isometry3d& object_from_world,
               const EstimatorOptions::Icp& options, bool point_to_point,
               const Silhouette* silhouette) {
  Pass pass;
  const Eigen::Matrix3f rotation = object_from_world.linear().cast<float>();
  const Eigen::Vector3f translation = object_from_world.translation().cast<float>();
  const Eigen::Vector3f camera_object = (object_from_world * camera_world).cast<float>();
  const float max_dist2 =
      static_cast<float>(options.max_correspondence_m * options.max_correspondence_m);
  const double tau2 = options.inlier_threshold_m * options.inlier_threshold_m;
  for (const Eigen::Vector3f& p : observed_world) {
    const Eigen::Vector3f x = rotation * p + translation;
    const Correspondence c = Match(model, x, camera_object, max_dist2);
    if (c.model < 0) {
      pass.score += 1;
      continue;
    }
    ++pass.matched;
    const Eigen::Vector3d n = model.cloud().normals[c.model].cast<double>();
    const Eigen::Vector3d xd = x.cast<double>();
    const double r = n.dot(xd - model.cloud().points[c.model].cast<double>());
    // Scored on the plane residual: unlike the distance to the nearest sample it does not depend
    // on where the random samples happen to fall (symmetric poses must score alike).
    pass.score += std::min(r * r, tau2) / tau2;
    if (std::abs(r) < options.inlier_threshold_m) {
      ++pass.inliers;
      pass.inlier_r2 += r * r;
    }
    if (point_to_point) {
      // Coarse stages: point-to-point does not slide along planes into a wrong basin.
      const Eigen::Vector3d e = xd - model.cloud().points[c.model].cast<double>();
      const double w = RobustWeight(options.loss, e.norm(), options.loss_scale_m);
      if (w <= 0) continue;
      Eigen::Matrix<double, 3, 6> j;
      j << 0, xd.z(), -xd.y(), 1, 0, 0,  //
          -xd.z(), 0, xd.x(), 0, 1, 0,   //
          xd.y(), -xd.x(), 0, 0, 0, 1;
      pass.hessian.selfadjointView<Eigen::Lower>().rankUpdate(j.transpose(), w);
      pass.gradient += w * j.transpose() * e;
      pass.weighted_r2 += w * e.squaredNorm();
      pass.weight_sum += 3 * w;
      continue;
    }
    const double w = RobustWeight(options.loss, r, options.loss_scale_m);
    if (w <= 0) continue;
    Eigen::Matrix<double, 6, 1> j;
    j << xd.cross(n), n;
    pass.hessian.selfadjointView<Eigen::Lower>().rankUpdate(j, w);
    pass.gradient += w * r * j;
    pass.weighted_r2 += w * r * r;
    pass.weight_sum += w;
  }
  if (silhouette != nullptr && silhouette->width > 0 && options.silhouette_weight > 0) {
    // Coarse (point-to-point) passes make do with fewer silhouette samples; fine ones take a few
    // per observed point (a small, sparsely seen object need not pay for its whole model).
    const size_t fine = std::clamp<size_t>(4 * observed_world.size(), 1000, 16000);
    AddSilhouette(model, *silhouette, object_from_world, options, point_to_point ? 2000 : fine,
                  pass);
  }
  pass.hessian = pass.hessian.selfadjointView<Eigen::Lower>();
  if (!observed_world.empty())
    pass.score /= static_cast<double>(observed_world.size());
  else
    pass.score = 1;
  pass.depth_score = pass.score;
  if (pass.silhouette_points > 0) {
    pass.score += static_cast<double>(pass.silhouette_violations) / pass.silhouette_points;
  }
  return pass;
}

void Record(const Pass& pass, int points, RegistrationResult& result) {
  result.points = points;
  result.silhouette_violations = pass.silhouette_violations;
  result.correspondences = pass.matched;
  result.inliers = pass.inliers;
  result.inlier_ratio = points > 0 ? static_cast<double>(pass.inliers) / points : 0;
  result.rmse_m = pass.inliers > 0 ? std::sqrt(pass.inlier_r2 / pass.inliers) : 0;
  result.score = pass.score;
  result.depth_score = pass.depth_score;
  result.information.setZero();
  if (pass.weight_sum > 0) {
    // The residual variance, floored so a noise-free fit does not claim infinite information.
    const double sigma2 = std::max(pass.weighted_r2 / pass.weight_sum, 1e-8);
    result.information = pass.hessian / sigma2;
  }
}

}  // namespace

RegistrationResult EvaluatePose(const ModelIndex& model, const Points& observed_world,
                                const Eigen::Vector3d& camera_world,
                                const Eigen::Isometry3d& world_from_object,
                                const EstimatorOptions::Icp& options,
                                const Silhouette* silhouette) {
  RegistrationResult result;
  result.world_from_object = world_from_object;
  Record(Linearize(model, observed_world, camera_world, world_from_object.inverse(), options, false,
                   silhouette),
         static_cast<int>(observed_world.size()), result);
  return result;
}

namespace {

RegistrationResult Register(const ModelIndex& model, const Points& observed_world,
                            const Eigen::Vector3d& camera_world, const Eigen::Isometry3d& initial,
                            const EstimatorOptions::Icp& options, int max_iterations,
                            bool point_to_point, const Silhouette* silhouette,
                            double* start_depth_score = nullptr) {
  RegistrationResult result;
  result.world_from_object = initial;
  const int points = static_cast<int>(observed_world.size());
  // Iterate on object_from_world: observed points move, the model's kd-tree stays.
  Eigen::Isometry3d object_from_world = initial.inverse();
  const double radius = std::max(model.radius(), 0.01);
  bool moved_since_pass = false;
  for (int it = 0; it < max_iterations; ++it) {
    const Pass pass = Linearize(model, observed_world, camera_world, object_from_world, options,
                                point_to_point, silhouette);
    Record(pass, points, result);
    if (it == 0 && start_depth_score != nullptr) *start_depth_score = pass.depth_score;
    result.world_from_object = object_from_world.inverse();
    moved_since_pass = false;
    result.iterations = it + 1;
    if (pass.matched < 6) break;
    // A little damping keeps unobservable directions (a cylinder's spin) where they are.
    const double damping = 1e-6 * pass.hessian.trace() / 6 + 1e-12;
    const Eigen::Matrix<double, 6, 1> step =
        (pass.hessian + damping * Matrix6d::Identity()).ldlt().solve(-pass.gradient);
    if (!step.allFinite()) break;
    Eigen::Isometry3d update = Eigen::Isometry3d::Identity();
    update.linear() = ExpSo3(step.head<3>());
    update.translation() = step.tail<3>();
    object_from_world = update * object_from_world;
    moved_since_pass = true;
    if (step.head<3>().norm() * radius + step.tail<3>().norm() < options.convergence_m) {
      result.converged = true;
      break;
    }
  }
  if (moved_since_pass && object_from_world.matrix().allFinite()) {
    result.world_from_object = object_from_world.inverse();
    // Statistics of the pose returned (a converged step moved it negligibly).
    if (!result.converged) {
      Record(Linearize(model, observed_world, camera_world, object_from_world, options,
                       point_to_point, silhouette),
             points, result);
    }
  }
  return result;
}

}  // namespace

RegistrationResult RegisterPointToPlane(const ModelIndex& model, const Points& observed_world,
                                        const Eigen::Vector3d& camera_world,
                                        const Eigen::Isometry3d& initial,
                                        const EstimatorOptions::Icp& options, int max_iterations,
                                        const Silhouette* silhouette) {
  // Depth scores closer than this are a tie: on a large flat face, where the term matters, the
  // depth prefers no pose, and its score wanders by a few thousandths (on the sample cabinet,
  // deciding ties for the depth took the translation p95 from 2.4 to 4.7 mm).
  constexpr double kDepthScoreMargin = 0.005;
  double start_depth_score = 1;
  RegistrationResult fit = Register(model, observed_world, camera_world, initial, options,
                                    max_iterations, false, silhouette, &start_depth_score);
  // The free-space term is there to choose among poses the depth cannot tell apart (sliding on
  // a flat face). Where it moved the model to a worse depth fit than its start, it pulled against
  // the depth (a mask eroded round a curved edge, whose grazing holes the shadow fill gives the
  // background behind): the fit is redone on the depth alone, and whichever explains the depth
  // better is kept. On the carry_occlude samples this took the warm-started Panda base's
  // translation p95 from 8.5 to 3.5 mm (Open3D's point-to-plane: 2.7 mm); on the other samples
  // it moved p95 from 2.11 to 2.17 mm.
  if (silhouette == nullptr || fit.depth_score <= start_depth_score + kDepthScoreMargin) {
    return fit;
  }
  const RegistrationResult depth_only = Register(model, observed_world, camera_world, initial,
                                                 options, max_iterations, false, nullptr);
  if (depth_only.depth_score + kDepthScoreMargin >= fit.depth_score) return fit;
  // Its statistics with the free-space part, so that its score ranks with other fits'.
  RegistrationResult kept = EvaluatePose(model, observed_world, camera_world,
                                         depth_only.world_from_object, options, silhouette);
  kept.iterations = fit.iterations + depth_only.iterations;
  kept.converged = depth_only.converged;
  return kept;
}

RegistrationResult RegisterCoarseToFine(const ModelIndex& model, const Points& observed_world,
                                        const Eigen::Vector3d& camera_world,
                                        const Eigen::Isometry3d& initial,
                                        const EstimatorOptions::Icp& options,
                                        int iterations_per_stage, const Silhouette* silhouette) {
  // Correspondence gates from half the object's size down to the fine one; point-to-point until
  // the last stage.
  Eigen::Isometry3d pose = initial;
  const double gates[] = {0.5 * model.radius(), 0.2 * model.radius(), 0.0};
  RegistrationResult result;
  for (size_t stage = 0; stage < std::size(gates); ++stage) {
    EstimatorOptions::Icp icp = options;
    icp.max_correspondence_m = std::max(gates[stage], options.max_correspondence_m);
    icp.loss_scale_m = std::max(options.loss_scale_m, icp.max_correspondence_m / 4);
    const bool last = stage + 1 == std::size(gates);
    result = Register(model, observed_world, camera_world, pose, last ? options : icp,
                      iterations_per_stage, /*point_to_point=*/!last, silhouette);
    pose = result.world_from_object;
  }
  return result;
}

RegistrationResult InitializePose(const ModelIndex& model, const Points& observed_world,
                                  const Eigen::Vector3d& camera_world,
                                  const EstimatorOptions& options, const Silhouette* silhouette,
                                  const Symmetry& symmetry, const Eigen::Isometry3d* reference) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : observed_world) centroid += p.cast<double>();
  centroid /= std::max<size_t>(1, observed_world.size());
  const Eigen::Vector3d view = (centroid - camera_world).normalized();
  const Points coarse_points = Subsample(observed_world, 200);
  const Points fine_points = Subsample(observed_world, 1500);
  struct Candidate {
    RegistrationResult fit;
  };
  std::vector<Candidate> coarse;
  for (const Eigen::Matrix3d& rotation : SampleRotations(options.init.hypotheses)) {
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() = rotation;
    pose.translation() = centroid - rotation * VisibleCentroid(model, rotation.transpose() * view);
    pose =
        RegisterCoarseToFine(model, coarse_points, camera_world, pose, options.icp, 5, silhouette)
            .world_from_object;
    coarse.push_back(
        {EvaluatePose(model, coarse_points, camera_world, pose, options.icp, silhouette)});
  }
  std::sort(coarse.begin(), coarse.end(),
            [](const Candidate& a, const Candidate& b) { return a.fit.score < b.fit.score; });

  // Refine the best distinct candidates (distinct modulo the declared symmetry).
  std::vector<Candidate> refined;
  for (const Candidate& c : coarse) {
    if (refined.size() >= kRefinedCandidates) break;
    bool duplicate = false;
    for (const Candidate& r : refined) {
      if ((r.fit.world_from_object.translation() - c.fit.world_from_object.translation()).norm() <
              0.005 &&
          RotationErrorModuloSymmetry(r.fit.world_from_object.linear(),
                                      c.fit.world_from_object.linear(), symmetry) < 0.1) {
        duplicate = true;
        break;
      }
    }
    if (duplicate) continue;
    refined.push_back(
        {RegisterPointToPlane(model, fine_points, camera_world, c.fit.world_from_object,
                              options.icp, options.icp.max_iterations, silhouette)});
  }
  if (refined.empty()) return RegistrationResult{};
  const Candidate* best = &refined[0];
  for (const Candidate& r : refined) {
    if (r.fit.score < best->fit.score) best = &r;
  }
  // The best, or a pose the model cannot tell from it (the model maps onto itself between the
  // two: a cube's faces, a cylinder upside down, a square basket turned by 90°, whatever the
  // declared symmetry says) that is more upright. A merely similar score is not enough: a
  // cabinet seen from the back scores close to its front.
  const Eigen::Vector3d up = options.init.up_world;
  const auto upness = [&](const Candidate& c) {
    return up.squaredNorm() > 0
               ? (c.fit.world_from_object.linear() * Eigen::Vector3d::UnitZ()).dot(up.normalized())
               : 0.0;
  };
  // Re-initialising a track: the pose nearest the track's last one (continuity) instead.
  const auto preference = [&](const Candidate& c) {
    return reference != nullptr ? -RotationErrorModuloSymmetry(c.fit.world_from_object.linear(),
                                                               reference->linear(), symmetry)
                                : upness(c);
  };
  const Candidate* chosen = best;
  for (const Candidate& r : refined) {
    if (&r == best || r.fit.score > best->fit.score * (1 + options.init.tie_tolerance)) continue;
    if (preference(r) <= preference(*chosen) + 0.05) continue;
    if (!ModelMapsOntoItself(model,
                             best->fit.world_from_object.inverse() * r.fit.world_from_object)) {
      continue;
    }
    chosen = &r;
  }
  return RegisterPointToPlane(model, observed_world, camera_world, chosen->fit.world_from_object,
                              options.icp, options.icp.max_iterations, silhouette);
}

}  // namespace giftprep::object_poses

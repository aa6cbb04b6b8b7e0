// Robust point-to-plane ICP of an observed world cloud against an object-frame model cloud
// (Gauss-Newton with IRLS weights, PCL kd-tree correspondences), and the multi-hypothesis
// initialisation of the first frame.
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "stages/object_poses/cloud_ops.h"
#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

// The model cloud (object frame, unit outward normals) with its kd-tree.
class ModelIndex {
 public:
  explicit ModelIndex(PointCloud cloud);
  const PointCloud& cloud() const { return cloud_; }
  const NearestNeighbors& tree() const { return tree_; }
  const Eigen::Vector3d& center() const { return center_; }  // bounding-box centre
  double radius() const { return radius_; }                  // half the box diagonal
  double spacing() const { return spacing_; }  // mean distance between neighbouring samples

 private:
  PointCloud cloud_;
  NearestNeighbors tree_;
  Eigen::Vector3d center_;
  double radius_ = 0;
  double spacing_ = 0;
};

using Matrix6d = Eigen::Matrix<double, 6, 6>;

// The object's silhouette in one frame, for the free-space term of the registration: a model
// point that projects outside the object's mask onto a pixel whose measured depth lies behind it
// (the camera sees through where the model claims a surface) is pulled back towards the mask.
// This constrains what point-to-plane alone cannot: sliding along large flat faces.
struct Silhouette {
  CameraModel camera;
  Eigen::Isometry3d cam_from_world = Eigen::Isometry3d::Identity();
  int u0 = 0, v0 = 0, width = 0, height = 0;  // region of `distance_px` in the image
  std::vector<float> distance_px;             // to the nearest mask pixel, 0 on the mask
  // Depth over the same region, 0 in holes (unknown: neither free space nor an occluder).
  std::vector<float> depth_m;
  Eigen::Vector2d mask_center_px = Eigen::Vector2d::Zero();
  // Of the mask's border (where no occluder stands outside),
  // the fraction whose outside neighbour continues the surface (depth within a centimetre):
  // high when the mask stops short of the object's edge.
  double border_continuation = 0;
};

// Whether the free-space term may use `s`: its mask follows the object's edge. On more than 40%
// of an under-segmented mask's border the outside continues the object's surface (a mask that
// follows the edge has background there, except where the object touches the table), and the
// term would pull the model inwards or turn a nearly round one about its axis.
// The measure separates poorly: exact masks of low objects on the table (the sample L-block,
// cubes, rack) reach 0.35-0.6 at their bottom edges, masks eroded by 2 px round curved objects
// 0.26-0.6 (grazing depth steps beyond a centimetre), so the L-block loses the term on about
// half its frames (translation p95 0.55 -> 3.9 mm; with the term always on, the eroded Panda
// base turns up to 20 degrees). Growing eroded masks back along the surface, or a hysteresis
// on the verdict, did worse.
inline bool MaskFollowsEdge(const Silhouette& s) { return s.border_continuation <= 0.4; }

struct RegistrationResult {
  Eigen::Isometry3d world_from_object = Eigen::Isometry3d::Identity();
  int iterations = 0;
  bool converged = false;
  int points = 0;           // observed points
  int correspondences = 0;  // matched within max_correspondence_m to a camera-facing model point
  int inliers = 0;          // ... with |point-to-plane residual| < inlier_threshold_m
  double inlier_ratio = 0;  // inliers / points
  double rmse_m = 0;        // of the inliers' point-to-plane residuals
  // Mean over the observed points of min(r², τ²) / τ² (r = point-to-plane residual of the match,
  // τ = inlier_threshold_m; unmatched = 1), plus the fraction of camera-facing model points seen
  // through (silhouette): lower is better, for ranking hypotheses.
  double score = 1;
  double depth_score = 1;  // `score` without the seen-through fraction: the depth's verdict
  // Information (inverse covariance) of the right perturbation of world_from_object,
  // R' = R·Exp(δω), t' = t + R·δt, ordered (δω, δt): Gauss-Newton Hessian over the IRLS residual
  // variance. Near-zero along unobservable directions (a cylinder's spin).
  Matrix6d information = Matrix6d::Zero();
  int silhouette_violations = 0;  // camera-facing model points seen through (free space)
};

// Runs up to `max_iterations` Gauss-Newton steps from `initial`. `camera_world` is the camera
// centre: model points whose normals face away from it are not matched (back faces). With a
// silhouette, a fit that ends explaining the depth worse than `initial` did (depth_score) is
// redone without it, and the one the depth prefers is returned.
RegistrationResult RegisterPointToPlane(const ModelIndex& model, const Points& observed_world,
                                        const Eigen::Vector3d& camera_world,
                                        const Eigen::Isometry3d& initial,
                                        const EstimatorOptions::Icp& options, int max_iterations,
                                        const Silhouette* silhouette = nullptr);

// The statistics of `world_from_object` without moving it.
RegistrationResult EvaluatePose(const ModelIndex& model, const Points& observed_world,
                                const Eigen::Vector3d& camera_world,
                                const Eigen::Isometry3d& world_from_object,
                                const EstimatorOptions::Icp& options,
                                const Silhouette* silhouette = nullptr);

// Whether `object_from_moved` (a rigid motion in the object frame) maps the model onto itself:
// at most 5% of a subsample lands off the surface (farther than twice the sample spacing, or,
// off the surface, facing another way). Finds the symmetries a mesh has whatever is declared.
bool ModelMapsOntoItself(const ModelIndex& model, const Eigen::Isometry3d& object_from_moved);

// Coarse-to-fine registration from a rough guess: correspondence gates shrinking from half the
// model's size to max_correspondence_m, point-to-point until the last (point-to-plane) stage.
RegistrationResult RegisterCoarseToFine(const ModelIndex& model, const Points& observed_world,
                                        const Eigen::Vector3d& camera_world,
                                        const Eigen::Isometry3d& initial,
                                        const EstimatorOptions::Icp& options,
                                        int iterations_per_stage,
                                        const Silhouette* silhouette = nullptr);

// First-frame initialisation: `options.init.hypotheses` rotations, each with the translation that
// puts the model's camera-facing surface centroid on the observed centroid (the centroid pushed
// back along the view ray), a short coarse-to-fine ICP on a subsample, the distinct (modulo
// `symmetry`) best ones refined, the best by score — or a more upright pose the model cannot
// tell from it (see EstimatorOptions::Init; with a `reference`, the one nearest it instead: a
// track being re-initialised keeps its sense) — then a full ICP.
RegistrationResult InitializePose(const ModelIndex& model, const Points& observed_world,
                                  const Eigen::Vector3d& camera_world,
                                  const EstimatorOptions& options,
                                  const Silhouette* silhouette = nullptr,
                                  const Symmetry& symmetry = {},
                                  const Eigen::Isometry3d* reference = nullptr);

// An even stride of at most `count` points.
Points Subsample(const Points& points, int count);

}  // namespace giftprep::object_poses

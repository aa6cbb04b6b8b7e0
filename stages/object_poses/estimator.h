// Object poses from masked depth (the estimator of the object_poses stage):
// per frame and object, the masked depth is cleaned and back-projected to the world, then
//   - model-based (a mesh is given): robust point-to-plane ICP of the observation against the
//     mesh's exterior surface samples, plus a free-space (silhouette) term that keeps the model
//     inside the object's mask where the camera sees behind it (point-to-plane alone slides along
//     large flat faces); multi-hypothesis initialisation on the first observed frame; warm start
//     afterwards (the gripper's motion while it holds the object, constant velocity while the
//     object clearly moves, else its last pose), re-initialised when the inliers collapse or the
//     depth contradicts the fit;
//   - model-free (no mesh): the object frame is the first observed frame's centroid and principal
//     axes; later frames are registered against that first cloud (normals estimated);
// and the raw per-frame poses are smoothed over the episode in Ceres (robust measurement factors
// weighted by each frame's ICP information, constant-velocity factors, grasp-latch factors while a
// gripper holds the object). Frames without a usable measurement are filled by the smoother and
// flagged, never left as silent garbage.
//
// A measurement is used only when the frame's evidence supports it (visibility.h): enough of the
// model visible at the fitted pose, no free space seen through it, and, where the motion model
// predicts well (the last frame was measured, or a gripper carries the object), no jump away from
// the prediction that only a partly hidden object could hide. Depth holes are unknown, never free
// space. Frames that fail are flagged with the reason and filled like the unmeasured ones, so a
// wrong fit is neither flagged ok nor carried forward by the warm start.
//
// Frames are named X_from_Y (p_X = X_from_Y · p_Y, COLMAP style); metres, radians. Camera axes are
// OpenCV (+z forward, y down); depth is z-depth; pixel centres are at integer coordinates.
//
// Model-free accuracy (what the tests measure): the object frame's origin c0 is a point on the
// object (the first observed centroid); its tracking error at frame t is
//   ‖ est_world_from_object(t)·c0 − gt_world_from_object(t)·gt_world_from_object(0)⁻¹·
//     est_world_from_object(0)·c0 ‖
// i.e. where the estimate puts that material point versus where the true motion carried it.
//
// No PCL, Ceres or assimp type appears here; they stay inside this library's .cc files.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::object_poses {

// Pinhole camera with OpenCV distortion. Pixel (u, v) has its centre at integer coordinates:
// u = fx·x/z + cx before distortion is applied to (x/z, y/z).
struct CameraModel {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  // OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [τx τy]]]]: 0, 4, 5, 8, 12 or 14 values.
  std::vector<double> distortion;
};

// Checks sizes, finite positive focal lengths and the coefficient count; errors name the field.
[[nodiscard]] Status ValidateCamera(const CameraModel& camera);

// One camera frame of the episode. Pointers are row-major [height * width] and must outlive the
// call that reads them.
struct FrameObservation {
  const float* depth_m = nullptr;      // z-depth in metres; 0 or NaN = hole
  const uint16_t* instance = nullptr;  // object id per pixel (ObjectSpec::instance_id), 0 = none
  Eigen::Isometry3d world_from_cam = Eigen::Isometry3d::Identity();
};

// The robot at one frame: one entry per end effector (same order every frame).
struct RobotFrame {
  std::vector<Eigen::Isometry3d> world_from_ee;
  std::vector<double> gripper_closure;  // 0 open .. 1 closed
};

// Rotational symmetry of an object about an object-frame axis (through the object origin).
struct Symmetry {
  enum class Kind { kNone, kContinuous, kDiscrete };
  Kind kind = Kind::kNone;
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // object frame, unit
  int order = 1;                                    // kDiscrete: rotations by 2π/order

  static Symmetry None() { return {}; }
  static Symmetry Continuous(const Eigen::Vector3d& axis) {
    return {Kind::kContinuous, axis.normalized(), 0};
  }
  static Symmetry Discrete(const Eigen::Vector3d& axis, int order) {
    return {Kind::kDiscrete, axis.normalized(), order};
  }
};

// Angle (radians) between two object orientations modulo the symmetry: kNone = the plain
// geodesic angle; kDiscrete = the minimum over the 2π/order rotations about the axis;
// kContinuous = the angle between the two rotated symmetry axes only.
double RotationErrorModuloSymmetry(const Eigen::Matrix3d& world_from_object_a,
                                   const Eigen::Matrix3d& world_from_object_b,
                                   const Symmetry& symmetry);

struct ObjectSpec {
  std::string name;
  uint16_t instance_id = 0;                   // its value in FrameObservation::instance
  std::optional<std::filesystem::path> mesh;  // OBJ / PLY / STL / GLB, object frame, metres
  Symmetry symmetry;
};

// Points (and unit normals) in one frame; float like the depth they come from.
struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> normals;  // empty or one per point
};

// A triangle mesh in the object frame (metres).
struct MeshModel {
  std::filesystem::path path;
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> triangles;  // counter-clockwise seen from outside
};

// Reads OBJ / PLY / STL / GLB (anything assimp reads) and flattens the scene graph into one
// mesh. Errors name the file ("mesh fails to load: meshes/x.obj: ...").
[[nodiscard]] StatusOr<MeshModel> LoadMeshModel(const std::filesystem::path& path);

// Area-weighted random surface samples with the faces' normals: area / spacing² points, at most
// `max_points`, at least 200; deterministic for `seed`.
PointCloud SampleMeshSurface(const MeshModel& mesh, double spacing_m, int max_points,
                             uint64_t seed);

// Samples never visible from outside (a cabinet's shelves behind its drawer fronts) dropped:
// a sample is kept when, seen along one of `directions` viewing directions, it is within a
// fraction of `spacing_m` of the front-most camera-facing sample of its cell.
PointCloud KeepExteriorPoints(const PointCloud& cloud, double spacing_m, int directions);

enum class RobustLoss { kNone, kHuber, kCauchy, kTukey };
[[nodiscard]] StatusOr<RobustLoss> ParseRobustLoss(const std::string& name,
                                                   const std::string& field);
const char* RobustLossName(RobustLoss loss);

struct EstimatorOptions {
  struct Cleanup {
    int mask_erosion_px = 1;                 // shrink each mask: its border pixels mix surfaces
    double flying_pixel_threshold_m = 0.02;  // drop a pixel whose 8-neighbour depth step exceeds
    double min_depth_m = 0.1;                // range gate
    double max_depth_m = 3.0;
    double voxel_size_m = 0.003;  // 0 = no voxel downsampling
    int max_points = 5000;        // then an even stride down to this many
    int outlier_k = 16;           // statistical outlier removal: neighbours (0 = off)
    double outlier_std = 2.0;     //   and the mean-distance threshold in standard deviations
  } cleanup;
  struct Model {
    double sample_spacing_m = 0.002;  // area-weighted surface sampling density
    int max_sample_points = 30000;
    uint64_t seed = 1;  // sampling is deterministic for a seed
  } model;
  struct Icp {
    int max_iterations = 30;
    RobustLoss loss = RobustLoss::kCauchy;  // IRLS weights on point-to-plane residuals
    double loss_scale_m = 0.003;
    double max_correspondence_m = 0.02;  // farther pairs are not matched
    double convergence_m = 5e-5;         // stop when the update moves points less than this
    double inlier_threshold_m = 0.006;   // |residual| below this counts as an inlier
    double min_inlier_ratio = 0.35;      // below: icp_diverged
    // Free-space term: camera-facing model points that project off the object's mask onto depth
    // more than `free_space_margin_m` behind them are pulled back onto the mask (0 = off).
    double silhouette_weight = 3.0;
    double free_space_margin_m = 0.02;
  } icp;
  struct Init {
    int hypotheses = 256;  // rotation candidates on the first frame (and on re-initialisation)
    // Depth cannot tell a cube's faces apart (nor a cylinder upside down, nor a square basket
    // turned by 90°), whatever symmetry is declared: among the refined hypotheses that score
    // within `tie_tolerance` (relative) of the best and that the model maps onto (the mesh
    // coincides with itself between the two poses), the one whose object +z is closest to
    // `up_world` wins, since meshes are modelled upright. Zero vector = the best score wins.
    Eigen::Vector3d up_world = Eigen::Vector3d::UnitZ();
    double tie_tolerance = 0.15;
  } init;
  struct Smoothing {
    bool enabled = true;
    double measurement_weight = 1.0;  // multiplies each frame's ICP information
    RobustLoss measurement_loss = RobustLoss::kHuber;
    double measurement_loss_scale = 3.0;        // in standard deviations
    double measurement_floor_sigma_m = 0.0003;  // information cap: ICP covariances are optimistic
    double measurement_floor_sigma_rad = 0.002;
    double constant_velocity_sigma_m = 0.002;   // translation acceleration per frame²
    double constant_velocity_sigma_rad = 0.01;  // angular acceleration per frame²
    double grasp_latch_sigma_m = 0.001;         // change of ee_from_object between held frames
    // Stiffer (0.001) holds a carried object through a longer drift of its fits (on the sample
    // carry_occlude hand, 28 frames turned up to 6 degrees, before quality.max_grasp_deviation_rad
    // flagged them: rotation p95 4.6 -> 2.4 degrees), but smears a real slip in the grasp over
    // ten frames and leaves the solver unconverged after 50 iterations; 0.01 follows a slip
    // within three frames.
    double grasp_latch_sigma_rad = 0.01;
    int max_iterations = 50;
  } smoothing;
  struct GraspLatch {
    double closure_threshold = 0.5;   // gripper_closure >= this: closed
    double max_ee_distance_m = 0.08;  // EE to object centre, for the latch to engage
  } grasp;
  // What a frame's fit must show to count as a measurement (see FrameQuality).
  struct Quality {
    // Of the model's projected area at the fitted pose, the fraction on the object's mask.
    // Below: occluded (an object mostly hidden constrains its pose too little to trust).
    double min_visible_fraction = 0.5;
    // Of the model's projected area, the fraction where the camera sees through it (measured
    // depth behind the model, off the mask). Above: inconsistent (the pose is wrong there).
    double max_free_space_fraction = 0.1;
    // Motion away from the prediction (metres at the object's radius, per frame since the last
    // measurement while no gripper carries it) above which the fit is trusted only when at
    // least `jump_min_visible_fraction` of the model is visible. Else: inconsistent.
    double max_innovation_m = 0.02;
    double jump_min_visible_fraction = 0.8;
    // The fit's own rotation uncertainty (FrameQuality::rotation_sigma_rad) above which a
    // measured frame is flagged uncertain rather than ok. 1.4 degrees puts a gross rotation
    // error (5 degrees) 3.5 sigma out: at 2 degrees, two frames of the 2.5 cm sample box were
    // flagged ok 7 degrees off.
    double max_rotation_sigma_rad = 0.025;
    // While one gripper holds the object, ee_from_object stays put. A measured frame whose fit
    // turns or moves away from what most of the held stretch's fits agree on by more than this
    // (and than three of its own rotation sigmas) is flagged inconsistent: a run of fits that
    // turns away together, a little each frame, passes the one-step innovation test.
    double max_grasp_deviation_rad = 0.05;
    double max_grasp_deviation_m = 0.005;
  } quality;
  int min_visible_points = 30;  // fewer cleaned points: no measurement (few_points)

  // Checks every field; the error names it with `prefix`, e.g.
  // "object_poses.icp.max_iterations: 0 is not in [1, 1000]".
  [[nodiscard]] Status Validate(const std::string& prefix = "object_poses") const;
};

// The model cloud of a mesh: dense area-weighted samples (up to 4 · max_sample_points), the
// exterior ones kept, then an even stride down to max_sample_points.
PointCloud BuildModelCloud(const MeshModel& mesh, const EstimatorOptions::Model& options);

// Per-frame status of an object's pose.
enum class PoseFlag {
  kOk,            // measured this frame (and smoothed)
  kFewPoints,     // fewer than min_visible_points after clean-up
  kNoMask,        // no pixel of the object in the mask
  kIcpDiverged,   // registration failed its inlier test
  kInterpolated,  // no usable measurement: pose filled by the smoother from its neighbours
  kOccluded,      // less than quality.min_visible_fraction of the model visible
  // The fit contradicts the depth (free space), jumps against the motion model, or leaves the
  // grasp the rest of the carry shows.
  kInconsistent,
  // Measured (the smoother uses it, weighted by its information), but the data pin its rotation
  // down no better than quality.max_rotation_sigma_rad (a small object a few pixels wide).
  kUncertain,
};
const char* PoseFlagName(PoseFlag flag);

struct FrameQuality {
  // kOk, kUncertain or kInterpolated once the track is filled.
  PoseFlag flag = PoseFlag::kNoMask;
  // Why there is no measurement (kOk if there is; kUncertain if there is one, too uncertain).
  PoseFlag measurement = PoseFlag::kNoMask;
  double inlier_ratio = 0;  // of the cleaned points, after registration
  double rmse_m = 0;        // point-to-plane RMS of the inliers
  int mask_pixels = 0;      // before clean-up
  int visible_points = 0;   // after clean-up
  bool held = false;        // a closed gripper is within reach (grasp latch)
  // The fit's evidence (visibility.h), at the fitted pose; 0 where nothing was fitted.
  double visible_fraction = 0;
  double free_space_fraction = 0;
  // Motion from the prediction to the fit, metres at the object's radius; NaN without one.
  double innovation_m = std::nan("");
  // The fit's own rotation uncertainty (radians, the largest standard deviation of the rotation
  // from the registration's information, translation marginalised, the continuous symmetry's
  // axis left out); NaN where nothing was fitted.
  double rotation_sigma_rad = std::nan("");
  // visible_fraction · (1 − free_space_fraction) for a measurement (flag kOk), else 0: how much
  // of the object's surface backs its pose this frame.
  double confidence = 0;
};

struct ObjectTrack {
  std::string name;
  bool model_based = false;
  // One per frame. NaN only when the object was never measured (observed_frames == 0).
  std::vector<Eigen::Isometry3d> world_from_object;
  std::vector<Eigen::Isometry3d> world_from_object_raw;  // before smoothing (NaN if unmeasured)
  std::vector<FrameQuality> quality;
  int observed_frames = 0;        // frames with a measurement (flag kOk or kUncertain)
  int first_observed_frame = -1;  // model-free: the frame that defined the object frame
  // [frame][end effector]: from the end effector to the nearest point of the object's surface
  // (mesh samples, or the model-free first-frame cloud) at the final pose; NaN where the pose is
  // unknown or the episode has no robot. Affordance anchors by it: a drawer's handle, where the
  // gripper closes, is far from the cabinet's origin.
  std::vector<std::vector<double>> ee_surface_distance_m;
  // Non-empty when the smoother failed: the poses are the unsmoothed measurements, interpolated.
  std::string smoothing_error;
  // Wall time: clean-up of every frame, first-frame initialisation, warm-started registration of
  // the other frames, smoothing.
  double cleanup_ms = 0, init_ms = 0, track_ms = 0, smooth_ms = 0;
};

struct EpisodeInput {
  CameraModel camera;
  std::vector<FrameObservation> frames;
  std::vector<RobotFrame> robot;  // empty, or one per frame
  std::vector<ObjectSpec> objects;
};

struct EpisodeResult {
  std::vector<ObjectTrack> objects;  // in EpisodeInput::objects order
  double total_ms = 0;
};

// Called after each registered object-frame with (done, total) over every object's frames.
using EstimateProgress = std::function<void(uint64_t done, uint64_t total)>;

// Runs the estimator on one episode. Errors (bad options, a NaN world_from_cam, a mesh that fails
// to load, ...) name the field, frame or file; per-frame trouble is reported in the quality.
[[nodiscard]] StatusOr<EpisodeResult> EstimateEpisode(const EpisodeInput& input,
                                                      const EstimatorOptions& options,
                                                      const EstimateProgress& progress = {});

}  // namespace giftprep::object_poses

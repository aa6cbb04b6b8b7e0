// Episode smoothing of one object's track in Ceres (smoother.cc is the library's only Ceres
// include): robust measurement factors weighted by each frame's information, constant-velocity
// factors over consecutive frame triples, and grasp-latch factors (ee_from_object constant)
// between consecutive frames a gripper holds the object in. SPARSE_NORMAL_CHOLESKY on SuiteSparse.
#pragma once

#include <Eigen/Geometry>
#include <optional>
#include <vector>

#include "pipeline/status.h"
#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

struct TrackMeasurement {
  Eigen::Isometry3d world_from_object = Eigen::Isometry3d::Identity();
  // Upper-triangular square root of the information of the right perturbation
  // (R' = R·Exp(δω), t' = t + R·δt), ordered (δω, δt).
  Eigen::Matrix<double, 6, 6> sqrt_information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct SmootherFrame {
  std::optional<TrackMeasurement> measurement;
  // Set when the same gripper holds the object at this frame and the next one: its
  // world_from_ee at this frame and at the next.
  std::optional<std::pair<Eigen::Isometry3d, Eigen::Isometry3d>> latch_to_next;
  Eigen::Isometry3d initial = Eigen::Isometry3d::Identity();  // starting value
};

struct SmootherReport {
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;
  bool converged = false;
};

// Solves for every frame's world_from_object. At least one frame must carry a measurement.
[[nodiscard]] StatusOr<std::vector<Eigen::Isometry3d>> SmoothTrack(
    const std::vector<SmootherFrame>& frames, const EstimatorOptions::Smoothing& options,
    SmootherReport* report = nullptr);

// The sqrt information the smoother uses for an ICP information matrix: scaled by the
// measurement weight, with the covariance floored by the options' floor sigmas.
Eigen::Matrix<double, 6, 6> MeasurementSqrtInformation(
    const Eigen::Matrix<double, 6, 6>& information, const EstimatorOptions::Smoothing& options);

}  // namespace giftprep::object_poses

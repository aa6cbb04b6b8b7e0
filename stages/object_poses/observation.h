// Observation clean-up: one object's masked depth in one frame to a world point cloud.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "pipeline/status.h"
#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

// Undistorted normalised image coordinates (x/z, y/z) of every pixel centre, row-major,
// computed once per camera (cv::undistortPoints when there is distortion).
[[nodiscard]] StatusOr<std::vector<Eigen::Vector2f>> ComputePixelRays(const CameraModel& camera);

struct CleanupCounts {
  int mask_pixels = 0;  // pixels with the object's id
  int eroded = 0;       // left after mask erosion
  int valid_depth = 0;  // ... with depth in the range gate and no flying-pixel step
  int points = 0;       // after voxel downsampling, the point cap and outlier removal
};

// Mask erosion, flying-pixel removal, range gate, back-projection through `rays` into the world,
// voxel downsampling, an even stride to max_points, statistical outlier removal.
PointCloud CleanObservation(const CameraModel& camera, const std::vector<Eigen::Vector2f>& rays,
                            const FrameObservation& frame, uint16_t instance_id,
                            const EstimatorOptions::Cleanup& options, CleanupCounts* counts);

struct Silhouette;

// The object's silhouette (its uneroded mask) in `frame`: a distance map `margin_px` beyond the
// mask's bounding box. Empty (width 0) when the mask is.
Silhouette BuildSilhouette(const CameraModel& camera, const FrameObservation& frame,
                           uint16_t instance_id, int margin_px);

}  // namespace giftprep::object_poses

// How much of an object the camera sees at a pose, and whether the depth image contradicts the
// pose: the evidence behind a frame's confidence (FrameQuality).
//
// The model's camera-facing surface is rendered at the pose into a pixel z-buffer (each sample
// splatted over the pixels its spacing spans). Every covered pixel is then one of
//   seen        on the object's mask;
//   occluded    off the mask, with measured depth in front of the model (the gripper,
//               another object);
//   free space  off the mask, with measured depth behind the model: the camera looks through
//               where the pose puts a surface, so the pose is wrong there;
//   unknown     off the mask with no depth (a hole tells nothing), or with depth within the
//               margin of the model's (an eroded mask's border, the table the object stands on).
// The visible fraction (seen / covered) cannot exceed the mask's area over the model's
// projected area, whatever the pose: a wrong pose cannot make a mostly hidden object look
// visible by sliding its model onto the few pixels that are.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>

#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

struct ModelVisibility {
  int model_px = 0;         // pixels the model's camera-facing surface covers in the image
  int seen_px = 0;          // ... on the object's mask
  int occluded_px = 0;      // ... behind something nearer
  int free_space_px = 0;    // ... where the camera sees through the model
  int unknown_px = 0;       // ... without evidence either way
  int mask_px = 0;          // pixels of the object's mask
  int mask_covered_px = 0;  // ... covered by the model

  double visible_fraction() const { return Ratio(seen_px, model_px); }
  double free_space_fraction() const { return Ratio(free_space_px, model_px); }
  double mask_covered_fraction() const { return Ratio(mask_covered_px, mask_px); }

 private:
  static double Ratio(int a, int b) { return b > 0 ? static_cast<double>(a) / b : 0.0; }
};

// The evidence of `frame` about the object `instance_id` posed at `world_from_object`.
// `model` holds object-frame samples with outward normals, `spacing_m` apart on average;
// `margin_m` is how far measured depth may sit from the model's and still be the same surface.
ModelVisibility MeasureVisibility(const PointCloud& model, double spacing_m,
                                  const CameraModel& camera, const FrameObservation& frame,
                                  uint16_t instance_id, const Eigen::Isometry3d& world_from_object,
                                  double margin_m);

// The largest visible fraction any pose near `world_from_object` could reach: the mask's pixel
// count over the model's projected area there. Cheap (no classification), for skipping the
// registration of a frame in which the object is mostly hidden.
double VisibleFractionBound(const PointCloud& model, double spacing_m, const CameraModel& camera,
                            const FrameObservation& frame, uint16_t instance_id,
                            const Eigen::Isometry3d& world_from_object);

}  // namespace giftprep::object_poses

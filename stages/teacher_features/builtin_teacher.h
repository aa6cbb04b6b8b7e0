// The built-in geometry teacher: patch features computed from depth alone, so the
// whole pipeline runs on any machine. Per view the image is split into a grid of adaptive bins
// (edges floor(i·H/h) .. ceil((i+1)·H/h)); each patch gets kBuiltinDim channels:
//   0-2   mean camera-frame point (x, y, z) of its valid pixels, metres (OpenCV axes)
//   3-5   the same point in world coordinates (cam_from_world inverted)
//   6-8   camera-frame unit surface normal: smallest-eigenvalue eigenvector of the points'
//         covariance, turned towards the camera; zero when the patch is degenerate (< 3 points)
//   9-11  that normal in world coordinates
//   12    standard deviation of the valid depths, metres
//   13    fraction of the patch's pixels with valid depth
// A pixel's depth is valid when finite and in (0, max_depth]; a patch is valid when at least
// min_valid_fraction of its pixels are. Invalid patches are all zero.
#pragma once

#include <memory>

#include "stages/teacher_features/teacher.h"

namespace giftprep::teacher_features {

inline constexpr int64_t kBuiltinDim = 14;

struct BuiltinTeacherOptions {
  int64_t grid_height = 37;
  int64_t grid_width = 37;
  double max_depth = 10.0;
  double min_valid_fraction = 0.5;
  [[nodiscard]] Status Validate() const;
};

std::unique_ptr<Teacher> MakeBuiltinTeacher(const BuiltinTeacherOptions& options);

}  // namespace giftprep::teacher_features

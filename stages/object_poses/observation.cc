#include "stages/object_poses/observation.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/object_poses/cloud_ops.h"
#include "stages/object_poses/registration.h"

namespace giftprep::object_poses {

StatusOr<std::vector<Eigen::Vector2f>> ComputePixelRays(const CameraModel& camera) {
  GP_RETURN_IF_ERROR(ValidateCamera(camera));
  const int w = camera.width, h = camera.height;
  std::vector<Eigen::Vector2f> rays(static_cast<size_t>(w) * h);
  const bool distorted = std::any_of(camera.distortion.begin(), camera.distortion.end(),
                                     [](double d) { return d != 0; });
  if (!distorted) {
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        rays[static_cast<size_t>(v) * w + u] = {static_cast<float>((u - camera.cx) / camera.fx),
                                                static_cast<float>((v - camera.cy) / camera.fy)};
      }
    }
    return rays;
  }
  cv::Mat pixels(h * w, 1, CV_64FC2);
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) pixels.at<cv::Vec2d>(v * w + u) = {double(u), double(v)};
  }
  const cv::Matx33d k(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  cv::Mat normalised;
  // Iterative inversion; more iterations than the default for strong lens distortion.
  cv::undistortPoints(pixels, normalised, k, camera.distortion, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 1e-9));
  for (int i = 0; i < h * w; ++i) {
    const cv::Vec2d p = normalised.at<cv::Vec2d>(i);
    rays[i] = {static_cast<float>(p[0]), static_cast<float>(p[1])};
  }
  return rays;
}

PointCloud CleanObservation(const CameraModel& camera, const std::vector<Eigen::Vector2f>& rays,
                            const FrameObservation& frame, uint16_t instance_id,
                            const EstimatorOptions::Cleanup& options, CleanupCounts* counts) {
  CleanupCounts local;
  CleanupCounts& c = counts != nullptr ? *counts : local;
  c = {};
  PointCloud cloud;
  const int w = camera.width, h = camera.height;
  int u0 = w, v0 = h, u1 = -1, v1 = -1;
  for (int v = 0; v < h; ++v) {
    const uint16_t* row = frame.instance + static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u) {
      if (row[u] != instance_id) continue;
      ++c.mask_pixels;
      u0 = std::min(u0, u);
      u1 = std::max(u1, u);
      v0 = std::min(v0, v);
      v1 = std::max(v1, v);
    }
  }
  if (c.mask_pixels == 0) return cloud;

  // The mask in a region of interest one erosion radius larger than its bounding box.
  const int e = options.mask_erosion_px;
  const int ru0 = std::max(0, u0 - e - 1), rv0 = std::max(0, v0 - e - 1);
  const int ru1 = std::min(w - 1, u1 + e + 1), rv1 = std::min(h - 1, v1 + e + 1);
  cv::Mat mask(rv1 - rv0 + 1, ru1 - ru0 + 1, CV_8UC1);
  for (int v = rv0; v <= rv1; ++v) {
    const uint16_t* row = frame.instance + static_cast<size_t>(v) * w;
    uint8_t* out = mask.ptr<uint8_t>(v - rv0);
    for (int u = ru0; u <= ru1; ++u) out[u - ru0] = row[u] == instance_id ? 255 : 0;
  }
  if (e > 0) {
    // Outside the image counts as the object (the default border): the image edge is not the
    // object's silhouette.
    cv::erode(mask, mask,
              cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * e + 1, 2 * e + 1)));
  }

  const float* depth = frame.depth_m;
  const auto valid = [&](float z) {
    return std::isfinite(z) && z > 0 && z >= options.min_depth_m && z <= options.max_depth_m;
  };
  const float step = static_cast<float>(options.flying_pixel_threshold_m);
  const Eigen::Matrix3f rotation = frame.world_from_cam.linear().cast<float>();
  const Eigen::Vector3f translation = frame.world_from_cam.translation().cast<float>();
  Points points;
  points.reserve(c.mask_pixels);
  for (int v = rv0; v <= rv1; ++v) {
    const uint8_t* m = mask.ptr<uint8_t>(v - rv0);
    for (int u = ru0; u <= ru1; ++u) {
      if (m[u - ru0] == 0) continue;
      ++c.eroded;
      const size_t i = static_cast<size_t>(v) * w + u;
      const float z = depth[i];
      if (!valid(z)) continue;
      // Flying pixels sit between the two sides of a depth edge: a large step to any valid
      // neighbour marks them (holes are not steps).
      bool flying = false;
      if (step > 0) {
        for (int dv = -1; dv <= 1 && !flying; ++dv) {
          for (int du = -1; du <= 1; ++du) {
            const int uu = u + du, vv = v + dv;
            if ((du == 0 && dv == 0) || uu < 0 || vv < 0 || uu >= w || vv >= h) continue;
            const float zn = depth[static_cast<size_t>(vv) * w + uu];
            if (std::isfinite(zn) && zn > 0 && std::abs(zn - z) > step) {
              flying = true;
              break;
            }
          }
        }
      }
      if (flying) continue;
      ++c.valid_depth;
      const Eigen::Vector2f& r = rays[i];
      points.push_back(rotation * Eigen::Vector3f(r.x() * z, r.y() * z, z) + translation);
    }
  }
  if (options.voxel_size_m > 0) points = VoxelDownsample(points, options.voxel_size_m);
  if (options.max_points > 0 && static_cast<int>(points.size()) > options.max_points) {
    // An even stride keeps the spatial spread (the voxel filter output is spatially ordered).
    Points kept;
    kept.reserve(options.max_points);
    const double stride = static_cast<double>(points.size()) / options.max_points;
    for (int k = 0; k < options.max_points; ++k)
      kept.push_back(points[static_cast<size_t>(k * stride)]);
    points = std::move(kept);
  }
  if (options.outlier_k > 0) {
    points = RemoveStatisticalOutliers(points, options.outlier_k, options.outlier_std);
  }
  c.points = static_cast<int>(points.size());
  cloud.points = std::move(points);
  return cloud;
}

Silhouette BuildSilhouette(const CameraModel& camera, const FrameObservation& frame,
                           uint16_t instance_id, int margin_px) {
  Silhouette s;
  s.camera = camera;
  s.cam_from_world = frame.world_from_cam.inverse();
  const int w = camera.width, h = camera.height;
  int u0 = w, v0 = h, u1 = -1, v1 = -1;
  double su = 0, sv = 0;
  int count = 0;
  for (int v = 0; v < h; ++v) {
    const uint16_t* row = frame.instance + static_cast<size_t>(v) * w;
    for (int u = 0; u < w; ++u) {
      if (row[u] != instance_id) continue;
      u0 = std::min(u0, u);
      u1 = std::max(u1, u);
      v0 = std::min(v0, v);
      v1 = std::max(v1, v);
      su += u;
      sv += v;
      ++count;
    }
  }
  if (count == 0) return s;
  s.mask_center_px = {su / count, sv / count};
  s.u0 = std::max(0, u0 - margin_px);
  s.v0 = std::max(0, v0 - margin_px);
  s.width = std::min(w - 1, u1 + margin_px) - s.u0 + 1;
  s.height = std::min(h - 1, v1 + margin_px) - s.v0 + 1;
  cv::Mat outside(s.height, s.width, CV_8UC1);
  for (int v = 0; v < s.height; ++v) {
    const uint16_t* row = frame.instance + static_cast<size_t>(v + s.v0) * w + s.u0;
    uint8_t* out = outside.ptr<uint8_t>(v);
    for (int u = 0; u < s.width; ++u) out[u] = row[u] == instance_id ? 0 : 255;
  }
  cv::Mat distance;
  cv::distanceTransform(outside, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
  s.distance_px.assign(distance.begin<float>(), distance.end<float>());
  constexpr int kFillPx = 16;  // wider than the D435 shadow at table-top distances
  const auto valid = [](float z) { return std::isfinite(z) && z > 0; };
  s.depth_m.resize(static_cast<size_t>(s.width) * s.height);
  for (int v = 0; v < s.height; ++v) {
    const float* row = frame.depth_m + static_cast<size_t>(v + s.v0) * w;
    float* out = &s.depth_m[static_cast<size_t>(v) * s.width];
    for (int u = 0; u < s.width; ++u) {
      const int x = u + s.u0;
      float z = row[x];
      if (!valid(z)) {
        float left = 0, right = 0;
        for (int d = 1; d <= kFillPx && x - d >= 0; ++d) {
          if (valid(row[x - d])) {
            left = row[x - d];
            break;
          }
        }
        for (int d = 1; d <= kFillPx && x + d < w; ++d) {
          if (valid(row[x + d])) {
            right = row[x + d];
            break;
          }
        }
        z = std::max(left, right);  // 0 (no evidence) when neither side has depth
      }
      out[u] = z;
    }
  }
  return s;
}

}  // namespace giftprep::object_poses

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

namespace {

// Depth of the silhouette's region. A hole off the mask is filled with the farther of the
// nearest valid depths left and right in the row, where those lie off the mask too (the scan
// stops at the mask): the stereo shadow beside an object's edge has no depth, but what lies there
// is what the mask says is not the object, the background; without it the free-space term cannot
// stop a large flat face from sliding into the shadow. A hole on the mask stays a hole (0,
// unknown). Leaving the first pixels beside the mask unknown too (a mask eroded by a pixel or two
// leaves object there) let the sample cabinet slide: 1.5 px raised its translation median from
// 1.05 to 2.64 mm. Under-segmented masks are handled where the term is used instead (their
// border continues the object's surface, Silhouette::border_continuation).
constexpr int kShadowFillPx = 16;  // wider than the D435 shadow at table-top distances

void FillShadowHoles(const float* depth_m, int image_width, Silhouette& s) {
  const auto valid = [](float z) { return std::isfinite(z) && z > 0; };
  s.depth_m.resize(static_cast<size_t>(s.width) * s.height);
  for (int v = 0; v < s.height; ++v) {
    const float* row = depth_m + static_cast<size_t>(v + s.v0) * image_width;
    const float* distance = &s.distance_px[static_cast<size_t>(v) * s.width];
    float* out = &s.depth_m[static_cast<size_t>(v) * s.width];
    // The nearest valid depth off the mask along the row from region column u, or 0.
    const auto scan = [&](int u, int step) {
      for (int d = 1; d <= kShadowFillPx; ++d) {
        const int x = u + step * d;
        if (x < 0 || x >= s.width || distance[x] <= 0) return 0.0f;
        if (valid(row[x + s.u0])) return row[x + s.u0];
      }
      return 0.0f;
    };
    for (int u = 0; u < s.width; ++u) {
      const float z = row[u + s.u0];
      if (valid(z)) {
        out[u] = z;
      } else {
        out[u] = distance[u] <= 0 ? 0.0f : std::max(scan(u, -1), scan(u, 1));
      }
    }
  }
}

// Of the mask's border pixels with nothing in front outside, the fraction whose outside
// 4-neighbour continues their surface (valid depth within kSameSurfaceM of theirs): near
// 1 for a mask that stops short of the object's edge (a SAM2-like tool under-segments by a pixel
// or two), low for one that follows it (the outside is background, beyond a depth step, except
// where the object touches the table).
constexpr float kSameSurfaceM = 0.01f;
constexpr float kOccluderStepM = 0.02f;

double BorderContinuation(const float* depth_m, int image_width, const Silhouette& s,
                          const cv::Mat& outside) {
  const auto depth = [&](int u, int v) {
    return depth_m[static_cast<size_t>(v + s.v0) * image_width + (u + s.u0)];
  };
  const auto valid = [](float z) { return std::isfinite(z) && z > 0; };
  int border = 0, continued = 0;
  for (int v = 1; v + 1 < s.height; ++v) {
    for (int u = 1; u + 1 < s.width; ++u) {
      if (outside.at<uint8_t>(v, u) != 0) continue;
      const float z = depth(u, v);
      constexpr int kDu[] = {1, -1, 0, 0}, kDv[] = {0, 0, 1, -1};
      for (int n = 0; n < 4; ++n) {
        const int uu = u + kDu[n], vv = v + kDv[n];
        if (outside.at<uint8_t>(vv, uu) == 0) continue;
        const float zn = depth(uu, vv);
        // An occluder in front outside: an occlusion boundary, not the object's edge.
        if (valid(z) && valid(zn) && zn < z - kOccluderStepM) continue;
        ++border;
        continued += valid(z) && valid(zn) && std::abs(zn - z) < kSameSurfaceM;
      }
    }
  }
  return border > 0 ? static_cast<double>(continued) / border : 0.0;
}

}  // namespace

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
  s.border_continuation = BorderContinuation(frame.depth_m, w, s, outside);
  cv::Mat distance;
  cv::distanceTransform(outside, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
  s.distance_px.assign(distance.begin<float>(), distance.end<float>());
  FillShadowHoles(frame.depth_m, w, s);
  return s;
}

}  // namespace giftprep::object_poses

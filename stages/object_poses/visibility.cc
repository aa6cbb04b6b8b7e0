#include "stages/object_poses/visibility.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

#include "stages/object_poses/geometry.h"

namespace giftprep::object_poses {
namespace {

// Nearer than this the projection is meaningless (the camera's own body).
constexpr double kMinDepthM = 0.05;
// A sample covers at most (2·8 + 1)² pixels: a coarse model seen from very close.
constexpr int kMaxSplatHalfPx = 8;

// The model's camera-facing surface as a z-buffer over the image region it covers.
struct ZBuffer {
  int u0 = 0, v0 = 0, width = 0, height = 0;
  std::vector<float> depth_m;  // +inf where the model does not cover the pixel

  bool Covers(int u, int v) const {
    return u >= 0 && v >= 0 && u < width && v < height &&
           std::isfinite(depth_m[static_cast<size_t>(v) * width + u]);
  }
  // Inside the rendering, not on its rim: a rim pixel is only partly the model's (the edge
  // passes through it), so background depth there is no evidence against the pose.
  bool Interior(int u, int v) const {
    return Covers(u - 1, v) && Covers(u + 1, v) && Covers(u, v - 1) && Covers(u, v + 1);
  }
};

struct Splat {
  int u = 0, v = 0, half = 0;
  float z_m = 0;
};

std::vector<Splat> Project(const PointCloud& model, double spacing_m, const CameraModel& camera,
                           const Eigen::Isometry3d& cam_from_object) {
  std::vector<Splat> splats;
  splats.reserve(model.points.size() / 2);
  const Eigen::Matrix3d rotation = cam_from_object.linear();
  const double focal_px = 0.5 * (camera.fx + camera.fy);
  for (size_t i = 0; i < model.points.size(); ++i) {
    const Eigen::Vector3d p = cam_from_object * model.points[i].cast<double>();
    if (p.z() < kMinDepthM) continue;
    if (!model.normals.empty() && (rotation * model.normals[i].cast<double>()).dot(p) >= 0) {
      continue;  // a back face: the front of the object hides it
    }
    const Eigen::Vector2d xd = DistortNormalized(camera.distortion, p.x() / p.z(), p.y() / p.z());
    const double u = camera.fx * xd.x() + camera.cx, v = camera.fy * xd.y() + camera.cy;
    const int half =
        std::clamp(static_cast<int>(0.5 * spacing_m * focal_px / p.z()), 0, kMaxSplatHalfPx);
    if (!(u > -0.5 - half && v > -0.5 - half && u < camera.width - 0.5 + half &&
          v < camera.height - 0.5 + half)) {
      continue;  // off the image
    }
    splats.push_back({static_cast<int>(std::lround(u)), static_cast<int>(std::lround(v)), half,
                      static_cast<float>(p.z())});
  }
  return splats;
}

// Random samples leave pixel-sized gaps where their spacing is near a pixel's footprint: an
// uncovered pixel with at least 5 of its 8 neighbours covered takes their nearest depth.
void CloseGaps(ZBuffer& z) {
  const std::vector<float> before = z.depth_m;
  for (int v = 1; v + 1 < z.height; ++v) {
    for (int u = 1; u + 1 < z.width; ++u) {
      const size_t i = static_cast<size_t>(v) * z.width + u;
      if (std::isfinite(before[i])) continue;
      int covered = 0;
      float nearest = std::numeric_limits<float>::infinity();
      for (int dv = -1; dv <= 1; ++dv) {
        for (int du = -1; du <= 1; ++du) {
          const float d = before[i + static_cast<std::ptrdiff_t>(dv) * z.width + du];
          if (std::isfinite(d)) ++covered, nearest = std::min(nearest, d);
        }
      }
      if (covered >= 5) z.depth_m[i] = nearest;
    }
  }
}

ZBuffer Render(const PointCloud& model, double spacing_m, const CameraModel& camera,
               const Eigen::Isometry3d& cam_from_object) {
  const std::vector<Splat> splats = Project(model, spacing_m, camera, cam_from_object);
  ZBuffer z;
  if (splats.empty()) return z;
  int u0 = camera.width, v0 = camera.height, u1 = -1, v1 = -1;
  for (const Splat& s : splats) {
    u0 = std::min(u0, s.u - s.half);
    v0 = std::min(v0, s.v - s.half);
    u1 = std::max(u1, s.u + s.half);
    v1 = std::max(v1, s.v + s.half);
  }
  z.u0 = std::max(0, u0);
  z.v0 = std::max(0, v0);
  z.width = std::min(camera.width - 1, u1) - z.u0 + 1;
  z.height = std::min(camera.height - 1, v1) - z.v0 + 1;
  if (z.width <= 0 || z.height <= 0) return ZBuffer{};
  z.depth_m.assign(static_cast<size_t>(z.width) * z.height, std::numeric_limits<float>::infinity());
  for (const Splat& s : splats) {
    for (int v = std::max(s.v - s.half, z.v0); v <= std::min(s.v + s.half, z.v0 + z.height - 1);
         ++v) {
      float* row = &z.depth_m[static_cast<size_t>(v - z.v0) * z.width];
      for (int u = std::max(s.u - s.half, z.u0); u <= std::min(s.u + s.half, z.u0 + z.width - 1);
           ++u) {
        row[u - z.u0] = std::min(row[u - z.u0], s.z_m);
      }
    }
  }
  CloseGaps(z);
  return z;
}

int CountMask(const CameraModel& camera, const FrameObservation& frame, uint16_t instance_id) {
  const size_t pixels = static_cast<size_t>(camera.width) * camera.height;
  return static_cast<int>(std::count(frame.instance, frame.instance + pixels, instance_id));
}

}  // namespace

ModelVisibility MeasureVisibility(const PointCloud& model, double spacing_m,
                                  const CameraModel& camera, const FrameObservation& frame,
                                  uint16_t instance_id, const Eigen::Isometry3d& world_from_object,
                                  double margin_m) {
  ModelVisibility out;
  out.mask_px = CountMask(camera, frame, instance_id);
  const ZBuffer z =
      Render(model, spacing_m, camera, frame.world_from_cam.inverse() * world_from_object);
  for (int v = 0; v < z.height; ++v) {
    for (int u = 0; u < z.width; ++u) {
      const size_t zi = static_cast<size_t>(v) * z.width + u;
      if (!z.Covers(u, v)) continue;
      ++out.model_px;
      const size_t i = static_cast<size_t>(v + z.v0) * camera.width + (u + z.u0);
      if (frame.instance[i] == instance_id) {
        ++out.seen_px;
        ++out.mask_covered_px;
        continue;
      }
      const float measured_m = frame.depth_m[i];
      if (!(std::isfinite(measured_m) && measured_m > 0)) {
        ++out.unknown_px;  // a hole is no evidence of free space
      } else if (measured_m < z.depth_m[zi] - margin_m) {
        ++out.occluded_px;
      } else if (measured_m > z.depth_m[zi] + margin_m && z.Interior(u, v)) {
        ++out.free_space_px;
      } else {
        ++out.unknown_px;
      }
    }
  }
  return out;
}

double VisibleFractionBound(const PointCloud& model, double spacing_m, const CameraModel& camera,
                            const FrameObservation& frame, uint16_t instance_id,
                            const Eigen::Isometry3d& world_from_object) {
  const int mask_px = CountMask(camera, frame, instance_id);
  const ZBuffer z =
      Render(model, spacing_m, camera, frame.world_from_cam.inverse() * world_from_object);
  const auto covered =
      std::count_if(z.depth_m.begin(), z.depth_m.end(), [](float d) { return std::isfinite(d); });
  // Nothing projects into the image at this pose: the guess is off, not the object hidden.
  if (covered == 0) return mask_px > 0 ? 1.0 : 0.0;
  return std::min(1.0, static_cast<double>(mask_px) / static_cast<double>(covered));
}

}  // namespace giftprep::object_poses

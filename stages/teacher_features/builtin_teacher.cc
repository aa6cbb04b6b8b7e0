#include "stages/teacher_features/builtin_teacher.h"

#include <Eigen/Dense>
#include <cmath>
#include <string>

namespace giftprep::teacher_features {
namespace {

class BuiltinTeacher : public Teacher {
 public:
  explicit BuiltinTeacher(const BuiltinTeacherOptions& o) : options_(o) {
    description_.teacher_id = "builtin-depth/1";
    description_.grid_height = o.grid_height;
    description_.grid_width = o.grid_width;
    description_.dim = kBuiltinDim;
    description_.needs_depth = true;
  }
  const TeacherDescription& Description() const override { return description_; }
  Status BeginEpisode(const std::string&, int64_t, const std::vector<TeacherView>& views) override {
    for (const TeacherView& v : views) {
      if (v.height < options_.grid_height || v.width < options_.grid_width) {
        return InvalidInput("teacher_features.builtin.grid_height/grid_width: " +
                            std::to_string(options_.grid_height) + "x" +
                            std::to_string(options_.grid_width) + " is finer than view '" + v.name +
                            "' (" + std::to_string(v.height) + "x" + std::to_string(v.width) + ")");
      }
    }
    return Status::Ok();
  }
  Status Infer(const TeacherFrame& frame, TeacherOutput& out) override;

 private:
  BuiltinTeacherOptions options_;
  TeacherDescription description_;
};

Status BuiltinTeacher::Infer(const TeacherFrame& frame, TeacherOutput& out) {
  const int64_t gh = options_.grid_height, gw = options_.grid_width;
  const auto cells = static_cast<size_t>(gh * gw);
  out.features.assign(frame.views.size() * cells * kBuiltinDim, 0.0f);
  out.valid.assign(frame.views.size() * cells, 0);
  for (size_t v = 0; v < frame.views.size(); ++v) {
    const TeacherView& view = frame.views[v];
    if (view.depth == nullptr) {
      return InvalidInput("episode " + frame.episode_id + " view '" + view.name +
                          "': the built-in teacher needs depth and the artifact has none "
                          "(replay.depth: false?)");
    }
    const double fx = view.intrinsics[0], cx = view.intrinsics[2];
    const double fy = view.intrinsics[4], cy = view.intrinsics[5];
    Eigen::Matrix3d cam_R_world;
    Eigen::Vector3d cam_t_world;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) cam_R_world(r, c) = view.cam_from_world[r * 4 + c];
      cam_t_world(r) = view.cam_from_world[r * 4 + 3];
    }
    const Eigen::Matrix3d world_R_cam = cam_R_world.transpose();
    const Eigen::Vector3d world_t_cam = -world_R_cam * cam_t_world;
    const int64_t H = view.height, W = view.width;
    for (int64_t gy = 0; gy < gh; ++gy) {
      const int64_t y0 = gy * H / gh, y1 = ((gy + 1) * H + gh - 1) / gh;
      for (int64_t gx = 0; gx < gw; ++gx) {
        const int64_t x0 = gx * W / gw, x1 = ((gx + 1) * W + gw - 1) / gw;
        Eigen::Vector3d sum = Eigen::Vector3d::Zero();
        Eigen::Matrix3d outer = Eigen::Matrix3d::Zero();
        double depth_sum = 0, depth_sq = 0;
        int64_t n = 0;
        for (int64_t y = y0; y < y1; ++y) {
          for (int64_t x = x0; x < x1; ++x) {
            const double z = view.depth[y * W + x];
            if (!std::isfinite(z) || z <= 0 || z > options_.max_depth) continue;
            // Pixel centre (x + 0.5): K maps the image's continuous coordinates.
            const Eigen::Vector3d p((static_cast<double>(x) + 0.5 - cx) * z / fx,
                                    (static_cast<double>(y) + 0.5 - cy) * z / fy, z);
            sum += p;
            outer += p * p.transpose();
            depth_sum += z;
            depth_sq += z * z;
            ++n;
          }
        }
        const auto total = static_cast<double>((y1 - y0) * (x1 - x0));
        const double fraction = static_cast<double>(n) / total;
        if (n == 0 || fraction < options_.min_valid_fraction) continue;
        const size_t cell = v * cells + static_cast<size_t>(gy * gw + gx);
        float* f = out.features.data() + cell * kBuiltinDim;
        const double count = static_cast<double>(n);
        const Eigen::Vector3d mean = sum / count;
        const Eigen::Vector3d world_mean = world_R_cam * mean + world_t_cam;
        Eigen::Vector3d normal = Eigen::Vector3d::Zero();
        if (n >= 3) {
          const Eigen::Matrix3d cov = outer / count - mean * mean.transpose();
          Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
          normal = eig.eigenvectors().col(0);
          if (normal.dot(mean) > 0) normal = -normal;  // towards the camera
        }
        const Eigen::Vector3d world_normal = world_R_cam * normal;
        const double variance =
            std::max(0.0, depth_sq / count - (depth_sum / count) * (depth_sum / count));
        for (int k = 0; k < 3; ++k) {
          f[k] = static_cast<float>(mean(k));
          f[3 + k] = static_cast<float>(world_mean(k));
          f[6 + k] = static_cast<float>(normal(k));
          f[9 + k] = static_cast<float>(world_normal(k));
        }
        f[12] = static_cast<float>(std::sqrt(variance));
        f[13] = static_cast<float>(fraction);
        out.valid[cell] = 1;
      }
    }
  }
  return Status::Ok();
}

}  // namespace

Status BuiltinTeacherOptions::Validate() const {
  if (grid_height < 1 || grid_width < 1) {
    return InvalidInput(
        "teacher_features.builtin.grid_height/grid_width: " + std::to_string(grid_height) + "x" +
        std::to_string(grid_width) + " must be at least 1x1");
  }
  if (!(max_depth > 0)) {
    return InvalidInput("teacher_features.builtin.max_depth: " + std::to_string(max_depth) +
                        " must be > 0");
  }
  if (!(min_valid_fraction > 0 && min_valid_fraction <= 1)) {
    return InvalidInput("teacher_features.builtin.min_valid_fraction: " +
                        std::to_string(min_valid_fraction) + " must be in (0, 1]");
  }
  return Status::Ok();
}

std::unique_ptr<Teacher> MakeBuiltinTeacher(const BuiltinTeacherOptions& options) {
  return std::make_unique<BuiltinTeacher>(options);
}

}  // namespace giftprep::teacher_features

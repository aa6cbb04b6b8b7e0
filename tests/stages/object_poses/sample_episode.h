// Reads a sample-world RGB-D episode folder (schemas/rgbd_episode) with its ground truth into
// the object_poses estimator's input, for the estimator test and the benchmark. Test support
// only: the ingest stage is the real reader.
#pragma once

#include <Eigen/Geometry>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/object_poses/estimator.h"

namespace giftprep::testing {

struct SampleEpisode {
  std::filesystem::path dir;
  object_poses::CameraModel camera;
  Eigen::Isometry3d world_from_cam = Eigen::Isometry3d::Identity();
  std::vector<std::vector<float>> depth_m;      // per frame [H*W]
  std::vector<std::vector<uint16_t>> instance;  // per frame [H*W]
  std::vector<object_poses::RobotFrame> robot;
  std::vector<object_poses::ObjectSpec> objects;  // meshes set (meshes/<name>.obj)
  // Per frame: object name -> world_from_object (ground_truth/object_poses.jsonl).
  std::vector<std::map<std::string, Eigen::Isometry3d>> truth;

  int num_frames() const { return static_cast<int>(depth_m.size()); }
  // Pointers into this episode: it must outlive the input. Without meshes = model-free.
  object_poses::EpisodeInput Input(bool with_meshes) const;
};

[[nodiscard]] StatusOr<SampleEpisode> LoadSampleEpisode(const std::filesystem::path& dir);

}  // namespace giftprep::testing

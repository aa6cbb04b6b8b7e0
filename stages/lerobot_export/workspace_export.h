// The GIFT targets of a built workspace as one LeRobot dataset: what `giftprep export lerobot`
// writes. From each episode's artifact (episode.json, frames.safetensors) and training-cache file
// it takes the kept frames, every camera's RGB as an MP4 video, the instruction as task, the end
// effectors' poses and closure as `observation.state`, the source's actions as `action` (where
// every episode has them), and the cache's tensors as `observation.gift.*` features
// (schemas/lerobot_export). Pure: the paths come from the caller, which knows the workspace.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/lerobot_dataset.h"

namespace giftprep::lerobot_export {

// Where one episode's inputs are.
struct ExportEpisode {
  std::string episode_id;
  std::filesystem::path episode_doc;  // episode.json
  std::filesystem::path frames;       // frames.safetensors beside it
  std::filesystem::path cache_file;   // cache/shard-NNNNN/<id>.safetensors
  // object_poses/<id>/poses.safetensors: the estimated poses, for an episode whose artifact
  // leaves them to the object_poses stage (recordings); empty otherwise.
  std::filesystem::path poses;
};

// The features every exported dataset has, in order (the state's width is 8 per end effector:
// x y z qw qx qy qz of world_from_ee, then closure).
inline constexpr const char* kStateFeature = "observation.state";
// Only when every episode has the source's actions, all of one width.
inline constexpr const char* kActionFeature = "action";
inline constexpr const char* kGoalMaskFeature = "observation.gift.goal_mask";
inline constexpr const char* kTokensFeature = "observation.gift.affordance_tokens";
inline constexpr const char* kTokensValidFeature = "observation.gift.affordance_valid";
inline constexpr const char* kGeometryFeature = "observation.gift.geometry_features";
inline constexpr const char* kGeometryValidFeature = "observation.gift.geometry_valid";
// Per token slot holding an object (anchor, other relevant objects): its world_from_object pose
// (simulation: privileged; recordings: object_poses' smoothed estimate), and whether it is known.
inline constexpr const char* kObjectPoseFeature = "observation.gift.world_from_object";
inline constexpr const char* kObjectPoseValidFeature = "observation.gift.world_from_object_valid";

// Each camera of the episode artifacts becomes a video feature named this + the camera's name.
inline constexpr const char* kImagesPrefix = "observation.images.";

struct ExportOptions {
  bool videos = true;  // every camera's RGB as an MP4 video feature
};

struct WorkspaceExport {
  LeRobotDataset dataset;
  std::vector<std::string> notes;  // what was left out and why (a feature some episode lacks)
};

// Reads every episode and builds the dataset, episodes in the given order. The episodes must
// agree on what a feature's shape depends on (fps, end effectors, views, grids, slots, teacher,
// rotation layout); the first that differs is named with the field. Errors name the file.
// The dataset's video_frames reads views.safetensors beside each episode.json when the dataset
// is written (one episode at a time).
[[nodiscard]] StatusOr<WorkspaceExport> BuildWorkspaceExport(
    const std::vector<ExportEpisode>& episodes, const ExportOptions& options = {});

}  // namespace giftprep::lerobot_export

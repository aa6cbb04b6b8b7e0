// `giftprep export lerobot --into DATASET`: the GIFT targets added as new features to an existing
// LeRobot v3.0 dataset whose episodes the workspace replayed, as LeRobot's own add_features +
// recompute_stats would leave it: every data file rewritten with the new columns, the new
// features in meta/info.json and their stats in meta/stats.json; every other file (videos, the
// episodes and tasks metadata, the old features' stats) kept as it was.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/workspace_export.h"

namespace giftprep::lerobot_export {

// Per frame of the dataset: 1 where the workspace kept the frame and the GIFT targets hold it,
// 0 where the pipeline dropped it (success / no-op filters), whose GIFT values are zeros.
inline constexpr const char* kGiftValidFeature = "observation.gift.valid";

struct AugmentReport {
  // One line per episode: the pairing, its frames, those kept, and how the actions agree.
  std::vector<std::string> episodes;
};

// `episodes` are the workspace's, in the dataset's episode order: episode i of the dataset is
// episodes[i]. Each pair must agree on its frames (the dataset's length is the source's frame
// count, frame_index the source row) and, where both have actions, on the actions of every kept
// frame (within 1e-5); anything else, a dataset of another version (v2.1: convert it first),
// another fps, or one that already has GIFT features is an error naming the dataset, episode and
// field, and the dataset is left as it was. The new dataset is staged beside it and exchanged
// with it in one rename.
[[nodiscard]] StatusOr<AugmentReport> AugmentLeRobotDataset(
    const std::filesystem::path& root, const std::vector<ExportEpisode>& episodes);

}  // namespace giftprep::lerobot_export

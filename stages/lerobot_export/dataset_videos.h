// The videos of a LeRobot dataset: one MP4 file per video holding every episode's frames in
// order (frame k of episode e at (episode e's first frame index in the dataset + k) / fps), and
// the per-channel stats of the frames as LeRobot keeps them for a video feature (values / 255).
// A part of lerobot_dataset.cc's writer.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/feature_stats.h"
#include "stages/lerobot_export/lerobot_dataset.h"

namespace giftprep::lerobot_export {

// Relative to the dataset root: videos/<name>/chunk-CCC/file-FFF.mp4.
std::string VideoFilePath(const std::string& name, int64_t chunk, int64_t file);

struct WrittenVideo {
  std::vector<int64_t> chunk_index;  // per episode: the file holding it
  std::vector<int64_t> file_index;
  std::vector<double> from_s;             // where it starts in its file, seconds
  std::vector<double> to_s;               // where it ends (exclusive)
  std::vector<FeatureStats> per_episode;  // width 3 (R, G, B), in [0, 1]
  FeatureStats dataset;
};

// Writes every video of `dataset` under `root`, asking dataset.video_frames for each episode's
// frames. A file is closed once it holds dataset.video_file_size_mb, and the next episode starts
// the next one (an episode never spans two). Exact stats (over every pixel; LeRobot samples
// frames): from per-channel histograms. Errors name the video and episode.
[[nodiscard]] StatusOr<std::vector<WrittenVideo>> WriteDatasetVideos(
    const LeRobotDataset& dataset, const std::filesystem::path& root);

// The stats of frames (n * 3 interleaved bytes) per channel, in [0, 1]; `frames` is the count.
// Quantiles are exact ('linear' between order statistics), from 256-bin histograms.
FeatureStats ChannelStats(const std::array<std::array<int64_t, 256>, 3>& histogram, int64_t frames);

}  // namespace giftprep::lerobot_export

// `giftprep export lerobot OUT | --into DATASET`: builds what the training cache needs (like
// `make -k cache_index`), then writes the kept frames of every cached episode, with their GIFT
// targets, as one LeRobot v3.0 dataset at OUT, or adds the targets to DATASET, whose episodes
// are the workspace's (stages/lerobot_export, schemas/lerobot_export).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/registry.h"

namespace giftprep::cli {

struct ExportArgs {
  std::string format = "lerobot";
  std::string out;   // a new dataset, or
  std::string into;  // an existing LeRobot v3.0 dataset the GIFT targets are added to
  // `-e` patterns (as for make): the episodes to export; empty: every cached episode. One
  // dataset has one shape per feature, so episodes of different robots go to different ones.
  std::vector<std::string> episodes;
  bool replace = false;              // replace a LeRobot dataset already at `out`
  bool videos = true;                // the cameras' RGB as MP4 videos
  int64_t data_file_size_mb = 100;   // LeRobot's split of the data files
  int64_t video_file_size_mb = 200;  // and of the video files
  int jobs = 0;
  bool wait = false;
  bool tty_progress = false;
};

// Returns the process exit code; messages go to stderr, the summary to stdout.
int ExportLeRobot(const std::string& workspace, const ExportArgs& args, Registry& registry);

}  // namespace giftprep::cli

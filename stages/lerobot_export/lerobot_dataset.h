// A LeRobot dataset (format v3.0, schemas/lerobot_export/README.md) written from plain inputs:
// the features, the tasks and each episode's columns. The workspace export fills it; this
// writer knows nothing of stages.
//
// Written: meta/info.json, meta/tasks.parquet (with the pandas index that LeRobot reads the task
// strings from), meta/episodes/chunk-000/file-000.parquet (with each episode's place in the
// data files and videos, and its stats), data/chunk-CCC/file-FFF.parquet (split by size), with
// the five features every LeRobot dataset has (timestamp = frame_index / fps, frame_index,
// episode_index, index, task_index) after the given ones, videos/<name>/chunk-000/file-000.mp4 per
// video, and meta/stats.json (feature_stats.h; videos per channel in [0, 1], shape (3, 1, 1), as
// LeRobot has them).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/parquet_table.h"

namespace giftprep::lerobot_export {

struct FeatureSpec {
  std::string name;  // no '/': LeRobot flattens stats keys with it
  ElementType type = ElementType::kFloat32;
  std::vector<int64_t> shape = {1};  // (1,) is a scalar column
  nlohmann::json names;              // null, or a list naming the last dimension's entries
  nlohmann::json info;               // optional: written as the feature's "info"
};

struct EpisodeData {
  std::string task;  // its instruction
  int64_t length = 0;
  // One column per feature, named as the feature, `length` rows each.
  std::vector<Column> columns;
};

// A camera stream, written as videos/<name>/chunk-000/file-000.mp4 holding every episode's frames
// one after the other (mp4_writer.h), and declared as a feature of dtype "video".
struct VideoSpec {
  std::string name;  // e.g. "observation.images.agentview"; no '/'
  int width = 0;     // even
  int height = 0;    // even
};

// Episode `episode`'s frames of video `video`: length * height * width * 3 bytes, RGB, rows top
// first. Called once per episode and video while the dataset is written, so that only one
// episode's frames are in memory at a time.
using VideoFrames = std::function<StatusOr<std::vector<uint8_t>>(size_t episode, size_t video)>;

// Episode e's columns, one per feature in order (as EpisodeData::columns).
using EpisodeColumns = std::function<StatusOr<std::vector<Column>>(size_t episode)>;

struct LeRobotDataset {
  double fps = 0;
  std::string robot_type;
  std::vector<FeatureSpec> features;  // the given ones, in order
  // episode_index = position. Their columns are given here, or, when `episode_columns` is set,
  // left empty and handed over by it one episode at a time while the data files are written, so
  // that a dataset larger than memory can be written.
  std::vector<EpisodeData> episodes;
  EpisodeColumns episode_columns;
  std::vector<VideoSpec> videos;
  VideoFrames video_frames;  // required when there are videos
  // A data file is closed once it holds this many MB (2^20 bytes), as LeRobot splits them; the
  // next episode starts the next file (data/chunk-CCC/file-FFF.parquet, 1000 files per chunk).
  // 0: one file per episode.
  int64_t data_file_size_mb = 100;
  // The same for each video's files (videos/<name>/chunk-CCC/file-FFF.mp4); LeRobot's 200.
  int64_t video_file_size_mb = 200;
};

// The next file after (chunk, file), as LeRobot's update_chunk_file_indices counts: 1000 files
// per chunk.
void NextFileIndex(int64_t& chunk, int64_t& file);

// Checks fps (in (0, 1e6]), that there are episodes, feature and video names (unique, no '/',
// none of the five defaults) and shapes, video sizes (even, at most 16384), each episode's columns
// against the features (names, types, shapes, rows) and the size bounds of parquet_table.h. Errors
// name the episode and feature.
[[nodiscard]] Status ValidateDataset(const LeRobotDataset& dataset);

struct WriteDatasetOptions {
  // Whether a LeRobot dataset already at the root (a folder with meta/info.json) is replaced.
  // Any other existing path is always refused.
  bool replace = false;
};

// Writes the dataset into `root`, whose parent must exist: the files go into a sibling folder
// that is synced and renamed to `root` once all are written (never over a folder made meanwhile;
// with `replace`, exchanged with the old dataset in one rename, which is then removed), so a
// failure leaves `root` as it was and no staging folder.
[[nodiscard]] Status WriteLeRobotDataset(const LeRobotDataset& dataset,
                                         const std::filesystem::path& root,
                                         const WriteDatasetOptions& options = {});

// Building blocks the writer shares with AugmentLeRobotDataset (augment_dataset.h).

// The feature's empty column as the data files store it: a scalar for (1,), fixed-size lists for
// (N,), plain nested lists for more dimensions (what Hugging Face datasets casts to its
// Array2D..5D on load).
Column EmptyColumnOf(const FeatureSpec& feature);

// A data file's path below the root: data/chunk-CCC/file-FFF.parquet.
std::string DataFilePath(int64_t chunk, int64_t file);

// A feature's entry in meta/info.json: dtype, shape, names, and info when given.
nlohmann::ordered_json FeatureJson(const FeatureSpec& feature);

// Renames the folder `staging` (a complete dataset, synced) to `target`: never over a folder made
// meanwhile; with `replace`, exchanged with the dataset at `target` in one rename, which is then
// removed. On failure before the rename, `staging` is removed too, and errors name `target`.
[[nodiscard]] Status CommitDatasetFolder(const std::filesystem::path& staging,
                                         const std::filesystem::path& target, bool replace);

}  // namespace giftprep::lerobot_export

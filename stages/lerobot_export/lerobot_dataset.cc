#include "stages/lerobot_export/lerobot_dataset.h"

#include <fcntl.h>

#include <cerrno>
#include <cmath>
#include <cstdio>  // renameat2
#include <cstring>
#include <exception>
#include <map>
#include <set>
#include <system_error>

#include "pipeline/fs.h"
#include "stages/lerobot_export/dataset_videos.h"
#include "stages/lerobot_export/feature_stats.h"
#include "stages/lerobot_export/mp4_writer.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using nlohmann::ordered_json;

constexpr const char* kCodebaseVersion = "v3.0";
constexpr int kChunksSize = 1000;
constexpr const char* kDataPath = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
constexpr const char* kVideoPath =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
// The features every LeRobot dataset has, after the given ones: timestamp (float32), the rest
// int64.
constexpr const char* kDefaultFeatures[] = {"timestamp", "frame_index", "episode_index", "index",
                                            "task_index"};

bool IsScalar(const std::vector<int64_t>& shape) { return shape.size() == 1 && shape[0] == 1; }

Column Int64Column(std::string name, std::vector<int64_t> values) {
  Column c{.name = std::move(name), .type = ElementType::kInt64};
  c.int64_values = std::move(values);
  return c;
}

// Task strings in order of first appearance: task_index = position.
std::vector<std::string> Tasks(const LeRobotDataset& d) {
  std::vector<std::string> tasks;
  std::set<std::string> seen;
  for (const EpisodeData& e : d.episodes) {
    if (seen.insert(e.task).second) tasks.push_back(e.task);
  }
  return tasks;
}

// Episode e's columns of the five default features, in kDefaultFeatures order; its frames are
// rows [first_index, first_index + length) of the dataset.
std::vector<Column> DefaultColumns(const LeRobotDataset& d, size_t e, int64_t first_index,
                                   int64_t task_index) {
  const int64_t length = d.episodes[e].length;
  Column timestamp{.name = "timestamp", .type = ElementType::kFloat32};
  std::vector<int64_t> frame_index;
  std::vector<int64_t> global_index;
  for (int64_t k = 0; k < length; ++k) {
    timestamp.float32_values.push_back(static_cast<float>(static_cast<double>(k) / d.fps));
    frame_index.push_back(k);
    global_index.push_back(first_index + k);
  }
  std::vector<Column> columns;
  columns.push_back(std::move(timestamp));
  columns.push_back(Int64Column("frame_index", std::move(frame_index)));
  columns.push_back(
      Int64Column("episode_index", std::vector<int64_t>(length, static_cast<int64_t>(e))));
  columns.push_back(Int64Column("index", std::move(global_index)));
  columns.push_back(Int64Column("task_index", std::vector<int64_t>(length, task_index)));
  return columns;
}

// Per feature (given and default, strings skipped; then the videos): each episode's stats, and
// the dataset's, aggregated from them as LeRobot aggregates.
struct DatasetStats {
  std::vector<std::string> features;
  std::vector<std::vector<FeatureStats>> per_episode;  // [feature][episode]
  std::vector<FeatureStats> dataset;                   // [feature]
  std::set<std::string> videos;  // features whose stats are per channel, shape (3, 1, 1)

  void AddVideos(const LeRobotDataset& d, const std::vector<WrittenVideo>& written) {
    for (size_t v = 0; v < written.size(); ++v) {
      features.push_back(d.videos[v].name);
      per_episode.push_back(written[v].per_episode);
      dataset.push_back(written[v].dataset);
      videos.insert(d.videos[v].name);
    }
  }
};

// A video's stats as LeRobot nests them: each per-channel list [r, g, b] as [[[r]], [[g]], [[b]]].
ordered_json NestChannels(ordered_json stats) {
  for (auto& [key, value] : stats.items()) {
    if (key == "count") continue;
    ordered_json nested = ordered_json::array();
    for (const auto& v : value) nested.push_back({{v}});
    value = std::move(nested);
  }
  return stats;
}

std::string StatsJson(const DatasetStats& stats) {
  ordered_json j = ordered_json::object();
  for (size_t f = 0; f < stats.features.size(); ++f) {
    ordered_json one = StatsToJson(stats.dataset[f]);
    j[stats.features[f]] =
        stats.videos.contains(stats.features[f]) ? NestChannels(std::move(one)) : std::move(one);
  }
  return j.dump(4) + "\n";
}

// One row per episode, episode_index 0..N-1 in order: LeRobot reads these rows by position.
// Where each episode lies in each video file: LeRobot seeks to from_timestamp + the frame's
// timestamp.
void AddVideoColumns(const LeRobotDataset& d, const std::vector<WrittenVideo>& videos, Table& t) {
  for (size_t v = 0; v < videos.size(); ++v) {
    const std::string prefix = "videos/" + d.videos[v].name + "/";
    t.columns.push_back(Int64Column(prefix + "chunk_index", videos[v].chunk_index));
    t.columns.push_back(Int64Column(prefix + "file_index", videos[v].file_index));
    for (const auto& [name, values] :
         {std::pair{"from_timestamp", &videos[v].from_s}, {"to_timestamp", &videos[v].to_s}}) {
      Column c{.name = prefix + name, .type = ElementType::kFloat64};
      c.float64_values = *values;
      t.columns.push_back(std::move(c));
    }
  }
}

// Where the data files put each episode, and its stats.
struct DataFiles {
  std::vector<int64_t> chunk_index;  // per episode
  std::vector<int64_t> file_index;
  DatasetStats stats;
};

Table EpisodesTable(const LeRobotDataset& d, const DataFiles& data,
                    const std::vector<WrittenVideo>& videos) {
  const DatasetStats& stats = data.stats;
  const auto n = static_cast<int64_t>(d.episodes.size());
  std::vector<int64_t> episode_index;
  std::vector<int64_t> length;
  std::vector<int64_t> from;
  std::vector<int64_t> to;
  Column tasks{.name = "tasks", .type = ElementType::kString, .shape = {1}};
  tasks.fixed_size_lists = false;  // list<string>, as LeRobot writes it
  int64_t rows = 0;
  for (int64_t e = 0; e < n; ++e) {
    const EpisodeData& ep = d.episodes[e];
    episode_index.push_back(e);
    tasks.string_values.push_back(ep.task);
    length.push_back(ep.length);
    from.push_back(rows);
    rows += ep.length;
    to.push_back(rows);  // exclusive
  }
  const std::vector<int64_t> zeros(n, 0);
  Table t;
  t.columns.push_back(Int64Column("episode_index", episode_index));
  t.columns.push_back(std::move(tasks));
  t.columns.push_back(Int64Column("length", length));
  t.columns.push_back(Int64Column("data/chunk_index", data.chunk_index));
  t.columns.push_back(Int64Column("data/file_index", data.file_index));
  t.columns.push_back(Int64Column("dataset_from_index", from));
  t.columns.push_back(Int64Column("dataset_to_index", to));
  AddVideoColumns(d, videos, t);
  for (size_t f = 0; f < stats.features.size(); ++f) {
    const bool video = stats.videos.contains(stats.features[f]);
    for (Column& c : StatsColumns(stats.features[f], stats.per_episode[f])) {
      if (video && c.type == ElementType::kFloat64) c.shape = {3, 1, 1};
      t.columns.push_back(std::move(c));
    }
  }
  t.columns.push_back(Int64Column("meta/episodes/chunk_index", zeros));
  t.columns.push_back(Int64Column("meta/episodes/file_index", zeros));
  return t;
}

// The tasks, indexed by their string: pandas restores the index from the "pandas" schema
// metadata (without it LeRobot's item["task"] is the task's number, not its text).
Table TasksTable(const std::vector<std::string>& tasks) {
  Table t;
  std::vector<int64_t> index(tasks.size());
  for (size_t i = 0; i < tasks.size(); ++i) index[i] = static_cast<int64_t>(i);
  t.columns.push_back(Int64Column("task_index", std::move(index)));
  Column task{.name = "task", .type = ElementType::kString};
  task.string_values = tasks;
  t.columns.push_back(std::move(task));
  const ordered_json column_index = {{"name", nullptr},
                                     {"field_name", nullptr},
                                     {"pandas_type", "unicode"},
                                     {"numpy_type", "object"},
                                     {"metadata", {{"encoding", "UTF-8"}}}};
  const auto column = [](const char* name, const char* pandas_type, const char* numpy_type) {
    return ordered_json{{"name", name},
                        {"field_name", name},
                        {"pandas_type", pandas_type},
                        {"numpy_type", numpy_type},
                        {"metadata", nullptr}};
  };
  // pandas_version: the metadata layout pandas has written since 1.x (read by every 2.x).
  const ordered_json pandas = {
      {"index_columns", {"task"}},
      {"column_indexes", {column_index}},
      {"columns", {column("task_index", "int64", "int64"), column("task", "unicode", "object")}},
      {"attributes", json::object()},
      {"creator", {{"library", "giftprep"}, {"version", "1"}}},
      {"pandas_version", "2.2.0"}};
  t.metadata = {{"pandas", pandas.dump()}};
  return t;
}

ordered_json InfoJson(const LeRobotDataset& d, size_t task_count) {
  ordered_json features = ordered_json::object();
  const auto add = [&](const std::string& name, const char* dtype,
                       const std::vector<int64_t>& shape, const json& names, const json& info) {
    ordered_json f = {{"dtype", dtype}, {"shape", shape}, {"names", names}};
    if (!info.is_null()) f["info"] = info;
    features[name] = std::move(f);
  };
  for (const FeatureSpec& f : d.features) features[f.name] = FeatureJson(f);
  for (const VideoSpec& v : d.videos) {
    const ordered_json info = {{"video.height", v.height},    {"video.width", v.width},
                               {"video.codec", kMp4Codec},    {"video.pix_fmt", kMp4PixelFormat},
                               {"video.is_depth_map", false}, {"video.fps", d.fps},
                               {"video.channels", 3},         {"has_audio", false}};
    features[v.name] = {{"dtype", "video"},
                        {"shape", {v.height, v.width, 3}},
                        {"names", {"height", "width", "channels"}},
                        {"info", info}};
  }
  for (const std::string name : kDefaultFeatures) {
    add(name, name == "timestamp" ? "float32" : "int64", {1}, nullptr, nullptr);
  }
  int64_t frames = 0;
  for (const EpisodeData& e : d.episodes) frames += e.length;
  const auto episodes = static_cast<int64_t>(d.episodes.size());
  ordered_json info = {{"codebase_version", kCodebaseVersion},
                       {"fps", d.fps},
                       {"features", std::move(features)},
                       {"total_episodes", episodes},
                       {"total_frames", frames},
                       {"total_tasks", task_count},
                       {"chunks_size", kChunksSize},
                       {"data_files_size_in_mb", d.data_file_size_mb},
                       {"video_files_size_in_mb", d.video_file_size_mb},
                       {"data_path", kDataPath},
                       {"video_path", d.videos.empty() ? json(nullptr) : json(kVideoPath)},
                       {"robot_type", d.robot_type.empty() ? json(nullptr) : json(d.robot_type)},
                       {"splits", {{"train", "0:" + std::to_string(episodes)}}}};
  // An integral fps is written as an integer, as LeRobot writes it.
  if (std::floor(d.fps) == d.fps) info["fps"] = static_cast<int64_t>(d.fps);
  return info;
}

// Episode e's columns against the features: names, types, shapes and rows.
Status ValidateEpisodeColumns(const LeRobotDataset& d, size_t e,
                              const std::vector<Column>& columns) {
  const int64_t length = d.episodes[e].length;
  const std::string where = "episode " + std::to_string(e);
  if (columns.size() != d.features.size()) {
    return InvalidInput(where + ": " + std::to_string(columns.size()) + " columns for " +
                        std::to_string(d.features.size()) + " features");
  }
  for (size_t c = 0; c < columns.size(); ++c) {
    const FeatureSpec& f = d.features[c];
    const Column& col = columns[c];
    const std::string what = where + ", feature '" + f.name + "'";
    if (col.name != f.name) return InvalidInput(what + ": column named '" + col.name + "'");
    if (col.type != f.type || col.shape != EmptyColumnOf(f).shape) {
      return InvalidInput(what + ": the column's type or shape is not the feature's");
    }
    if (!col.OnlyOwnValues()) {
      return InvalidInput(what + ": values given for a type other than its own");
    }
    int64_t want_values = 0;
    if (__builtin_mul_overflow(length, col.ValuesPerRow(), &want_values) ||
        col.ValueCount() != want_values) {
      return InvalidInput(what + ": " + std::to_string(col.ValueCount()) + " values for " +
                          std::to_string(length) + " frames of " +
                          std::to_string(col.ValuesPerRow()));
    }
  }
  return Status::Ok();
}

// Episode e's columns: those given, or those episode_columns hands over (checked here, as
// ValidateDataset checks the given ones).
StatusOr<std::vector<Column>> LoadEpisodeColumns(const LeRobotDataset& d, size_t e) {
  if (!d.episode_columns) return d.episodes[e].columns;
  GP_ASSIGN_OR_RETURN(std::vector<Column> columns, d.episode_columns(e));
  GP_RETURN_IF_ERROR(ValidateEpisodeColumns(d, e, columns));
  return columns;
}

// Adds episode e's stats of every non-string column to `stats`.
Status AddEpisodeStats(const std::vector<Column>& columns, size_t e, DatasetStats& stats) {
  size_t f = 0;
  for (const Column& c : columns) {
    if (c.type == ElementType::kString) continue;
    auto s = ComputeStats(c);
    if (!s.ok()) return s.status().WithContext("episode " + std::to_string(e));
    if (e == 0) {
      stats.features.push_back(c.name);
      stats.per_episode.emplace_back();
    }
    stats.per_episode[f++].push_back(std::move(*s));
  }
  return Status::Ok();
}

// Writes the data files episode by episode (one row group or more each), one episode's columns
// in memory at a time; a file is closed once it holds data_file_size_mb, and the next episode
// starts a new one (an episode never spans two files, as LeRobot writes them).
StatusOr<DataFiles> WriteDataFiles(const LeRobotDataset& d, const std::vector<std::string>& tasks,
                                   const fs::path& dir) {
  std::map<std::string, int64_t> task_of;
  for (size_t i = 0; i < tasks.size(); ++i) task_of[tasks[i]] = static_cast<int64_t>(i);
  const int64_t limit_bytes = d.data_file_size_mb * 1024 * 1024;  // LeRobot's MB
  DataFiles out;
  std::unique_ptr<ParquetStreamWriter> writer;
  int64_t chunk = 0;
  int64_t file = 0;
  int64_t first_index = 0;
  for (size_t e = 0; e < d.episodes.size(); ++e) {
    GP_ASSIGN_OR_RETURN(std::vector<Column> columns, LoadEpisodeColumns(d, e));
    for (size_t c = 0; c < d.features.size(); ++c) {
      columns[c].fixed_size_lists = EmptyColumnOf(d.features[c]).fixed_size_lists;
    }
    for (Column& c : DefaultColumns(d, e, first_index, task_of.at(d.episodes[e].task))) {
      columns.push_back(std::move(c));
    }
    first_index += d.episodes[e].length;
    GP_RETURN_IF_ERROR(AddEpisodeStats(columns, e, out.stats));
    if (!writer) {
      const fs::path path = dir / DataFilePath(chunk, file);
      GP_RETURN_IF_ERROR(MakeDirs(path.parent_path()));
      GP_ASSIGN_OR_RETURN(writer, ParquetStreamWriter::Open(path));
    }
    GP_RETURN_IF_ERROR(writer->Append(Table{.columns = std::move(columns)}));
    out.chunk_index.push_back(chunk);
    out.file_index.push_back(file);
    if (writer->BytesWritten() >= limit_bytes || e + 1 == d.episodes.size()) {
      GP_RETURN_IF_ERROR(writer->Close());
      writer.reset();
      NextFileIndex(chunk, file);
    }
  }
  for (const auto& per_episode : out.stats.per_episode) {
    GP_ASSIGN_OR_RETURN(FeatureStats all, AggregateStats(per_episode));
    out.stats.dataset.push_back(std::move(all));
  }
  return out;
}

// The metadata files, written once the data and videos are.
Status WriteMeta(const LeRobotDataset& d, const std::vector<std::string>& tasks, DataFiles& data,
                 const std::vector<WrittenVideo>& videos, const fs::path& dir) {
  data.stats.AddVideos(d, videos);
  GP_RETURN_IF_ERROR(MakeDirs(dir / "meta/episodes/chunk-000"));
  // One syncfs at the end stands for every file's and folder's fsync.
  const ParquetWriteOptions parquet{.durable = false};
  const WriteOptions text{.durable = false};
  GP_RETURN_IF_ERROR(WriteParquet(EpisodesTable(d, data, videos),
                                  dir / "meta/episodes/chunk-000/file-000.parquet", parquet));
  GP_RETURN_IF_ERROR(WriteParquet(TasksTable(tasks), dir / "meta/tasks.parquet", parquet));
  GP_RETURN_IF_ERROR(WriteFileAtomic(dir / "meta/stats.json", StatsJson(data.stats), text));
  GP_RETURN_IF_ERROR(
      WriteFileAtomic(dir / "meta/info.json", InfoJson(d, tasks.size()).dump(4) + "\n", text));
  return SyncFilesystem(dir);
}

// Every file of the dataset into `dir`.
Status WriteDataset(const LeRobotDataset& d, const fs::path& dir) {
  const std::vector<std::string> tasks = Tasks(d);
  // Data first: a bad value in an episode's columns stops the export before any video is encoded.
  GP_ASSIGN_OR_RETURN(DataFiles data, WriteDataFiles(d, tasks, dir));
  GP_ASSIGN_OR_RETURN(std::vector<WrittenVideo> videos, WriteDatasetVideos(d, dir));
  return WriteMeta(d, tasks, data, videos, dir);
}

// `message` with the staging folder's path replaced by the target's, which the user knows.
Status Retarget(const Status& s, const fs::path& staging, const fs::path& root) {
  std::string m = s.message();
  const std::string from = staging.string();
  for (size_t at = m.find(from); at != std::string::npos; at = m.find(from, at)) {
    m.replace(at, from.size(), root.string());
    at += root.string().size();
  }
  return {s.code(), m};
}

}  // namespace

Status ValidateDataset(const LeRobotDataset& d) {
  if (!(d.fps > 0) || !(d.fps <= 1e6)) {
    return InvalidInput("fps: " + std::to_string(d.fps) + " is not in (0, 1e6]");
  }
  // LeRobot cannot read a dataset without a task (its item["task"] fails).
  if (d.episodes.empty()) return InvalidInput("no episodes");
  std::set<std::string> names(std::begin(kDefaultFeatures), std::end(kDefaultFeatures));
  for (const FeatureSpec& f : d.features) {
    const std::string what = "feature '" + f.name + "'";
    if (f.name.empty()) return InvalidInput("a feature has no name");
    if (f.name.find('/') != std::string::npos) return InvalidInput(what + ": '/' in its name");
    if (!names.insert(f.name).second) {
      return InvalidInput(what + ": named twice, or as one of LeRobot's default features");
    }
    if (f.shape.empty()) return InvalidInput(what + ": no shape");
    if (EmptyColumnOf(f).ValuesPerRow() <= 0) {
      return InvalidInput(what + ": a dimension is not in [1, 2^31 - 1], or the shape holds " +
                          "more than 2^31 - 1 values");
    }
    if (f.type == ElementType::kString && !IsScalar(f.shape)) {
      return InvalidInput(what + ": a string feature must have shape (1,)");
    }
  }
  for (const VideoSpec& v : d.videos) {
    const std::string what = "video '" + v.name + "'";
    if (v.name.empty()) return InvalidInput("a video has no name");
    if (v.name.find('/') != std::string::npos) return InvalidInput(what + ": '/' in its name");
    if (!names.insert(v.name).second) {
      return InvalidInput(what + ": named twice, or as a feature or one of LeRobot's defaults");
    }
    if (v.width <= 0 || v.height <= 0 || v.width % 2 || v.height % 2 || v.width > 16384 ||
        v.height > 16384) {
      return InvalidInput(what + ": " + std::to_string(v.width) + "x" + std::to_string(v.height) +
                          " is not an even size up to 16384 (yuv420p video needs even sizes)");
    }
  }
  for (const auto& [name, mb] : {std::pair{"data_file_size_mb", d.data_file_size_mb},
                                 std::pair{"video_file_size_mb", d.video_file_size_mb}}) {
    if (mb < 0 || mb > (int64_t{1} << 20)) {
      return InvalidInput(std::string(name) + ": " + std::to_string(mb) + " is not in [0, 2^20]");
    }
  }
  if (!d.videos.empty() && d.fps > 1000) {
    return InvalidInput("fps: " + std::to_string(d.fps) + " is above 1000, more than video allows");
  }
  if (!d.videos.empty() && !d.video_frames) {
    return InvalidInput("videos are declared but nothing hands over their frames");
  }
  int64_t frames = 0;
  for (size_t e = 0; e < d.episodes.size(); ++e) {
    const EpisodeData& ep = d.episodes[e];
    const std::string where = "episode " + std::to_string(e);
    if (ep.length <= 0) return InvalidInput(where + ": no frames");
    frames += std::min(ep.length, kMaxValuesPerColumn);
    if (frames > kMaxValuesPerColumn) {
      return InvalidInput(where + ": more than 2^31 - 1 frames in the dataset");
    }
    if (!d.episode_columns) GP_RETURN_IF_ERROR(ValidateEpisodeColumns(d, e, ep.columns));
  }
  return Status::Ok();
}

// Renames the staged dataset to `target`: never over a folder made meanwhile (LeRobot makes an
// empty one at its root); with `replace`, exchanged with the dataset there, which is removed.
// `renamed` tells whether the new dataset is in place (then the returned error is about what
// came after).
Status CommitStaged(const fs::path& staging, const fs::path& target, bool replace, bool& renamed) {
  const unsigned flags = replace ? RENAME_EXCHANGE : RENAME_NOREPLACE;
  renamed = ::renameat2(AT_FDCWD, staging.c_str(), AT_FDCWD, target.c_str(), flags) == 0;
  if (renamed) {
    std::error_code ec;
    if (replace) fs::remove_all(staging, ec);  // now the old dataset
    if (ec) {
      return IoError(target.string() + ": the new dataset is in place, but the old one, moved to " +
                     staging.string() + ", could not be removed: " + ec.message());
    }
    if (Status synced = FsyncPath(target.parent_path()); !synced.ok()) {
      return IoError(target.string() + ": the new dataset is in place, but syncing its folder " +
                     "failed (" + synced.message() + "); it may not survive a crash");
    }
    return Status::Ok();
  }
  const int err = errno;
  if (err == EEXIST || err == ENOTEMPTY) {
    return InvalidInput(target.string() + ": already exists (made while it was written)");
  }
  if (replace && err == ENOENT) {
    return InvalidInput(target.string() + ": removed while the new dataset was written");
  }
  return IoError(target.string() + ": rename from " + staging.string() + ": " + std::strerror(err));
}

Status WriteLeRobotDataset(const LeRobotDataset& d, const fs::path& root,
                           const WriteDatasetOptions& options) {
  fs::path target = fs::absolute(root).lexically_normal();
  if (target.filename().empty()) target = target.parent_path();  // a trailing '/'
  if (target.filename() == "." || target.filename() == ".." || target == target.root_path()) {
    return InvalidInput(root.string() + ": not a folder name the dataset can have");
  }
  if (Status s = ValidateDataset(d); !s.ok()) return s.WithContext(target.string());
  std::error_code ec;
  const bool exists = fs::exists(fs::symlink_status(target, ec));
  if (exists && !options.replace) {
    return InvalidInput(target.string() + ": already exists (the export writes a new dataset)");
  }
  if (exists && (fs::is_symlink(fs::symlink_status(target, ec)) ||
                 !fs::is_regular_file(target / "meta/info.json", ec))) {
    return InvalidInput(target.string() +
                        ": exists and is not a LeRobot dataset folder (no meta/info.json); "
                        "only a dataset is replaced");
  }
  if (!fs::is_directory(target.parent_path(), ec)) {
    return NotFound(target.parent_path().string() + ": no such folder to write the dataset in");
  }
  const fs::path staging = TempSibling(target);
  Status written;
  try {
    written = WriteDataset(d, staging);
  } catch (const std::exception& e) {  // std::bad_alloc
    written = IoError(target.string() + ": " + e.what());
  }
  if (!written.ok()) {
    fs::remove_all(staging, ec);
    return Retarget(written, staging, target);
  }
  return CommitDatasetFolder(staging, target, exists);
}

void NextFileIndex(int64_t& chunk, int64_t& file) {
  if (file == kChunksSize - 1) {
    ++chunk;
    file = 0;
  } else {
    ++file;
  }
}

Column EmptyColumnOf(const FeatureSpec& f) {
  Column c{.name = f.name, .type = f.type};
  if (!IsScalar(f.shape)) c.shape = f.shape;
  c.fixed_size_lists = f.shape.size() == 1;
  return c;
}

std::string DataFilePath(int64_t chunk, int64_t file) {
  char path[64];
  std::snprintf(path, sizeof(path), "data/chunk-%03lld/file-%03lld.parquet",
                static_cast<long long>(chunk), static_cast<long long>(file));
  return path;
}

ordered_json FeatureJson(const FeatureSpec& f) {
  ordered_json j = {{"dtype", ElementTypeName(f.type)}, {"shape", f.shape}, {"names", f.names}};
  if (!f.info.is_null()) j["info"] = f.info;
  return j;
}

Status CommitDatasetFolder(const fs::path& staging, const fs::path& target, bool replace) {
  bool renamed = false;
  Status s = CommitStaged(staging, target, replace, renamed);
  if (renamed) return s;
  std::error_code ec;
  fs::remove_all(staging, ec);
  return Retarget(s, staging, target);
}

}  // namespace giftprep::lerobot_export

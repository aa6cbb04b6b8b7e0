#include "stages/lerobot_export/augment_dataset.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/lerobot_export/feature_stats.h"
#include "stages/lerobot_export/lerobot_dataset.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

constexpr int64_t kReadBudget = int64_t{4} << 30;
constexpr double kActionTolerance = 1e-5;
constexpr const char* kDefaultDataPath =
    "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

// An episode of the dataset, from its meta/episodes rows.
struct DatasetEpisode {
  int64_t length = 0;
  int64_t chunk = 0;
  int64_t file = 0;
};

// A workspace episode paired with a dataset episode.
struct Pair {
  std::string id;
  std::map<int64_t, int64_t> kept_of_row;  // source row -> kept frame
  std::vector<float> action;               // [kept, width]; empty without
  int64_t action_width = 0;
  int64_t source_frames = 0;
  double max_action_difference = 0;
};

StatusOr<ordered_json> ReadOrderedJson(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  ordered_json j = ordered_json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    return InvalidInput(path.string() + ": not a JSON object");
  return j;
}

// meta/info.json, checked for what --into relies on.
StatusOr<ordered_json> ReadInfo(const fs::path& root) {
  const fs::path path = root / "meta/info.json";
  if (!fs::exists(path)) {
    return NotFound(root.string() + ": no meta/info.json (not a LeRobot dataset)");
  }
  GP_ASSIGN_OR_RETURN(ordered_json info, ReadOrderedJson(path));
  const std::string where = path.string();
  for (const char* key : {"codebase_version", "data_path"}) {
    if (!info.contains(key) || !info[key].is_string()) {
      return InvalidInput(where + ": " + key + " is missing or not a string");
    }
  }
  const auto version = info["codebase_version"].get<std::string>();
  if (version != "v3.0") {
    return InvalidInput(where + ": codebase_version is '" + version +
                        "'; --into adds to LeRobot v3.0 datasets (convert a v2.1 one with "
                        "lerobot's convert_dataset_v21_to_v30 first)");
  }
  if (!info.contains("fps") || !info["fps"].is_number()) return InvalidInput(where + ": no fps");
  if (!info.contains("features") || !info["features"].is_object()) {
    return InvalidInput(where + ": no features");
  }
  if (info["data_path"].get<std::string>() != kDefaultDataPath) {
    return InvalidInput(where + ": data_path '" + info["data_path"].get<std::string>() +
                        "' is not LeRobot's " + kDefaultDataPath);
  }
  return info;
}

StatusOr<std::vector<DatasetEpisode>> ReadEpisodes(const fs::path& root) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root / "meta/episodes", ec);
       !ec && it != fs::end(it); it.increment(ec)) {
    if (it->is_regular_file() && it->path().extension() == ".parquet") files.push_back(it->path());
  }
  if (ec || files.empty()) return NotFound(root.string() + ": no meta/episodes/*/*.parquet");
  std::sort(files.begin(), files.end());
  std::vector<DatasetEpisode> out;
  for (const fs::path& f : files) {
    GP_ASSIGN_OR_RETURN(
        Table t, ReadParquet(f, kReadBudget,
                             {"episode_index", "length", "data/chunk_index", "data/file_index"}));
    for (const Column& c : t.columns) {
      if (c.type != ElementType::kInt64 || !c.shape.empty()) {
        return InvalidInput(f.string() + ": column '" + c.name + "' is not an integer");
      }
    }
    for (int64_t r = 0; r < t.RowCount(); ++r) {
      if (t.columns[0].int64_values[r] != static_cast<int64_t>(out.size())) {
        return InvalidInput(f.string() + ": episode_index " +
                            std::to_string(t.columns[0].int64_values[r]) + " where " +
                            std::to_string(out.size()) + " was due (rows out of order)");
      }
      out.push_back({.length = t.columns[1].int64_values[r],
                     .chunk = t.columns[2].int64_values[r],
                     .file = t.columns[3].int64_values[r]});
    }
  }
  return out;
}

StatusOr<Pair> PairEpisode(const ExportEpisode& e, const DatasetEpisode& d, size_t index) {
  GP_ASSIGN_OR_RETURN(episode::EpisodeDoc doc, episode::ReadEpisodeDoc(e.episode_doc));
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(e.frames));
  Pair p{.id = e.episode_id, .source_frames = doc.filters.source_frames};
  if (d.length != p.source_frames) {
    return InvalidInput("dataset episode " + std::to_string(index) + " has " +
                        std::to_string(d.length) + " frames, " + e.episode_id + "'s source " +
                        std::to_string(p.source_frames) +
                        ": not the episode the workspace replayed (choose and order the "
                        "workspace's episodes with -e)");
  }
  const int64_t T = doc.NumFrames();
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> rows, frames.Read<int64_t>("frame_index", {T}));
  for (int64_t k = 0; k < T; ++k) p.kept_of_row[rows[k]] = k;
  if (const auto a = frames.entries().find("action");
      a != frames.entries().end() && a->second.shape.size() == 2) {
    p.action_width = a->second.shape[1];
    GP_ASSIGN_OR_RETURN(p.action, frames.Read<float>("action", {T, p.action_width}));
  }
  return p;
}

// --- columns ---

template <typename T>
void AppendSlice(const std::vector<T>& from, int64_t row, int64_t per, std::vector<T>& to) {
  to.insert(to.end(), from.begin() + row * per, from.begin() + (row + 1) * per);
}

// Row `row` of `from` (or zeros, when row < 0) appended to `to`, of the same type and shape.
void AppendRow(const Column& from, int64_t row, Column& to) {
  const int64_t per = from.ValuesPerRow();
  const auto n = static_cast<size_t>(per);
  switch (from.type) {
    case ElementType::kFloat32:
      row < 0 ? to.float32_values.resize(to.float32_values.size() + n, 0.0f)
              : AppendSlice(from.float32_values, row, per, to.float32_values);
      return;
    case ElementType::kFloat16:
      row < 0 ? to.float16_values.resize(to.float16_values.size() + n, 0)
              : AppendSlice(from.float16_values, row, per, to.float16_values);
      return;
    case ElementType::kUInt8:
      row < 0 ? to.uint8_values.resize(to.uint8_values.size() + n, 0)
              : AppendSlice(from.uint8_values, row, per, to.uint8_values);
      return;
    case ElementType::kBool:
      row < 0 ? to.bool_values.resize(to.bool_values.size() + n, 0)
              : AppendSlice(from.bool_values, row, per, to.bool_values);
      return;
    case ElementType::kInt64:
      row < 0 ? to.int64_values.resize(to.int64_values.size() + n, 0)
              : AppendSlice(from.int64_values, row, per, to.int64_values);
      return;
    case ElementType::kFloat64:
      row < 0 ? to.float64_values.resize(to.float64_values.size() + n, 0.0)
              : AppendSlice(from.float64_values, row, per, to.float64_values);
      return;
    case ElementType::kString:
      return;  // no GIFT feature is a string
  }
}

// What --into adds, and where the values come from.
struct NewFeatures {
  std::vector<FeatureSpec> specs;    // the GIFT features, then kGiftValidFeature
  std::vector<size_t> export_index;  // of each GIFT feature in the export's features
  EpisodeColumns columns;            // the export's, per workspace episode
};

// The new columns of one episode's rows (frame_index of each), and the action check.
StatusOr<std::vector<Column>> EpisodeRows(const NewFeatures& nf, size_t j, Pair& pair,
                                          const std::vector<int64_t>& frame_index,
                                          const float* dataset_action, int64_t action_width) {
  GP_ASSIGN_OR_RETURN(std::vector<Column> source, nf.columns(j));
  std::vector<Column> out;
  for (const FeatureSpec& f : nf.specs) out.push_back(EmptyColumnOf(f));
  for (size_t r = 0; r < frame_index.size(); ++r) {
    const auto kept = pair.kept_of_row.find(frame_index[r]);
    const int64_t k = kept == pair.kept_of_row.end() ? -1 : kept->second;
    for (size_t g = 0; g < nf.export_index.size(); ++g) {
      AppendRow(source[nf.export_index[g]], k, out[g]);
    }
    out.back().bool_values.push_back(k >= 0 ? 1 : 0);
    if (k < 0 || !dataset_action || pair.action.empty()) continue;
    for (int64_t i = 0; i < action_width; ++i) {
      const double diff = std::fabs(static_cast<double>(dataset_action[r * action_width + i]) -
                                    pair.action[k * action_width + i]);
      pair.max_action_difference = std::max(pair.max_action_difference, diff);
      if (!(diff <= kActionTolerance)) {
        return InvalidInput("dataset episode " + std::to_string(j) + ", frame " +
                            std::to_string(frame_index[r]) + ": its action differs from " +
                            pair.id + "'s by " + std::to_string(diff) +
                            ": not the episode the workspace replayed");
      }
    }
  }
  return out;
}

// The rows of `column` whose `kept` is 1.
Column KeptRows(const Column& column, const std::vector<uint8_t>& kept) {
  Column out{.name = column.name,
             .type = column.type,
             .shape = column.shape,
             .fixed_size_lists = column.fixed_size_lists};
  for (size_t r = 0; r < kept.size(); ++r) {
    if (kept[r]) AppendRow(column, static_cast<int64_t>(r), out);
  }
  return out;
}

// One data file: its rows' new columns (episode by episode; stats into `per_episode`), written
// with the old ones into `staging`.
Status AugmentFile(const fs::path& root, const fs::path& staging, const std::string& rel,
                   const NewFeatures& nf, std::vector<Pair>& pairs, bool check_actions,
                   std::vector<std::vector<FeatureStats>>& per_episode,
                   std::vector<int64_t>& rows_seen) {
  const fs::path path = root / rel;
  std::vector<std::string> read = {"episode_index", "frame_index"};
  if (check_actions) read.emplace_back("action");
  GP_ASSIGN_OR_RETURN(Table t, ReadParquet(path, kReadBudget, read));
  const std::vector<int64_t>& episode = t.columns[0].int64_values;
  const std::vector<int64_t>& frame = t.columns[1].int64_values;
  if (t.columns[0].type != ElementType::kInt64 || t.columns[1].type != ElementType::kInt64) {
    return InvalidInput(path.string() + ": episode_index / frame_index are not integers");
  }
  const int64_t width = check_actions ? t.columns[2].ValuesPerRow() : 0;
  if (check_actions &&
      (t.columns[2].type != ElementType::kFloat32 || width != pairs.front().action_width)) {
    return InvalidInput(path.string() + ": action is not float32 of width " +
                        std::to_string(pairs.front().action_width) + " as the workspace's");
  }
  std::vector<Column> file_columns;
  for (const FeatureSpec& f : nf.specs) file_columns.push_back(EmptyColumnOf(f));
  for (size_t start = 0; start < episode.size();) {
    size_t end = start;
    while (end < episode.size() && episode[end] == episode[start]) ++end;
    const int64_t j = episode[start];
    if (j < 0 || j >= static_cast<int64_t>(pairs.size()) || rows_seen[j] > 0) {
      return InvalidInput(path.string() + ": rows of episode " + std::to_string(j) +
                          " where none are due (out of order, or not in meta/episodes)");
    }
    const std::vector<int64_t> frames(frame.begin() + static_cast<std::ptrdiff_t>(start),
                                      frame.begin() + static_cast<std::ptrdiff_t>(end));
    // LeRobot numbers an episode's frames 0, 1, ...: the GIFT targets follow that number.
    for (size_t r = 0; r < frames.size(); ++r) {
      if (frames[r] != static_cast<int64_t>(r)) {
        return InvalidInput(path.string() + ": episode " + std::to_string(j) + "'s row " +
                            std::to_string(r) + " has frame_index " + std::to_string(frames[r]) +
                            " (frames must run 0, 1, ... in order)");
      }
    }
    const float* action =
        check_actions ? t.columns[2].float32_values.data() + start * width : nullptr;
    auto rows = EpisodeRows(nf, j, pairs[j], frames, action, width);
    if (!rows.ok()) return rows.status().WithContext(path.string());
    const std::vector<uint8_t>& kept = rows->back().bool_values;
    for (size_t c = 0; c < rows->size(); ++c) {
      const Column* part = &(*rows)[c];
      // The GIFT features' stats cover the kept frames only (the dropped ones hold zeros, which
      // would pull a normalisation towards them); observation.gift.valid's cover every frame.
      const Column only_kept = c + 1 < rows->size() ? KeptRows(*part, kept) : *part;
      if (only_kept.ValueCount() > 0) {
        GP_ASSIGN_OR_RETURN(FeatureStats s, ComputeStats(only_kept));
        per_episode[c][j] = std::move(s);
      }
      for (int64_t r = 0; r < static_cast<int64_t>(frames.size()); ++r) {
        AppendRow(*part, r, file_columns[c]);
      }
    }
    rows_seen[j] = static_cast<int64_t>(end - start);
    start = end;
  }
  return AddColumnsToParquet(path, staging / rel, file_columns, kReadBudget);
}

// Every file of `root` but those in `skip` into `staging`: hard links where the filesystem
// allows (the videos can be large), copies otherwise.
Status LinkRest(const fs::path& root, const fs::path& staging, const std::set<std::string>& skip) {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    const std::string rel = it->path().lexically_relative(root).generic_string();
    if (it->is_symlink()) {  // kept a link (a videos/ folder elsewhere), never followed
      std::error_code copy;
      fs::copy_symlink(it->path(), staging / rel, copy);
      if (copy) return IoError((staging / rel).string() + ": " + copy.message());
      continue;
    }
    if (it->is_directory()) {
      GP_RETURN_IF_ERROR(MakeDirs(staging / rel));
      continue;
    }
    if (skip.contains(rel)) continue;
    if (!it->is_regular_file()) {
      return InvalidInput(it->path().string() +
                          ": not a regular file (the dataset is copied "
                          "file by file)");
    }
    std::error_code link;
    fs::create_hard_link(it->path(), staging / rel, link);
    if (link) {
      std::error_code copy;
      fs::copy_file(it->path(), staging / rel, copy);
      if (copy) return IoError((staging / rel).string() + ": " + copy.message());
    }
  }
  if (ec) return IoError(root.string() + ": " + ec.message());
  return Status::Ok();
}

// The new features' entries in info.json and their stats in stats.json, into `staging`.
Status WriteMeta(const fs::path& root, const fs::path& staging, ordered_json info,
                 const NewFeatures& nf, const std::vector<std::vector<FeatureStats>>& per_episode) {
  ordered_json stats = ordered_json::object();
  if (fs::exists(root / "meta/stats.json")) {
    GP_ASSIGN_OR_RETURN(stats, ReadOrderedJson(root / "meta/stats.json"));
  }
  for (size_t c = 0; c < nf.specs.size(); ++c) {
    info["features"][nf.specs[c].name] = FeatureJson(nf.specs[c]);
    std::vector<FeatureStats> parts;
    for (const FeatureStats& p : per_episode[c]) {
      if (p.count > 0) parts.push_back(p);
    }
    if (parts.empty()) continue;  // no frame kept anywhere: no stats, as for an empty feature
    GP_ASSIGN_OR_RETURN(FeatureStats all, AggregateStats(parts));
    stats[nf.specs[c].name] = StatsToJson(all);
  }
  const WriteOptions text{.durable = false};
  GP_RETURN_IF_ERROR(WriteFileAtomic(staging / "meta/info.json", info.dump(4) + "\n", text));
  return WriteFileAtomic(staging / "meta/stats.json", stats.dump(4) + "\n", text);
}

StatusOr<NewFeatures> GiftFeatures(const std::vector<ExportEpisode>& episodes,
                                   const ordered_json& info, const std::string& where) {
  GP_ASSIGN_OR_RETURN(WorkspaceExport built, BuildWorkspaceExport(episodes, {.videos = false}));
  if (std::fabs(built.dataset.fps - info["fps"].get<double>()) > 1e-9) {
    return InvalidInput(where + ": fps " + info["fps"].dump() + ", the workspace's episodes " +
                        std::to_string(built.dataset.fps));
  }
  NewFeatures nf{.columns = built.dataset.episode_columns};
  for (size_t i = 0; i < built.dataset.features.size(); ++i) {
    const FeatureSpec& f = built.dataset.features[i];
    if (!f.name.starts_with("observation.gift.")) continue;
    nf.specs.push_back(f);
    nf.export_index.push_back(i);
  }
  nf.specs.push_back({.name = kGiftValidFeature,
                      .type = ElementType::kBool,
                      .info = {{"meaning",
                                "the workspace kept this frame: the observation.gift "
                                "features hold its targets (0: dropped by the "
                                "success / no-op filters, values zero)"}}});
  for (const FeatureSpec& f : nf.specs) {
    if (info["features"].contains(f.name)) {
      return InvalidInput(where + ": already has a feature '" + f.name +
                          "' (export into a dataset without GIFT targets)");
    }
  }
  return nf;
}

Status WriteStaged(const fs::path& root, const fs::path& staging, const ordered_json& info,
                   const std::vector<DatasetEpisode>& dataset, const NewFeatures& nf,
                   std::vector<Pair>& pairs, bool check_actions);
AugmentReport Report(const std::vector<DatasetEpisode>& dataset, const std::vector<Pair>& pairs,
                     bool check_actions);

}  // namespace

StatusOr<AugmentReport> AugmentLeRobotDataset(const fs::path& root_in,
                                              const std::vector<ExportEpisode>& episodes) {
  fs::path root = fs::absolute(root_in).lexically_normal();
  if (root.filename().empty()) root = root.parent_path();
  std::error_code link_ec;
  if (fs::is_symlink(fs::symlink_status(root, link_ec))) {
    return InvalidInput(root.string() + ": a symbolic link; give the dataset folder itself (" +
                        fs::read_symlink(root, link_ec).string() + ")");
  }
  GP_ASSIGN_OR_RETURN(ordered_json info, ReadInfo(root));
  GP_ASSIGN_OR_RETURN(std::vector<DatasetEpisode> dataset, ReadEpisodes(root));
  if (dataset.size() != episodes.size()) {
    return InvalidInput(root.string() + ": " + std::to_string(dataset.size()) +
                        " episodes, the workspace's selection " + std::to_string(episodes.size()) +
                        ": --into needs the dataset's episodes to be the workspace's, in order "
                        "(choose them with -e)");
  }
  std::vector<Pair> pairs;
  for (size_t i = 0; i < episodes.size(); ++i) {
    auto p = PairEpisode(episodes[i], dataset[i], i);
    if (!p.ok()) return p.status().WithContext(root.string());
    pairs.push_back(std::move(*p));
  }
  GP_ASSIGN_OR_RETURN(NewFeatures nf, GiftFeatures(episodes, info, root.string()));
  const bool check_actions =
      info["features"].contains("action") &&
      std::all_of(pairs.begin(), pairs.end(), [](const Pair& p) { return !p.action.empty(); });
  const fs::path staging = TempSibling(root);
  Status s = MakeDirs(staging);
  try {
    if (s.ok()) s = WriteStaged(root, staging, info, dataset, nf, pairs, check_actions);
  } catch (const std::exception& e) {  // std::bad_alloc, a filesystem error
    s = IoError(root.string() + ": " + e.what());
  }
  if (!s.ok()) {
    std::error_code ec;
    fs::remove_all(staging, ec);
    return s;
  }
  GP_RETURN_IF_ERROR(CommitDatasetFolder(staging, root, /*replace=*/true));
  return Report(dataset, pairs, check_actions);
}

namespace {

// The augmented dataset, whole, into `staging`.
Status WriteStaged(const fs::path& root, const fs::path& staging, const ordered_json& info,
                   const std::vector<DatasetEpisode>& dataset, const NewFeatures& nf,
                   std::vector<Pair>& pairs, bool check_actions) {
  std::vector<std::vector<FeatureStats>> per_episode(nf.specs.size(),
                                                     std::vector<FeatureStats>(pairs.size()));
  std::vector<int64_t> rows_seen(pairs.size(), 0);
  std::set<std::string> written = {"meta/info.json", "meta/stats.json"};
  Status s = Status::Ok();
  for (size_t i = 0; s.ok() && i < dataset.size(); ++i) {
    const std::string rel = DataFilePath(dataset[i].chunk, dataset[i].file);
    if (!written.insert(rel).second) continue;
    s = MakeDirs((staging / rel).parent_path());
    if (s.ok()) {
      s = AugmentFile(root, staging, rel, nf, pairs, check_actions, per_episode, rows_seen);
    }
  }
  for (size_t i = 0; s.ok() && i < dataset.size(); ++i) {
    if (rows_seen[i] != dataset[i].length) {
      s = InvalidInput(root.string() + ": episode " + std::to_string(i) + " has " +
                       std::to_string(rows_seen[i]) + " rows in its data file, " +
                       std::to_string(dataset[i].length) + " in meta/episodes");
    }
  }
  if (s.ok()) s = LinkRest(root, staging, written);
  if (s.ok()) s = WriteMeta(root, staging, info, nf, per_episode);
  if (s.ok()) s = SyncFilesystem(staging);
  return s;
}

AugmentReport Report(const std::vector<DatasetEpisode>& dataset, const std::vector<Pair>& pairs,
                     bool check_actions) {
  AugmentReport report;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const Pair& p = pairs[i];
    const auto kept = static_cast<int64_t>(p.kept_of_row.size());
    char actions[96];
    if (check_actions) {
      std::snprintf(actions, sizeof(actions), "actions agree (max |difference| %.2g)",
                    p.max_action_difference);
    } else {
      std::snprintf(actions, sizeof(actions), "no actions to compare");
    }
    report.episodes.push_back(
        "episode " + std::to_string(i) + " = " + p.id + ": " + std::to_string(dataset[i].length) +
        " frames, " + std::to_string(kept) + " kept, " + std::to_string(dataset[i].length - kept) +
        " dropped (observation.gift.valid 0); " + actions);
  }
  return report;
}

}  // namespace
}  // namespace giftprep::lerobot_export

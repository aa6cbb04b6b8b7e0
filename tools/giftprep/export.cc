#include "tools/giftprep/export.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>
#include <vector>

#include "pipeline/engine.h"
#include "pipeline/json_file.h"
#include "pipeline/manifest.h"
#include "pipeline/selection.h"
#include "pipeline/workspace.h"
#include "stages/cache/cache_file.h"
#include "stages/lerobot_export/augment_dataset.h"
#include "stages/lerobot_export/workspace_export.h"

namespace giftprep::cli {
namespace {

namespace fs = std::filesystem;
using lerobot_export::ExportEpisode;

int Fail(const Status& s) {
  std::cerr << "giftprep: error: " << s.message() << "\n";
  return ExitCodeFor(s);
}

// The committed cache index, once `make cache_index` has run.
StatusOr<cache::CacheIndexDoc> LoadCacheIndex(const Workspace& ws, fs::path& index_path) {
  GP_ASSIGN_OR_RETURN(std::optional<StageRecord> rec,
                      LoadDatasetRecord(ws.DatasetRecordDir(), "cache_index"));
  if (!rec || !rec->ok || rec->outputs.empty()) {
    return Internal("export: the cache index was not built" +
                    (rec && !rec->ok ? " (" + rec->error + ")" : std::string()) +
                    "; see `giftprep status --explain cache_index`");
  }
  index_path = ws.output_dir / rec->outputs.front().path;
  GP_ASSIGN_OR_RETURN(nlohmann::json j, ReadJsonFile(index_path));
  return cache::ParseCacheIndex(j, index_path.string());
}

// The episode artifact's files of one cached episode, from its manifest record.
StatusOr<ExportEpisode> FindEpisode(const Workspace& ws, const fs::path& cache_dir,
                                    const cache::CacheIndexEntry& entry) {
  GP_ASSIGN_OR_RETURN(std::optional<EpisodeRecord> rec,
                      LoadEpisodeRecord(ws.ManifestDir(), entry.episode_id));
  // The committed output of any stage whose path ends so.
  const auto find = [&](const std::string& suffix) -> fs::path {
    if (!rec) return {};
    for (const auto& [stage, record] : rec->stages) {
      for (const OutputRecord& out : record.outputs) {
        if (record.ok && out.path.ends_with(suffix)) return ws.output_dir / out.path;
      }
    }
    return {};
  };
  const fs::path doc = find("/" + entry.episode_id + "/episode.json");
  if (doc.empty()) {
    return Internal(entry.episode_id + ": cached, but no episode artifact is on record");
  }
  return ExportEpisode{.episode_id = entry.episode_id,
                       .episode_doc = doc,
                       .frames = doc.parent_path() / "frames.safetensors",
                       .cache_file = cache_dir / entry.path,
                       .poses = find("/" + entry.episode_id + "/poses.safetensors")};
}

}  // namespace

int ExportLeRobot(const std::string& workspace, const ExportArgs& a, Registry& registry) {
  if (a.format != "lerobot") return Fail(InvalidInput("export: unknown format " + a.format));
  auto ws = OpenWorkspace(workspace, registry);
  if (!ws.ok()) return Fail(ws.status());
  std::set<std::string> wanted;
  if (!a.episodes.empty()) {
    auto selected = SelectEpisodes(ws->episodes, a.episodes);
    if (!selected.ok()) return Fail(selected.status());
    for (const EpisodeRef& e : *selected) wanted.insert(e.id);
  }
  const auto t0 = std::chrono::steady_clock::now();
  MakeOptions opt;
  opt.targets = {"cache_index"};
  opt.keep_going = true;
  opt.jobs = a.jobs;
  opt.wait_for_lock = a.wait;
  opt.tty_progress = a.tty_progress;
  opt.out = &std::cerr;  // make's plan lines; stdout is the summary
  Engine engine(*ws, registry);
  auto made = engine.Make(opt);
  if (!made.ok()) return Fail(made.status());
  fs::path index_path;
  auto index = LoadCacheIndex(*ws, index_path);
  if (!index.ok()) return Fail(index.status());
  std::vector<ExportEpisode> episodes;
  for (const cache::CacheIndexEntry& entry : index->episodes) {
    if (!wanted.empty() && !wanted.contains(entry.episode_id)) continue;
    auto found = FindEpisode(*ws, index_path.parent_path(), entry);
    if (!found.ok()) return Fail(found.status());
    episodes.push_back(std::move(*found));
  }
  size_t failed = 0;
  for (const cache::CacheIndexFailure& f : index->failed) {
    if (!wanted.empty() && !wanted.contains(f.episode_id)) continue;
    ++failed;
    std::cerr << "export: left out " << f.episode_id << " (failed: " << f.error << ")\n";
  }
  if (!a.into.empty()) {
    if (failed > 0) {
      return Fail(InvalidInput("export: " + std::to_string(failed) +
                               " selected episodes failed to build; --into needs every episode "
                               "of the dataset"));
    }
    auto report = lerobot_export::AugmentLeRobotDataset(a.into, episodes);
    if (!report.ok()) return Fail(report.status());
    for (const std::string& line : report->episodes) std::cout << "  " << line << "\n";
    std::cout << "export: GIFT targets of " << episodes.size() << " episodes added to " << a.into
              << " (LeRobot v3.0)\n";
    return 0;
  }
  auto built = lerobot_export::BuildWorkspaceExport(episodes, {.videos = a.videos});
  if (!built.ok()) {
    if (built.status().message().find("one shape per feature") != std::string::npos) {
      std::cerr << "export: choose episodes of one kind with -e (e.g. -e 'libero/pick_place/*')\n";
    }
    return Fail(built.status());
  }
  for (const std::string& note : built->notes) std::cerr << "export: " << note << "\n";
  lerobot_export::LeRobotDataset& dataset = built->dataset;
  dataset.data_file_size_mb = a.data_file_size_mb;
  dataset.video_file_size_mb = a.video_file_size_mb;
  if (Status s = lerobot_export::WriteLeRobotDataset(dataset, a.out, {.replace = a.replace});
      !s.ok()) {
    return Fail(s);
  }
  int64_t frames = 0;
  for (const auto& e : dataset.episodes) frames += e.length;
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  char figures[96];
  std::snprintf(figures, sizeof(figures), "%zu failed to build, left out; %.2f s", failed, seconds);
  std::cout << "export: " << dataset.episodes.size() << " episodes, " << frames << " frames to "
            << a.out << " (LeRobot v3.0; " << figures << ")\n";
  return failed == 0 ? 0 : 1;
}

}  // namespace giftprep::cli

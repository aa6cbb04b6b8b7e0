#include "tests/support/test_stages.h"

#include <fnmatch.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "pipeline/fs.h"
#include "pipeline/hash.h"

namespace giftprep::testing {

namespace {

using nlohmann::json;

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

bool ShouldFail(const std::string& stage, const std::string& episode) {
  std::string spec = Env("GIFTPREP_TEST_FAIL");
  size_t start = 0;
  while (start < spec.size()) {
    size_t comma = spec.find(',', start);
    std::string item = spec.substr(start, comma == std::string::npos ? comma : comma - start);
    start = comma == std::string::npos ? spec.size() : comma + 1;
    const size_t colon = item.find(':');
    if (colon == std::string::npos) continue;
    if (item.substr(0, colon) == stage &&
        ::fnmatch(item.substr(colon + 1).c_str(), episode.c_str(), 0) == 0) {
      return true;
    }
  }
  return false;
}

int CodeVersion(const std::string& stage) {
  const std::string spec = Env("GIFTPREP_TEST_CODE_VERSION");
  const size_t colon = spec.find(':');
  if (colon != std::string::npos && spec.substr(0, colon) == stage)
    return std::stoi(spec.substr(colon + 1));
  return 1;
}

void MaybeSleep() {
  const std::string ms = Env("GIFTPREP_TEST_SLEEP_MS");
  if (!ms.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(std::stoi(ms)));
}

// GIFTPREP_TEST_FRAMES=N: the stage works through N "frames" (GIFTPREP_TEST_FRAME_MS each,
// default 1), reporting each to the engine as a long stage would. Changes no output.
void MaybeWorkThroughFrames(OutputSink& sink) {
  const std::string frames = Env("GIFTPREP_TEST_FRAMES");
  if (frames.empty()) return;
  const std::string ms = Env("GIFTPREP_TEST_FRAME_MS");
  const int n = std::stoi(frames);
  for (int i = 1; i <= n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(ms.empty() ? 1 : std::stoi(ms)));
    sink.ReportProgress(static_cast<uint64_t>(i), static_cast<uint64_t>(n), "frames");
  }
}

Status WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) return IoError(path.string() + ": write failed");
  return Status::Ok();
}

// A per-episode stage whose output `out.txt` is
//   "<name> v<code> <key>=<value>... in=<digest of its input>\n"
// where the input is the source file (root stage) or the upstream's out.txt.
class ChainStage : public Stage {
 public:
  ChainStage(std::string name, std::string upstream, std::vector<std::string> keys, json schema)
      : upstream_(std::move(upstream)) {
    info_.name = std::move(name);
    info_.code_version = CodeVersion(info_.name);
    info_.schema_version = "test/1";
    info_.config_keys = std::move(keys);
    if (!upstream_.empty()) info_.upstream = {upstream_};
    info_.reads_source = upstream_.empty();
    info_.options_schema = std::move(schema);
  }
  const StageInfo& Info() const override { return info_; }

  Status RunEpisode(EpisodeContext& ctx) override {
    MaybeSleep();
    MaybeWorkThroughFrames(ctx.sink);
    if (ShouldFail(info_.name, ctx.episode.id)) {
      // GIFTPREP_TEST_FAIL_TEXT: bytes quoted in the message, as a real stage quotes its data.
      return {StatusCode::kStageFailed,
              "injected failure for " + ctx.episode.id + Env("GIFTPREP_TEST_FAIL_TEXT")};
    }
    std::string input_digest;
    if (upstream_.empty()) {
      GP_ASSIGN_OR_RETURN(input_digest, HashFile(ctx.episode.source_path));
    } else {
      const auto in = ctx.upstream.at(upstream_).Find("out.txt");
      if (in.empty()) return NotFound("upstream " + upstream_ + " has no out.txt");
      GP_ASSIGN_OR_RETURN(input_digest, HashFile(in));
    }
    std::string line = info_.name + " v" + std::to_string(info_.code_version);
    for (const auto& k : info_.config_keys) line += " " + k + "=" + ctx.Option(k).dump();
    line += " in=" + input_digest + "\n";
    return WriteText(ctx.Output("out.txt"), line);
  }

 private:
  StageInfo info_;
  std::string upstream_;
};

// Dataset stage: `index.txt` lists "<episode> <digest of its upstream out.txt>" or a failure.
class SummaryStage : public Stage {
 public:
  explicit SummaryStage(std::string upstream) : upstream_(std::move(upstream)) {
    info_.name = "summary";
    info_.code_version = CodeVersion(info_.name);
    info_.schema_version = "test/1";
    info_.upstream = {upstream_};
    info_.scope = StageScope::kDataset;
  }
  const StageInfo& Info() const override { return info_; }
  // Incremental, as a dataset stage over many episodes should be: the line of an episode whose
  // inputs did not change since the last run is taken from that run's index.txt, and only the
  // others are read.
  Status RunDataset(DatasetContext& ctx) override {
    MaybeSleep();
    if (ShouldFail("summary", "dataset")) return {StatusCode::kStageFailed, "injected failure"};
    std::map<std::string, std::string> last_lines;
    if (const std::filesystem::path last = ctx.previous.Find("index.txt"); !last.empty()) {
      GP_ASSIGN_OR_RETURN(std::string last_text, ReadFile(last));
      std::istringstream lines(last_text);
      for (std::string line; std::getline(lines, line);) {
        last_lines[line.substr(0, line.find(' '))] = line + "\n";
      }
    }
    std::string text;
    std::vector<std::string> read;
    for (const auto& e : ctx.episodes) {
      if (auto it = last_lines.find(e.episode.id); !e.changed && it != last_lines.end()) {
        text += it->second;
        continue;
      }
      read.push_back(e.episode.id);
      if (!e.ok) {
        text += e.episode.id + " FAILED " + e.error + "\n";
        continue;
      }
      GP_ASSIGN_OR_RETURN(std::string d, HashFile(e.upstream.at(upstream_).Find("out.txt")));
      text += e.episode.id + " " + d + "\n";
    }
    SummaryEpisodesRead() = std::move(read);
    return WriteText(ctx.Output("index.txt"), text);
  }

 private:
  StageInfo info_;
  std::string upstream_;
};

class RenamedFilesAdapter : public SourceAdapter {
 public:
  explicit RenamedFilesAdapter(std::string kind)
      : kind_(std::move(kind)), files_(MakeFilesSourceAdapter()) {}
  std::string Kind() const override { return kind_; }
  json ExtraProperties() const override { return files_->ExtraProperties(); }
  StatusOr<std::vector<EpisodeRef>> List(const json& source, const std::filesystem::path& path,
                                         const std::string& field) const override {
    return files_->List(source, path, field);
  }

 private:
  std::string kind_;
  std::unique_ptr<SourceAdapter> files_;
};

class ProviderStage : public Stage {
 public:
  ProviderStage(std::string name, std::vector<std::string> source_kinds, bool provides_episode) {
    info_.name = std::move(name);
    info_.code_version = CodeVersion(info_.name);
    info_.schema_version = "test/1";
    info_.reads_source = true;
    info_.source_kinds = std::move(source_kinds);
    info_.provides_episode = provides_episode;
  }
  const StageInfo& Info() const override { return info_; }
  Status RunEpisode(EpisodeContext& ctx) override {
    GP_ASSIGN_OR_RETURN(std::string digest, HashFile(ctx.episode.source_path));
    return WriteText(ctx.Output("episode.json"), info_.name + " in=" + digest + "\n");
  }

 private:
  StageInfo info_;
};

class ArtifactReaderStage : public Stage {
 public:
  ArtifactReaderStage(std::string name, std::vector<std::string> upstream,
                      std::vector<std::string> source_kinds) {
    info_.name = std::move(name);
    info_.code_version = CodeVersion(info_.name);
    info_.schema_version = "test/1";
    info_.upstream = std::move(upstream);
    info_.source_kinds = std::move(source_kinds);
  }
  const StageInfo& Info() const override { return info_; }
  Status RunEpisode(EpisodeContext& ctx) override {
    const std::filesystem::path doc = RootArtifact(ctx.upstream).Find("episode.json");
    if (doc.empty()) return NotFound("no episode artifact for " + ctx.episode.id);
    GP_ASSIGN_OR_RETURN(std::string text, ReadFile(doc));
    return WriteText(ctx.Output("out.txt"), info_.name + " read " + text);
  }

 private:
  StageInfo info_;
};

class ArtifactIndexStage : public Stage {
 public:
  ArtifactIndexStage(std::string name, std::vector<std::string> upstream) {
    info_.name = std::move(name);
    info_.code_version = CodeVersion(info_.name);
    info_.schema_version = "test/1";
    info_.upstream = std::move(upstream);
    info_.scope = StageScope::kDataset;
  }
  const StageInfo& Info() const override { return info_; }
  Status RunDataset(DatasetContext& ctx) override {
    std::string text;
    for (const auto& e : ctx.episodes) {
      const std::filesystem::path doc = RootArtifact(e.upstream).Find("episode.json");
      if (doc.empty()) return NotFound("no episode artifact for " + e.episode.id);
      GP_ASSIGN_OR_RETURN(std::string artifact, ReadFile(doc));
      text += e.episode.id + " " + artifact;
    }
    return WriteText(ctx.Output("index.txt"), text);
  }

 private:
  StageInfo info_;
};

json IntSection(const std::string& key, int def) {
  return {{"type", "object"},
          {"additionalProperties", false},
          {"properties",
           {{key, {{"type", "integer"}, {"minimum", 0}, {"maximum", 100}, {"default", def}}}}}};
}

}  // namespace

std::unique_ptr<SourceAdapter> MakeRenamedFilesAdapter(std::string kind) {
  return std::make_unique<RenamedFilesAdapter>(std::move(kind));
}

std::unique_ptr<Stage> MakeProviderStage(std::string name, std::vector<std::string> source_kinds,
                                         bool provides_episode) {
  return std::make_unique<ProviderStage>(std::move(name), std::move(source_kinds),
                                         provides_episode);
}

std::unique_ptr<Stage> MakeArtifactReaderStage(std::string name, std::vector<std::string> upstream,
                                               std::vector<std::string> source_kinds) {
  return std::make_unique<ArtifactReaderStage>(std::move(name), std::move(upstream),
                                               std::move(source_kinds));
}

std::unique_ptr<Stage> MakeArtifactIndexStage(std::string name, std::vector<std::string> upstream) {
  return std::make_unique<ArtifactIndexStage>(std::move(name), std::move(upstream));
}

std::vector<std::string>& SummaryEpisodesRead() {
  static std::vector<std::string> read;
  return read;
}

Status RegisterTestStages(Registry& registry) {
  if (Env("GIFTPREP_TEST_LAYOUT") == "bench") {
    std::string prev;
    for (int i = 1; i <= 6; ++i) {
      const std::string name = "s" + std::to_string(i);
      GP_RETURN_IF_ERROR(registry.AddStage(std::make_unique<ChainStage>(
          name, prev, std::vector<std::string>{name + ".level"}, IntSection("level", 1))));
      prev = name;
    }
    return registry.AddStage(std::make_unique<SummaryStage>(prev));
  }
  GP_RETURN_IF_ERROR(registry.AddStage(std::make_unique<ChainStage>(
      "alpha", "", std::vector<std::string>{"alpha.factor"}, IntSection("factor", 3))));
  GP_RETURN_IF_ERROR(registry.AddStage(std::make_unique<ChainStage>(
      "beta", "alpha", std::vector<std::string>{"beta.offset"}, IntSection("offset", 0))));
  GP_RETURN_IF_ERROR(registry.AddStage(
      std::make_unique<ChainStage>("gamma", "beta", std::vector<std::string>{}, json())));
  return registry.AddStage(std::make_unique<SummaryStage>("gamma"));
}

}  // namespace giftprep::testing

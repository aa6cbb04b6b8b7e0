// The engine in-process over the test stages: failures, keep-going, blocked items, dataset
// stages over failed episodes, forcing, early cutoff, and stages limited to source kinds.
#include "pipeline/engine.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "pipeline/index.h"
#include "pipeline/manifest.h"
#include "tests/support/process.h"
#include "tests/support/test_stages.h"
#include "tests/support/toy_workspace.h"

namespace giftprep {
namespace {

namespace fs = std::filesystem;

class EngineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ::unsetenv("GIFTPREP_TEST_FAIL");
    ::unsetenv("GIFTPREP_TEST_CODE_VERSION");
    testing::MakeToyWorkspace(dir_.path(), 4, "make:\n  jobs: 2\n");
    Reload();
  }
  void TearDown() override {
    ::unsetenv("GIFTPREP_TEST_FAIL");
    ::unsetenv("GIFTPREP_TEST_FAIL_TEXT");
  }

  void Reload() {
    registry_ = std::make_unique<Registry>();
    ASSERT_TRUE(testing::RegisterTestStages(*registry_).ok());
    ASSERT_TRUE(registry_->Finalize().ok());
    auto ws = OpenWorkspace(dir_.path(), *registry_);
    ASSERT_TRUE(ws.ok()) << ws.status().message();
    ws_ = std::make_unique<Workspace>(std::move(*ws));
  }

  MakeSummary Make(MakeOptions opt = {}) {
    opt.out = &out_;
    opt.err = &err_;
    Engine engine(*ws_, *registry_);
    auto s = engine.Make(opt);
    EXPECT_TRUE(s.ok()) << s.status().message();
    return s.ok() ? *s : MakeSummary{};
  }

  std::map<std::string, ItemStatus> Status() {
    Engine engine(*ws_, *registry_);
    auto items = engine.Status({});
    EXPECT_TRUE(items.ok());
    std::map<std::string, ItemStatus> out;
    for (auto& it : *items) out[it.stage + " " + it.episode] = it;
    return out;
  }

  testing::TempDir dir_;
  std::unique_ptr<Registry> registry_;
  std::unique_ptr<Workspace> ws_;
  std::ostringstream out_, err_;
};

TEST_F(EngineTest, FirstBuildThenNothing) {
  MakeSummary s = Make();
  EXPECT_EQ(s.built, 4u * 3 + 1);
  EXPECT_EQ(s.failed, 0u);
  s = Make();
  EXPECT_EQ(s.built, 0u);
  EXPECT_EQ(s.up_to_date, 13u);
  for (const auto& [key, item] : Status()) EXPECT_EQ(item.state, ItemState::kFresh) << key;
}

TEST_F(EngineTest, FailureStopsWithoutKeepGoingAndIsRecorded) {
  ::setenv("GIFTPREP_TEST_FAIL", "beta:demos/ep_01", 1);
  MakeOptions opt;
  opt.jobs = 1;
  MakeSummary s = Make(opt);
  EXPECT_EQ(s.failed, 1u);
  EXPECT_EQ(s.built, 4u);  // ep_00's chain, ep_01's alpha; then it stops
  EXPECT_NE(err_.str().find("FAILED beta demos/ep_01: injected failure"), std::string::npos);
  auto st = Status();
  EXPECT_EQ(st["beta demos/ep_01"].state, ItemState::kFailed);
  EXPECT_EQ(st["gamma demos/ep_01"].state, ItemState::kBlocked);
  EXPECT_EQ(st["alpha demos/ep_03"].state, ItemState::kNeverBuilt);
}

TEST_F(EngineTest, KeepGoingBuildsTheRestAndDatasetSeesTheFailure) {
  ::setenv("GIFTPREP_TEST_FAIL", "alpha:demos/ep_02", 1);
  MakeOptions opt;
  opt.keep_going = true;
  MakeSummary s = Make(opt);
  EXPECT_EQ(s.failed, 1u);
  EXPECT_EQ(s.blocked, 2u);  // beta, gamma of ep_02
  EXPECT_EQ(s.built, 3u * 3 + 1);
  const std::string index = testing::ReadText(ws_->output_dir / "summary" / "index.txt");
  EXPECT_NE(index.find("demos/ep_02 FAILED alpha: injected failure"), std::string::npos) << index;
  EXPECT_NE(index.find("demos/ep_03 "), std::string::npos);
  s = Make(opt);  // the same failure again: the recorded failure keeps the summary fresh
  EXPECT_EQ(s.failed, 1u);
  EXPECT_EQ(s.built, 0u);

  // Fixed: the failed chain reruns, the summary is patched, nothing else runs.
  ::unsetenv("GIFTPREP_TEST_FAIL");
  s = Make(opt);
  EXPECT_EQ(s.failed, 0u);
  EXPECT_EQ(s.built, 3u + 1);
  EXPECT_EQ(testing::ReadText(ws_->output_dir / "summary" / "index.txt").find("FAILED"),
            std::string::npos);
}

// A files source lists the regular files of its folder, and files linked into it (a dataset is
// often linked into a workspace); a linked folder, a hidden file and a name the pattern does not
// match are not episodes.
TEST_F(EngineTest, AFilesSourceListsLinkedFilesButNotFoldersOrHiddenFiles) {
  const fs::path data = dir_.path() / "data";
  fs::create_symlink(data / "ep_00.txt", data / "linked.txt");
  fs::create_directory(dir_.path() / "elsewhere");
  fs::create_directory_symlink(dir_.path() / "elsewhere", data / "folder.txt");
  testing::WriteText(data / ".hidden.txt", "not an episode\n");
  fs::create_symlink(data / "missing.txt", data / "dangling.txt");
  Reload();
  std::vector<std::string> ids;
  for (const EpisodeRef& e : ws_->episodes) ids.push_back(e.id);
  EXPECT_EQ(ids, (std::vector<std::string>{"demos/ep_00", "demos/ep_01", "demos/ep_02",
                                           "demos/ep_03", "demos/linked"}));
  EXPECT_EQ(ws_->episodes.back().source_path, data / "linked.txt");
  EXPECT_EQ(ws_->episodes.back().source_name(), "demos");
  EXPECT_EQ(ws_->episodes.back().source_kind(), "files");
}

// A dataset stage learns which episodes changed since its last successful run, so it need read
// only those; a change of its code (or configuration) or a failed last run makes them all changed.
TEST_F(EngineTest, ADatasetStageRereadsOnlyTheEpisodesThatChanged) {
  using testing::SummaryEpisodesRead;
  Make();
  const std::vector<std::string> all = {"demos/ep_00", "demos/ep_01", "demos/ep_02", "demos/ep_03"};
  EXPECT_EQ(SummaryEpisodesRead(), all) << "first run: every episode is new";
  const std::string first_index = testing::ReadText(ws_->output_dir / "summary" / "index.txt");

  testing::WriteText(dir_.path() / "data" / "ep_02.txt", "toy episode 2, edited\n");
  EXPECT_EQ(Make().built, 3u + 1);
  EXPECT_EQ(SummaryEpisodesRead(), std::vector<std::string>{"demos/ep_02"});
  testing::WriteText(dir_.path() / "data" / "ep_02.txt", "toy episode 2\n");
  EXPECT_EQ(Make().built, 3u + 1);
  EXPECT_EQ(SummaryEpisodesRead(), std::vector<std::string>{"demos/ep_02"});
  EXPECT_EQ(testing::ReadText(ws_->output_dir / "summary" / "index.txt"), first_index)
      << "reused lines and reread ones make what a full run makes";

  ::setenv("GIFTPREP_TEST_CODE_VERSION", "summary:7", 1);
  Reload();
  EXPECT_EQ(Make().built, 1u);
  EXPECT_EQ(SummaryEpisodesRead(), all) << "new code: nothing of the last run is reused";
  ::unsetenv("GIFTPREP_TEST_CODE_VERSION");

  ::setenv("GIFTPREP_TEST_FAIL", "summary:dataset", 1);
  Reload();
  EXPECT_EQ(Make().failed, 1u);
  ::unsetenv("GIFTPREP_TEST_FAIL");
  EXPECT_EQ(Make().built, 1u);
  EXPECT_EQ(SummaryEpisodesRead(), all) << "after a failed run: nothing is reused";
  EXPECT_EQ(testing::ReadText(ws_->output_dir / "summary" / "index.txt"), first_index);
}

// An error message quoting bytes that are not UTF-8 (a corrupt file's name or content) is recorded
// with U+FFFD in their place; it once aborted the engine while writing the failure record, so that
// every rerun of make -k died and the dataset stages were never built.
TEST_F(EngineTest, AFailureMessageThatIsNotUtf8IsRecordedAndTheRestBuilds) {
  ::setenv("GIFTPREP_TEST_FAIL", "alpha:demos/ep_02", 1);
  ::setenv("GIFTPREP_TEST_FAIL_TEXT", ": bad bytes \xff\xfe\xc3(", 1);
  MakeOptions opt;
  opt.keep_going = true;
  for (int run = 0; run < 2; ++run) {
    SCOPED_TRACE(run);
    MakeSummary s = Make(opt);
    EXPECT_EQ(s.failed, 1u);
    EXPECT_EQ(s.built, run == 0 ? 3u * 3 + 1 : 0u);
  }
  const std::string index = testing::ReadText(ws_->output_dir / "summary" / "index.txt");
  EXPECT_NE(index.find("demos/ep_02 FAILED alpha: injected failure for demos/ep_02: bad bytes"),
            std::string::npos)
      << index;
  EXPECT_EQ(Status()["alpha demos/ep_02"].state, ItemState::kFailed);
  // The record is valid JSON (UTF-8) with the bad bytes replaced.
  const std::string record =
      testing::ReadText(ws_->state_dir / "manifest" / "demos" / "ep_02.json");
  const nlohmann::json parsed = nlohmann::json::parse(record, nullptr, false);
  ASSERT_FALSE(parsed.is_discarded()) << record;
  EXPECT_NE(record.find("bad bytes \xef\xbf\xbd\xef\xbf\xbd"), std::string::npos) << record;
}

TEST_F(EngineTest, ForcedStageWithSameOutputCutsOffDownstream) {
  Make();
  MakeOptions opt;
  opt.force_stages = {"alpha"};
  opt.episode_patterns = {"demos/ep_01"};
  MakeSummary s = Make(opt);
  EXPECT_EQ(s.built, 1u);       // alpha again; its output is identical,
  EXPECT_EQ(s.up_to_date, 3u);  // so beta, gamma and summary stay fresh
}

TEST_F(EngineTest, TargetsLimitTheClosure) {
  MakeOptions opt;
  opt.targets = {"beta"};
  MakeSummary s = Make(opt);
  EXPECT_EQ(s.built, 8u);
  auto st = Status();
  EXPECT_EQ(st["gamma demos/ep_00"].state, ItemState::kNeverBuilt);
  EXPECT_EQ(st["summary "].state, ItemState::kWaiting);
}

TEST_F(EngineTest, UnknownTargetAndForceAreBadInput) {
  Engine engine(*ws_, *registry_);
  MakeOptions opt;
  opt.targets = {"betta"};
  auto s = engine.Make(opt);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kInvalidInput);
  EXPECT_NE(s.status().message().find("did you mean 'beta'"), std::string::npos);
  opt.targets = {"alpha"};
  opt.force_stages = {"gamma"};
  EXPECT_FALSE(engine.Make(opt).ok());
}

TEST_F(EngineTest, DryRunChangesNothing) {
  MakeOptions opt;
  opt.dry_run = true;
  MakeSummary s = Make(opt);
  // Twelve episode items and the dataset stage that summarises them: all run in this make.
  EXPECT_EQ(s.would_run, 13u);
  EXPECT_EQ(s.built, 0u);
  EXPECT_FALSE(fs::exists(ws_->state_dir));
  EXPECT_NE(out_.str().find("would run alpha demos/ep_00: never built"), std::string::npos)
      << out_.str();
  EXPECT_NE(out_.str().find("would run beta demos/ep_00: upstream alpha will rebuild"),
            std::string::npos);
}

TEST_F(EngineTest, StageOutputsAreCommittedUnderStageAndEpisode) {
  Make();
  const fs::path out = ws_->output_dir / "alpha" / "demos" / "ep_00" / "out.txt";
  ASSERT_TRUE(fs::exists(out));
  EXPECT_TRUE(testing::ReadText(out).starts_with("alpha v1 alpha.factor=3 in="));
  for (const auto& e : fs::recursive_directory_iterator(ws_->StagingDir())) {
    EXPECT_FALSE(e.is_regular_file()) << "left in staging: " << e.path();
  }
}

// A stage reporting frames through its sink shows on the plain progress lines, which come every
// progress_interval_s while it works; the run ends with the slowest stage.
TEST_F(EngineTest, ProgressShowsFramesOfLongStagesAndNamesTheSlowestStage) {
  testing::SetToyConfig(dir_.path(), "make:\n  jobs: 1\n  progress_interval_s: 0.02\n");
  Reload();
  ::setenv("GIFTPREP_TEST_FRAMES", "30", 1);
  ::setenv("GIFTPREP_TEST_FRAME_MS", "3", 1);
  MakeOptions opt;
  opt.episode_patterns = {"demos/ep_00"};
  MakeSummary s = Make(opt);
  ::unsetenv("GIFTPREP_TEST_FRAMES");
  ::unsetenv("GIFTPREP_TEST_FRAME_MS");
  EXPECT_EQ(s.built, 3u);
  const std::string err = err_.str();
  EXPECT_NE(err.find("progress: 0/1 episodes"), std::string::npos) << err;
  EXPECT_NE(err.find("; alpha demos/ep_00 "), std::string::npos) << err;
  EXPECT_NE(err.find("/30 frames "), std::string::npos) << err;
  EXPECT_NE(err.find("frames/s"), std::string::npos) << err;
  EXPECT_NE(err.find("progress: done, 1/1 episodes in "), std::string::npos) << err;
  EXPECT_NE(err.find("; slowest stage: "), std::string::npos) << err;
  EXPECT_NE(err.find(" over 1 items)\n"), std::string::npos) << err;
}

// The workspace index speeds up the no-op; the records stay the truth.
class EngineIndexTest : public EngineTest {
 protected:
  size_t IndexSize() const { return IndexReader::Load(ws_->IndexPath()).size(); }
  fs::path RecordPath(const std::string& episode) const {
    return EpisodeRecordPath(ws_->ManifestDir(), episode);
  }
};

TEST_F(EngineIndexTest, TheFirstMakeWritesTheIndexAndANoOpLeavesItAlone) {
  Make();
  ASSERT_EQ(IndexSize(), 4u);
  const FileStat written = StatFile(ws_->IndexPath());
  MakeSummary s = Make();
  EXPECT_EQ(s.built, 0u);
  EXPECT_EQ(s.up_to_date, 13u);
  EXPECT_TRUE(StatFile(ws_->IndexPath()).SameIdentity(written)) << "a no-op rewrote the index";
}

TEST_F(EngineIndexTest, ARecordChangedBehindTheIndexIsJudgedFromTheRecord) {
  Make();
  // Edit the record by hand: alpha of ep_01 now claims another config. The index still says
  // fresh, but its entry no longer matches the record file, so the record decides.
  nlohmann::json rec = nlohmann::json::parse(testing::ReadText(RecordPath("demos/ep_01")));
  rec["stages"]["alpha"]["parts"]["config"]["alpha.factor"] = "99";
  testing::WriteText(RecordPath("demos/ep_01"), rec.dump());
  auto st = Status();
  EXPECT_EQ(st["alpha demos/ep_01"].state, ItemState::kStale);
  ASSERT_FALSE(st["alpha demos/ep_01"].reasons.empty());
  EXPECT_EQ(st["alpha demos/ep_01"].reasons[0], "config alpha.factor 99→3");
  EXPECT_EQ(st["alpha demos/ep_00"].state, ItemState::kFresh);
  MakeSummary s = Make();
  EXPECT_EQ(s.built, 1u);  // alpha reruns to the same output: beta, gamma and summary are cut off
  EXPECT_EQ(Make().built, 0u);
}

TEST_F(EngineIndexTest, AnOutputChangedBehindTheIndexIsStale) {
  Make();
  testing::WriteText(ws_->output_dir / "beta" / "demos" / "ep_02" / "out.txt", "tampered\n");
  auto st = Status();
  EXPECT_EQ(st["beta demos/ep_02"].state, ItemState::kStale);
  EXPECT_EQ(st["gamma demos/ep_02"].state, ItemState::kStale);  // until beta is rebuilt
  EXPECT_EQ(st["gamma demos/ep_01"].state, ItemState::kFresh);
  EXPECT_EQ(Make().built, 1u);  // beta rebuilt to the same bytes; gamma and summary cut off
}

TEST_F(EngineIndexTest, ACorruptTruncatedOrForeignIndexIsRebuilt) {
  Make();
  const std::string good = testing::ReadText(ws_->IndexPath());
  for (const std::string& bad : {std::string("garbage"), good.substr(0, good.size() / 2),
                                 std::string(), good.substr(0, 60) + std::string(500, '\0')}) {
    testing::WriteText(ws_->IndexPath(), bad);
    for (const auto& [key, item] : Status()) EXPECT_EQ(item.state, ItemState::kFresh) << key;
    MakeSummary s = Make();
    EXPECT_EQ(s.built, 0u);
    EXPECT_EQ(s.up_to_date, 13u);
    EXPECT_EQ(IndexSize(), 4u) << "not rebuilt";
  }
}

TEST_F(EngineIndexTest, AnIndexFromAnEarlierStateIsNotTrusted) {
  Make();
  const std::string before = testing::ReadText(ws_->IndexPath());
  testing::SetToyConfig(dir_.path(), "make:\n  jobs: 2\nalpha:\n  factor: 4\n");
  Reload();
  EXPECT_EQ(Make().built, 4u * 3 + 1);
  // As if a crash had left the old index behind.
  testing::WriteText(ws_->IndexPath(), before);
  for (const auto& [key, item] : Status()) EXPECT_EQ(item.state, ItemState::kFresh) << key;
  // Back to the old config: the old index's fingerprints match again, but its records are gone.
  testing::SetToyConfig(dir_.path(), "make:\n  jobs: 2\n");
  Reload();
  testing::WriteText(ws_->IndexPath(), before);
  auto st = Status();
  EXPECT_EQ(st["alpha demos/ep_00"].state, ItemState::kStale);
  EXPECT_EQ(Make().built, 4u * 3 + 1);
}

TEST_F(EngineIndexTest, AMissingRecordIsNeverBuiltWhateverTheIndexSays) {
  Make();
  fs::remove(RecordPath("demos/ep_03"));
  auto st = Status();
  EXPECT_EQ(st["alpha demos/ep_03"].state, ItemState::kNeverBuilt);
  EXPECT_EQ(st["summary "].state, ItemState::kWaiting);
  EXPECT_EQ(Make().built, 3u);  // the same outputs again: the summary stays fresh
}

// Records are written per batch of episodes; whatever the batch size, the results are the same.
TEST_F(EngineIndexTest, BatchSizeChangesNoOutputOrRecord) {
  Make();
  const auto reference = testing::TreeDigests(ws_->output_dir);
  for (const char* batch : {"1", "3", "1000"}) {
    testing::SetToyConfig(dir_.path(), std::string("make:\n  jobs: 2\n  commit_batch: ") + batch +
                                           "\nalpha:\n  factor: 5\n");
    Reload();
    EXPECT_EQ(Make().built, 4u * 3 + 1) << batch;
    testing::SetToyConfig(dir_.path(),
                          std::string("make:\n  jobs: 2\n  commit_batch: ") + batch + "\n");
    Reload();
    EXPECT_EQ(Make().built, 4u * 3 + 1) << batch;
    EXPECT_EQ(testing::TreeDigests(ws_->output_dir), reference) << batch;
    for (int i = 0; i < 4; ++i) {
      auto rec = LoadEpisodeRecord(ws_->ManifestDir(), "demos/ep_0" + std::to_string(i));
      ASSERT_TRUE(rec.ok() && rec->has_value());
      EXPECT_EQ((*rec)->stages.size(), 3u);
    }
  }
}

// Two source kinds over small text files: `files` (demos/ep_00, demos/ep_01) and `notes`
// (notes/ep_00, notes/ep_01), each with its own provider of the episode artifact.
class SourceKindTest : public ::testing::Test {
 protected:
  void SetUp() override {
    for (int i = 0; i < 2; ++i) {
      const std::string name = "ep_0" + std::to_string(i) + ".txt";
      testing::WriteText(dir_.path() / "data" / name, "file " + std::to_string(i) + "\n");
      testing::WriteText(dir_.path() / "notes" / name, "note " + std::to_string(i) + "\n");
    }
    testing::WriteText(dir_.path() / "giftprep.yaml",
                       "version: 1\n"
                       "sources:\n"
                       "  - {name: demos, kind: files, path: data, pattern: '*.txt'}\n"
                       "  - {name: notes, kind: notes, path: notes, pattern: '*.txt'}\n"
                       "make:\n  jobs: 2\n");
  }

  // from_files (kind files) and from_notes (kind notes) provide the artifact; `copy` (every kind)
  // writes an episode.json too but has no role. `reader` reads the artifact for `reader_kinds`
  // (empty: every kind), and the dataset stage `index` lists each episode's.
  void Open(std::vector<std::string> reader_kinds = {}) {
    registry_ = std::make_unique<Registry>();
    registry_->AddSourceAdapter(testing::MakeRenamedFilesAdapter("notes"));
    ASSERT_TRUE(registry_->AddStage(testing::MakeProviderStage("from_files", {"files"})).ok());
    ASSERT_TRUE(registry_->AddStage(testing::MakeProviderStage("from_notes", {"notes"})).ok());
    ASSERT_TRUE(registry_->AddStage(testing::MakeProviderStage("copy", {}, false)).ok());
    const std::vector<std::string> upstream = {"copy", "from_files", "from_notes"};
    ASSERT_TRUE(registry_
                    ->AddStage(testing::MakeArtifactReaderStage("reader", upstream,
                                                                std::move(reader_kinds)))
                    .ok());
    ASSERT_TRUE(registry_->AddStage(testing::MakeArtifactIndexStage("index", upstream)).ok());
    const giftprep::Status finalized = registry_->Finalize();
    ASSERT_TRUE(finalized.ok()) << finalized.message();
    auto ws = OpenWorkspace(dir_.path(), *registry_);
    ASSERT_TRUE(ws.ok()) << ws.status().message();
    ws_ = std::make_unique<Workspace>(std::move(*ws));
  }

  MakeSummary Make(MakeOptions opt = {}) {
    opt.out = &out_;
    opt.err = &err_;
    auto s = Engine(*ws_, *registry_).Make(opt);
    EXPECT_TRUE(s.ok()) << s.status().message();
    EXPECT_EQ(err_.str().find("FAILED"), std::string::npos) << err_.str();
    return s.ok() ? *s : MakeSummary{};
  }

  std::set<std::string> StatusKeys() {
    auto items = Engine(*ws_, *registry_).Status({});
    EXPECT_TRUE(items.ok());
    std::set<std::string> keys;
    for (const auto& it : items.ok() ? *items : std::vector<ItemStatus>{})
      keys.insert(it.stage + " " + it.episode);
    return keys;
  }

  std::set<std::string> RecordedStages(const std::string& episode) {
    auto rec = LoadEpisodeRecord(ws_->ManifestDir(), episode);
    EXPECT_TRUE(rec.ok() && rec->has_value()) << episode;
    std::set<std::string> stages;
    if (rec.ok() && rec->has_value()) {
      for (const auto& [stage, r] : (*rec)->stages) stages.insert(stage);
    }
    return stages;
  }

  testing::TempDir dir_;
  std::unique_ptr<Registry> registry_;
  std::unique_ptr<Workspace> ws_;
  std::ostringstream out_, err_;
};

TEST_F(SourceKindTest, AStageIsNotRunListedOrCountedForAnotherSourceKind) {
  Open();
  MakeOptions dry;
  dry.dry_run = true;
  MakeSummary s = Make(dry);
  // from_files and from_notes twice each, copy and reader four times, and the dataset stage.
  EXPECT_EQ(s.would_run, 2u + 2u + 4u + 4u + 1u);
  EXPECT_NE(out_.str().find("would run from_notes notes/ep_00"), std::string::npos) << out_.str();
  EXPECT_EQ(out_.str().find("from_notes demos/"), std::string::npos) << out_.str();
  EXPECT_EQ(out_.str().find("from_files notes/"), std::string::npos) << out_.str();

  s = Make();
  EXPECT_EQ(s.built, 2u + 2u + 4u + 4u + 1u);
  const fs::path out = ws_->output_dir;
  EXPECT_TRUE(fs::exists(out / "from_files" / "demos" / "ep_00" / "episode.json"));
  EXPECT_TRUE(fs::exists(out / "from_notes" / "notes" / "ep_00" / "episode.json"));
  EXPECT_FALSE(fs::exists(out / "from_files" / "notes"));
  EXPECT_FALSE(fs::exists(out / "from_notes" / "demos"));
  EXPECT_EQ(RecordedStages("demos/ep_00"), (std::set<std::string>{"copy", "from_files", "reader"}));
  EXPECT_EQ(RecordedStages("notes/ep_01"), (std::set<std::string>{"copy", "from_notes", "reader"}));

  const std::set<std::string> keys = StatusKeys();
  EXPECT_EQ(keys.size(), 2u + 2u + 4u + 4u + 1u);
  EXPECT_TRUE(keys.contains("from_files demos/ep_00"));
  EXPECT_TRUE(keys.contains("from_notes notes/ep_00"));
  EXPECT_FALSE(keys.contains("from_notes demos/ep_00"));
  EXPECT_FALSE(keys.contains("from_files notes/ep_00"));

  s = Make();
  EXPECT_EQ(s.built, 0u);
  EXPECT_EQ(s.up_to_date, 2u + 2u + 4u + 4u + 1u);
  // The run log counts each provider's own episodes only.
  std::istringstream log(testing::ReadText(s.run_log));
  std::map<std::string, int> up_to_date;
  for (std::string line; std::getline(log, line);) {
    const nlohmann::json entry = nlohmann::json::parse(line);
    if (entry.value("decision", "") == "up_to_date") up_to_date[entry["stage"]] = entry["count"];
  }
  EXPECT_EQ(up_to_date,
            (std::map<std::string, int>{
                {"copy", 4}, {"from_files", 2}, {"from_notes", 2}, {"index", 1}, {"reader", 4}}));
}

TEST_F(SourceKindTest, DownstreamStagesReadTheArtifactOfTheProviderForTheEpisodesKind) {
  Open();
  Make();
  const fs::path out = ws_->output_dir;
  EXPECT_TRUE(testing::ReadText(out / "reader" / "demos" / "ep_01" / "out.txt")
                  .starts_with("reader read from_files in="));
  EXPECT_TRUE(testing::ReadText(out / "reader" / "notes" / "ep_01" / "out.txt")
                  .starts_with("reader read from_notes in="));
  const std::string index = testing::ReadText(out / "index" / "index.txt");
  EXPECT_NE(index.find("demos/ep_00 from_files in="), std::string::npos) << index;
  EXPECT_NE(index.find("notes/ep_00 from_notes in="), std::string::npos) << index;
}

// A record written while a stage was still for every kind: its entry, and the outputs it lists,
// go once the stage is no longer for that episode's kind.
TEST_F(SourceKindTest, AStageNoLongerForAKindLosesItsRecordAndOutputsThere) {
  Open();
  Make();
  const fs::path stale = ws_->output_dir / "reader" / "demos" / "ep_00" / "out.txt";
  ASSERT_TRUE(fs::exists(stale));
  Open({"notes"});
  MakeSummary s = Make();
  EXPECT_EQ(s.built, 0u);
  EXPECT_EQ(s.up_to_date, 2u + 2u + 4u + 2u + 1u);
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(ws_->output_dir / "reader" / "notes" / "ep_00" / "out.txt"));
  EXPECT_EQ(RecordedStages("demos/ep_00"), (std::set<std::string>{"copy", "from_files"}));
  EXPECT_FALSE(StatusKeys().contains("reader demos/ep_00"));
}

TEST(SourceKindRegistryTest, FinalizeRejectsAReaderWithNoProviderForAKind) {
  Registry registry;
  registry.AddSourceAdapter(testing::MakeRenamedFilesAdapter("notes"));
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_files", {"files"})).ok());
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_notes", {"notes"})).ok());
  ASSERT_TRUE(registry.AddStage(testing::MakeArtifactReaderStage("reader", {"from_files"})).ok());
  const giftprep::Status s = registry.Finalize();
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.message(),
            "stage 'reader' reads the episode artifact, but none of its upstream stages provides "
            "it for source kind 'notes' (providers of that kind: 'from_notes')");
}

TEST(SourceKindRegistryTest, FinalizeRejectsAReaderWithTwoProvidersForAKind) {
  Registry registry;
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_files", {"files"})).ok());
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_any", {})).ok());
  ASSERT_TRUE(
      registry.AddStage(testing::MakeArtifactReaderStage("reader", {"from_files", "from_any"}))
          .ok());
  const giftprep::Status s = registry.Finalize();
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.message(),
            "stage 'reader' lists 'from_files', 'from_any' upstream, which all provide the episode "
            "artifact for source kind 'files'; it must list one");
}

TEST(SourceKindRegistryTest, FinalizeRejectsASourceKindNoAdapterLists) {
  Registry registry;
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_sim", {"sim"})).ok());
  const giftprep::Status s = registry.Finalize();
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.message(),
            "stage 'from_sim' is for source kind 'sim', which no source adapter lists (kinds: "
            "'files')");
}

// A reader for one kind needs a provider of that kind only.
TEST(SourceKindRegistryTest, FinalizeAcceptsAReaderOfOneKindWithThatKindsProvider) {
  Registry registry;
  registry.AddSourceAdapter(testing::MakeRenamedFilesAdapter("notes"));
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_files", {"files"})).ok());
  ASSERT_TRUE(registry.AddStage(testing::MakeProviderStage("from_notes", {"notes"})).ok());
  ASSERT_TRUE(
      registry.AddStage(testing::MakeArtifactReaderStage("reader", {"from_notes"}, {"notes"}))
          .ok());
  const giftprep::Status s = registry.Finalize();
  EXPECT_TRUE(s.ok()) << s.message();
}

}  // namespace
}  // namespace giftprep

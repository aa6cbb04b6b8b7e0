// The engine in-process over the test stages: failures, keep-going, blocked items, dataset
// stages over failed episodes, forcing, and early cutoff.
#include "pipeline/engine.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <sstream>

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
  EXPECT_EQ(s.would_run, 12u);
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

}  // namespace
}  // namespace giftprep

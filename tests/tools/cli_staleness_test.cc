// Staleness through the real CLI: exactly what changed reruns, and `status --explain` says why.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>

#include "tests/support/process.h"
#include "tests/support/toy_workspace.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kEpisodes = 6;

class StalenessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    MakeToyWorkspace(ws_.path(), kEpisodes);
    ASSERT_EQ(Make().size(), kEpisodes * 3u + 1);
  }

  CommandResult Cli(const std::vector<std::string>& args,
                    const std::map<std::string, std::string>& env = {}) {
    return RunTestCli(ws_.path(), args, env);
  }

  // Runs `make ARGS` and returns the (stage, episode) items it ran, read from its run log.
  std::set<std::string> Make(std::vector<std::string> args = {},
                             std::map<std::string, std::string> env = {}) {
    args.insert(args.begin(), "make");
    CommandResult r = Cli(args, env);
    EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
    std::smatch m;
    static const std::regex kLog(R"(log (\S+\.jsonl))");
    if (!std::regex_search(r.out, m, kLog)) {
      ADD_FAILURE() << "no run log in: " << r.out;
      return {};
    }
    std::set<std::string> ran;
    std::istringstream lines(ReadText(ws_.path() / m[1].str()));
    for (std::string line; std::getline(lines, line);) {
      const json j = json::parse(line);
      if (j.value("decision", "") == "run")
        ran.insert(j["stage"].get<std::string>() + " " + j.value("episode", ""));
    }
    return ran;
  }

  std::string Explain(std::map<std::string, std::string> env = {}) {
    CommandResult r = Cli({"status", "--explain"}, env);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return r.out;
  }

  static std::set<std::string> Chain(const std::vector<std::string>& stages,
                                     const std::string& episode) {
    std::set<std::string> out;
    for (const auto& s : stages) out.insert(s + " " + episode);
    return out;
  }

  TempDir ws_;
};

TEST_F(StalenessTest, NoChangeRunsNothing) {
  EXPECT_TRUE(Make().empty());
  CommandResult r = Cli({"make"});
  EXPECT_NE(r.out.find("make: 0 built, 19 up to date, 0 failed"), std::string::npos) << r.out;
}

TEST_F(StalenessTest, TouchedSourceWithSameBytesRunsNothing) {
  const fs::path src = ws_.path() / "data" / "ep_02.txt";
  fs::last_write_time(src, fs::last_write_time(src) + std::chrono::seconds(5));
  EXPECT_TRUE(Make().empty());
  // The same bytes written anew (new inode and mtime) still run nothing.
  const std::string bytes = ReadText(src);
  fs::remove(src);
  WriteText(src, bytes);
  EXPECT_TRUE(Make().empty());
}

TEST_F(StalenessTest, ChangedSourceBytesRerunThatEpisodesChain) {
  WriteText(ws_.path() / "data" / "ep_02.txt", "corrected episode\n");
  EXPECT_NE(Explain().find("stale  alpha demos/ep_02: source changed"), std::string::npos);
  std::set<std::string> expected = Chain({"alpha", "beta", "gamma"}, "demos/ep_02");
  expected.insert("summary ");
  EXPECT_EQ(Make(), expected);
}

TEST_F(StalenessTest, ConfigKeyRerunsItsStageAndDownstreamForEveryEpisode) {
  SetToyConfig(ws_.path(), "beta:\n  offset: 2\n");
  const std::string explain = Explain();
  EXPECT_NE(explain.find("stale  beta demos/ep_00: config beta.offset 0→2"), std::string::npos)
      << explain;
  EXPECT_EQ(explain.find("alpha demos"), std::string::npos) << explain;
  // Grouped: one cause, with the stages waiting on it counted under it.
  EXPECT_NE(explain.find("  config beta.offset 0→2: 6 episodes, 2 stages each (beta, gamma); "
                         "dataset stage summary\n"),
            std::string::npos)
      << explain;
  EXPECT_EQ(explain.find("  upstream"), std::string::npos) << explain;
  std::set<std::string> expected = {"summary "};
  for (int i = 0; i < kEpisodes; ++i) {
    const auto c = Chain({"beta", "gamma"}, "demos/ep_0" + std::to_string(i));
    expected.insert(c.begin(), c.end());
  }
  EXPECT_EQ(Make(), expected);
}

// make -n counts what the make would run: the dataset stage too when every episode it waits for
// builds in the same make, and not when some of them are outside the chosen episodes.
TEST_F(StalenessTest, DryRunCountsWhatTheMakeRuns) {
  SetToyConfig(ws_.path(), "beta:\n  offset: 2\n");
  CommandResult dry = Cli({"make", "-n"});
  EXPECT_EQ(dry.exit_code, 0) << dry.err;
  EXPECT_NE(dry.out.find("would run summary: 6 episode(s) rebuild first (e.g. demos/ep_00)"),
            std::string::npos)
      << dry.out;
  EXPECT_NE(dry.out.find("make: 13 would run, 6 up to date, 0 blocked (dry run"), std::string::npos)
      << dry.out;
  CommandResult one = Cli({"make", "-n", "-e", "demos/ep_03"});
  EXPECT_NE(one.out.find("waiting   summary: 6 episode(s) not up to date (e.g. demos/ep_00), 1 of "
                         "them built by this make"),
            std::string::npos)
      << one.out;
  EXPECT_NE(one.out.find("make: 2 would run, 1 up to date, 0 blocked, 1 waiting"),
            std::string::npos)
      << one.out;
  EXPECT_EQ(Make().size(), 13u);  // what the dry run counted
}

TEST_F(StalenessTest, WritingADefaultExplicitlyRunsNothing) {
  SetToyConfig(ws_.path(), "alpha:\n  factor: 3\nbeta: {}\n");
  EXPECT_TRUE(Make().empty());
}

TEST_F(StalenessTest, BumpedCodeVersionRerunsThatStage) {
  const std::map<std::string, std::string> env = {{"GIFTPREP_TEST_CODE_VERSION", "gamma:2"}};
  EXPECT_NE(Explain(env).find("stale  gamma demos/ep_03: code version 1→2"), std::string::npos);
  std::set<std::string> expected = {"summary "};  // gamma's output text names its version
  for (int i = 0; i < kEpisodes; ++i) expected.insert("gamma demos/ep_0" + std::to_string(i));
  EXPECT_EQ(Make({}, env), expected);
  EXPECT_TRUE(Make({}, env).empty());
}

TEST_F(StalenessTest, DeletedOrModifiedOutputReruns) {
  fs::remove(ws_.path() / "out" / "beta" / "demos" / "ep_01" / "out.txt");
  WriteText(ws_.path() / "out" / "gamma" / "demos" / "ep_04" / "out.txt", "tampered\n");
  const std::string explain = Explain();
  EXPECT_NE(explain.find("stale  beta demos/ep_01: output missing: beta/demos/ep_01/out.txt"),
            std::string::npos)
      << explain;
  EXPECT_NE(explain.find("stale  gamma demos/ep_04: output modified: gamma/demos/ep_04/out.txt"),
            std::string::npos)
      << explain;
  // beta/ep_01 is rebuilt identically, so gamma/ep_01 stays fresh (content digests cut it off).
  EXPECT_EQ(Make(), (std::set<std::string>{"beta demos/ep_01", "gamma demos/ep_04"}));
  EXPECT_TRUE(Make().empty());
}

TEST_F(StalenessTest, ForceOneStageForOneEpisodeRunsExactlyThat) {
  EXPECT_EQ(Make({"--force=beta", "-e", "demos/ep_03"}),
            (std::set<std::string>{"beta demos/ep_03"}));
  EXPECT_EQ(Make({"--force", "-e", "demos/ep_0{1..2}"}).size(), 2u * 3 + 1);
}

TEST_F(StalenessTest, StatusJsonHasOneRecordPerItem) {
  SetToyConfig(ws_.path(), "alpha:\n  factor: 5\n");
  CommandResult r = Cli({"status", "--json"});
  ASSERT_EQ(r.exit_code, 0);
  std::istringstream lines(r.out);
  std::map<std::string, int> states;
  int n = 0;
  for (std::string line; std::getline(lines, line); ++n) {
    const json j = json::parse(line);
    ++states[j["state"].get<std::string>()];
    if (j["stage"] == "alpha") {
      EXPECT_EQ(j["reasons"][0], "config alpha.factor 3→5");
    }
  }
  EXPECT_EQ(n, kEpisodes * 3 + 1);
  EXPECT_EQ(states["stale"], kEpisodes * 3);
  EXPECT_EQ(states["waiting"], 1);
}

}  // namespace
}  // namespace giftprep::testing

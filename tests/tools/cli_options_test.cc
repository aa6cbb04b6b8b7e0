// Stage options through the real CLI: a value the stage would refuse (one field against another,
// or outside the bound its run-time code needs) exits 2 when the workspace opens, naming the file,
// the line, the field, the value and the rule, before anything is written.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;

class CliOptionsTest : public ::testing::Test {
 protected:
  void SetUp() override { WriteText(ws_.path() / "data" / "ep.txt", "an episode\n"); }

  void Config(const std::string& sections) {
    WriteText(
        ws_.path() / "giftprep.yaml",
        "version: 1\nsources:\n  - name: demos\n    kind: files\n    path: data\n" + sections);
  }
  std::string ConfigPath() const { return (ws_.path() / "giftprep.yaml").string(); }

  CommandResult Giftprep(const std::vector<std::string>& args) {
    std::vector<std::string> argv = {BinaryPath("giftprep").string(), "-w", ws_.path().string()};
    argv.insert(argv.end(), args.begin(), args.end());
    return RunCommand(argv);
  }

  // `make` exits 2 with one stderr line holding `message`, and the workspace holds only what the
  // test wrote (no output folder, no state folder).
  void ExpectRefused(const std::string& message) {
    const CommandResult r = Giftprep({"make"});
    EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "expected one line, got:\n" << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << "missing '" << message << "' in " << r.err;
    EXPECT_FALSE(fs::exists(ws_.path() / "out"));
    EXPECT_FALSE(fs::exists(ws_.path() / ".giftprep"));
  }

  TempDir ws_;
};

// The control: the same workspace with valid options builds, so the refusals below are the
// options' doing.
TEST_F(CliOptionsTest, ValidOptionsBuild) {
  Config(
      "affordance:\n  closure:\n    command_open_below: 0.3\n    command_close_above: 0.7\n"
      "object_poses:\n  min_visible_points: 6\n");
  const CommandResult r = Giftprep({"make"});
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_TRUE(fs::exists(ws_.path() / "out"));
}

TEST_F(CliOptionsTest, ReversedClosureThresholdsExit2BeforeAnyWork) {
  Config("affordance:\n  closure:\n    command_open_below: 0.7\n    command_close_above: 0.3\n");
  ExpectRefused(ConfigPath() +
                ":8: affordance.closure.command_open_below: 0.7 must be <= "
                "affordance.closure.command_close_above (0.3)");
  // Against a default the file does not write: no line to point at.
  Config("affordance:\n  closure:\n    travel_open_below: 0.9\n");
  ExpectRefused(ConfigPath() +
                ":8: affordance.closure.travel_open_below: 0.9 must be <= "
                "affordance.closure.travel_close_above (0.6)");
  Config("affordance:\n  closure:\n    hand_open_above: 0.01\n");
  ExpectRefused(ConfigPath() +
                ": affordance.closure.hand_closed_below: 0.03 must be <= "
                "affordance.closure.hand_open_above (0.01)");
}

TEST_F(CliOptionsTest, MinVisiblePointsBelowTheEstimatorsBoundExits2) {
  Config("object_poses:\n  min_visible_points: 5\n");
  ExpectRefused(ConfigPath() + ":7: object_poses.min_visible_points: 5 is not in [6, 1000000]");
}

TEST_F(CliOptionsTest, OtherStagesCrossFieldRulesExit2) {
  Config("object_poses:\n  cleanup:\n    min_depth_m: 4\n");
  ExpectRefused(ConfigPath() +
                ":8: object_poses.cleanup.min_depth_m: 4 must be < "
                "object_poses.cleanup.max_depth_m (3)");
  Config("teacher_features:\n  teacher: external\n");
  ExpectRefused(ConfigPath() + ": teacher_features.external.command: is empty");
  Config(
      "replay:\n  end_effectors:\n    - {name: a, site: s}\n    - {name: a, site: t, arm: left}\n");
  ExpectRefused(ConfigPath() + ":7: replay.end_effectors: 'a' is listed twice");
  Config("report:\n  goal_masks:\n    views:\n      - agentview\n      - ''\n");
  ExpectRefused(ConfigPath() + ":10: report.goal_masks.views[1]: empty view name");
  Config("report:\n  grasp: {min_distance_m: 0.2, max_distance_m: 0.1}\n");
  ExpectRefused(ConfigPath() +
                ":7: report.grasp.min_distance_m: 0.2 must be < report.grasp.max_distance_m (0.1)");
}

TEST_F(CliOptionsTest, StatusRefusesTheSameOptions) {
  Config("affordance:\n  closure:\n    command_open_below: 0.7\n    command_close_above: 0.3\n");
  const CommandResult r = Giftprep({"status"});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("affordance.closure.command_open_below: 0.7"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace giftprep::testing

// The sample workspace file (samples/configs/sample_world.yaml) fits what giftprep-samples writes:
// it validates against the shipped CLI's schema and finds every generated source file. `init`
// without --pattern finds the kind of data in a folder (HDF5 demo files, RGB-D episode folders)
// and writes a workspace file that lists it.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;

TEST(SampleWorld, SampleConfigFindsTheGeneratedSources) {
  TempDir out;
  const fs::path world = out.path() / "world";
  CommandResult gen =
      RunCommand({BinaryPath("giftprep-samples").string(), world.string(), "--tasks",
                  "pick_place,open_drawer", "--demos", "2", "--no-images"});
  ASSERT_EQ(gen.exit_code, 0) << gen.out << gen.err;
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  fs::copy_file(fs::path(src ? src : ".") / "samples" / "configs" / "sample_world.yaml",
                world / "giftprep.yaml");
  CommandResult r = RunCommand(
      {BinaryPath("giftprep").string(), "inspect", (world / "giftprep.yaml").string(), "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["kind"], "workspace");
  // LIBERO: 2 tasks x 2 demos; robomimic, robosuite and the RGB-D folders: pick_place's 2 each.
  EXPECT_EQ(j["episodes"], 10);
  EXPECT_EQ(j["config"]["sources"].size(), 4u);
}

// `giftprep init` in a fresh folder whose source is `source` (relative to it); the output and the
// written file's text.
struct InitResult {
  CommandResult run;
  std::string config;
};

InitResult Init(const fs::path& ws, const std::string& source) {
  InitResult r;
  r.run = RunCommand({BinaryPath("giftprep").string(), "init", ws.string(), "--source", source});
  if (fs::exists(ws / "giftprep.yaml")) r.config = ReadText(ws / "giftprep.yaml");
  return r;
}

// The number of episodes `inspect` lists for a workspace.
int64_t EpisodesOf(const fs::path& ws) {
  CommandResult r = RunCommand(
      {BinaryPath("giftprep").string(), "inspect", (ws / "giftprep.yaml").string(), "--json"});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return r.exit_code == 0 ? nlohmann::json::parse(r.out)["episodes"].get<int64_t>() : -1;
}

TEST(SampleWorld, InitFindsTheKindOfDataInTheSourceFolder) {
  TempDir out;
  const fs::path world = out.path() / "ws" / "data";
  CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), world.string(),
                                  "--tasks", "pick_place", "--demos", "2", "--no-images"});
  ASSERT_EQ(gen.exit_code, 0) << gen.out << gen.err;

  // LIBERO files: sim_hdf5 over *.hdf5, every demo listed.
  InitResult libero = Init(out.path() / "ws", "data/libero");
  ASSERT_EQ(libero.run.exit_code, 0) << libero.run.out << libero.run.err;
  EXPECT_NE(libero.run.out.find("found 1 HDF5 demo file(s) holding 2 demo(s)"), std::string::npos)
      << libero.run.out;
  EXPECT_NE(libero.config.find("kind: sim_hdf5"), std::string::npos) << libero.config;
  EXPECT_NE(libero.config.find("pattern: \"*.hdf5\""), std::string::npos) << libero.config;
  EXPECT_EQ(EpisodesOf(out.path() / "ws"), 2);

  // RGB-D episode folders: rgbd_episode, which takes no pattern.
  const fs::path rgbd_ws = out.path() / "rgbd_ws";
  fs::create_directories(rgbd_ws);
  fs::create_directory_symlink(world / "rgbd", rgbd_ws / "rgbd");
  InitResult rgbd = Init(rgbd_ws, "rgbd");
  ASSERT_EQ(rgbd.run.exit_code, 0) << rgbd.run.out << rgbd.run.err;
  EXPECT_NE(rgbd.config.find("kind: rgbd_episode"), std::string::npos) << rgbd.config;
  EXPECT_EQ(rgbd.config.find("pattern:"), std::string::npos) << rgbd.config;
  EXPECT_EQ(EpisodesOf(rgbd_ws), 2);

  // A dataset linked in below the source folder (data/robosuite-lift -> /datasets/...) is
  // followed, once: a link cycle and a second link to the same dataset add nothing.
  const fs::path linked_ws = out.path() / "linked_ws";
  fs::create_directories(linked_ws / "demos");
  fs::create_directory_symlink(world / "libero", linked_ws / "demos" / "libero-linked");
  fs::create_directory_symlink(world / "libero", linked_ws / "demos" / "libero-again");
  fs::create_directory_symlink(linked_ws / "demos", linked_ws / "demos" / "loop");
  InitResult linked = Init(linked_ws, "demos");
  ASSERT_EQ(linked.run.exit_code, 0) << linked.run.out << linked.run.err;
  EXPECT_NE(linked.config.find("kind: sim_hdf5"), std::string::npos)
      << linked.run.out << linked.config;
  EXPECT_NE(linked.run.out.find("found 1 HDF5 demo file(s) holding 2 demo(s)"), std::string::npos)
      << linked.run.out;
  EXPECT_EQ(EpisodesOf(linked_ws), 2);

  // Nothing recognisable: every file, and a note that says what to set.
  const fs::path other = out.path() / "other";
  fs::create_directories(other / "notes");
  WriteText(other / "notes" / "a.txt", "text");
  InitResult none = Init(other, "notes");
  ASSERT_EQ(none.run.exit_code, 0) << none.run.out << none.run.err;
  EXPECT_NE(none.run.out.find("found no HDF5 demo files, RoboCasa365 dataset folders or RGB-D episode folders"),
            std::string::npos)
      << none.run.out;
  EXPECT_NE(none.config.find("kind: files"), std::string::npos) << none.config;

  // An explicit pattern is taken as given.
  InitResult given = Init(out.path() / "given", "data");
  ASSERT_EQ(given.run.exit_code, 0);
  CommandResult explicit_pattern =
      RunCommand({BinaryPath("giftprep").string(), "init", (out.path() / "given").string(),
                  "--source", "data", "--pattern", "*.h5", "--force"});
  ASSERT_EQ(explicit_pattern.exit_code, 0) << explicit_pattern.err;
  const std::string text = ReadText(out.path() / "given" / "giftprep.yaml");
  EXPECT_NE(text.find("kind: sim_hdf5"), std::string::npos) << text;
  EXPECT_NE(text.find("pattern: \"*.h5\""), std::string::npos) << text;
}

}  // namespace
}  // namespace giftprep::testing

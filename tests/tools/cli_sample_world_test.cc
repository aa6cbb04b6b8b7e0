// The sample workspace file (samples/configs/sample_world.yaml) fits what giftprep-samples writes:
// it validates against the shipped CLI's schema and finds every generated source file.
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

}  // namespace
}  // namespace giftprep::testing

// goal_masks options: the defaults resolve as before (they enter fingerprints; binary_threshold's
// is the integer 0), parse back to the struct's defaults, and each range names its field.
#include "stages/goal_masks/goal_masks_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::goal_masks {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(GoalMasksOptionsSchema()); }

TEST(GoalMasksOptions, ResolvedDefaultsAreUnchangedAndParseToTheStructDefaults) {
  EXPECT_EQ(Defaults().dump(), R"({"binary_threshold":0,"grid_height":16,"grid_width":16})");
  auto o = ParseGoalMasksOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(GoalMasksOptionsJson(*o), GoalMasksOptionsJson(GoalMasksOptions{}));
}

TEST(GoalMasksOptions, ParseReadsTheSectionAndChecksRanges) {
  auto o = ParseGoalMasksOptions(json::parse(R"({"grid_height": 8, "binary_threshold": 0.5})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->grid_height, 8);
  EXPECT_EQ(o->grid_width, 16);
  EXPECT_EQ(o->binary_threshold, 0.5);
  EXPECT_EQ(ParseGoalMasksOptions(json::parse(R"({"grid_width": 0})")).status().message(),
            "goal_masks.grid_width: 0 is not in [1, 1024]");
  EXPECT_EQ(ParseGoalMasksOptions(json::parse(R"({"binary_threshold": 1.5})")).status().message(),
            "goal_masks.binary_threshold: 1.5 is not in [0, 1]");
}

}  // namespace
}  // namespace giftprep::goal_masks

// affordance options: the defaults resolve as before (they enter fingerprints), parse back to the
// struct's defaults, and each rule names its field.
#include "stages/affordance/affordance_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::affordance {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(AffordanceOptionsSchema()); }

std::string Error(const json& patch) {
  json section = Defaults();
  section.merge_patch(patch);
  auto o = ParseAffordanceOptions(section);
  return o.ok() ? "ok" : o.status().message();
}

TEST(AffordanceOptions, ResolvedDefaultsAreUnchangedAndParseToTheStructDefaults) {
  EXPECT_EQ(Defaults().dump(),
            R"({"anchor_overrides":{},"closure":{"command_close_above":0.5,)"
            R"("command_open_below":0.0,"hand_closed_below":0.03,"hand_open_above":0.05,)"
            R"("travel_close_above":0.6,"travel_open_below":0.4},"grasp_distance":0.05,)"
            R"("rotation_layout":"columns","slots":4})");
  auto o = ParseAffordanceOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(AffordanceOptionsJson(*o), AffordanceOptionsJson(AffordanceOptions{}));
  EXPECT_TRUE(AffordanceOptions{}.Validate().ok());
}

TEST(AffordanceOptions, ParseReadsTheSection) {
  auto o = ParseAffordanceOptions(json::parse(R"({"slots": 5, "rotation_layout": "rows",
      "grasp_distance": 0.1, "anchor_overrides": {"a/*": "cube"},
      "closure": {"command_open_below": -0.5, "hand_open_above": 0.07}})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->slots, 5);
  EXPECT_EQ(o->rotation_layout, Rot6dLayout::kRows);
  EXPECT_EQ(o->grasp_distance_m, 0.1);
  EXPECT_EQ(o->anchor_overrides.at("a/*"), "cube");
  EXPECT_EQ(o->closure.command_open_below, -0.5);
  EXPECT_EQ(o->closure.command_close_above, 0.5);
  EXPECT_EQ(o->closure.hand_open_above_m, 0.07);
}

TEST(AffordanceOptions, EachLowerThresholdMustNotExceedItsUpperOne) {
  EXPECT_EQ(Error({{"closure", {{"command_open_below", 0.7}, {"command_close_above", 0.3}}}}),
            "affordance.closure.command_open_below: 0.7 must be <= "
            "affordance.closure.command_close_above (0.3)");
  EXPECT_EQ(Error({{"closure", {{"travel_open_below", 0.9}}}}),
            "affordance.closure.travel_open_below: 0.9 must be <= "
            "affordance.closure.travel_close_above (0.6)");
  EXPECT_EQ(Error({{"closure", {{"hand_closed_below", 0.06}}}}),
            "affordance.closure.hand_closed_below: 0.06 must be <= "
            "affordance.closure.hand_open_above (0.05)");
  // Equal thresholds leave no dead band, which is allowed.
  EXPECT_EQ(Error({{"closure", {{"command_open_below", 0.5}}}}), "ok");
}

TEST(AffordanceOptions, RangesAreTheSchemas) {
  EXPECT_EQ(Error({{"slots", 0}}), "affordance.slots: 0 is not in [1, 16]");
  EXPECT_EQ(Error({{"grasp_distance", 0}}), "affordance.grasp_distance: 0 must be greater than 0");
  EXPECT_EQ(Error({{"rotation_layout", "cols"}}),
            "affordance.rotation_layout: 'cols' is not one of columns, columns_interleaved, rows");
}

}  // namespace
}  // namespace giftprep::affordance

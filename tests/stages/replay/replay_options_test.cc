// replay options: the defaults resolve as before (they enter fingerprints), parse back to the
// struct's defaults, and each rule names its field.
#include "stages/replay/replay_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::replay {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(ReplayOptionsSchema()); }

std::string Error(const json& patch) {
  json section = Defaults();
  section.merge_patch(patch);
  auto o = ParseReplayOptions(section);
  return o.ok() ? "ok" : o.status().message();
}

TEST(ReplayOptions, ResolvedDefaultsAreUnchangedAndParseToTheStructDefaults) {
  EXPECT_EQ(Defaults().dump(),
            R"({"cameras":[],"compare_stored_images":true,"depth":true,"drop_noops":false,)"
            R"("drop_unsuccessful":false,"end_effectors":[],"height":128,)"
            R"("noop_threshold":0.0001,"render":{"backend":"auto","geom_groups":[],)"
            R"("rgb_multisamples":-1,"sites":false},"segmentation":true,"success_from":"auto",)"
            R"("width":128})");
  auto o = ParseReplayOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(ReplayOptionsJson(*o), ReplayOptionsJson(ReplayOptions{}));
}

TEST(ReplayOptions, ParseReadsTheSectionWithItsEndEffectors) {
  auto o = ParseReplayOptions(json::parse(R"({"cameras": ["agentview"], "width": 64,
      "success_from": "dones", "render": {"backend": "osmesa", "geom_groups": [0, 2]},
      "end_effectors": [{"name": "gripper0", "site": "grip", "finger_joints": ["j1"]},
                        {"name": "gripper1", "site": "grip1", "arm": "left"}]})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->cameras, std::vector<std::string>{"agentview"});
  EXPECT_EQ(o->width, 64);
  EXPECT_EQ(o->height, 128);
  EXPECT_EQ(o->success_from, "dones");
  EXPECT_EQ(o->render_backend, RenderBackend::kOsmesa);
  EXPECT_EQ(o->geom_groups, (std::vector<int>{0, 2}));
  ASSERT_EQ(o->end_effectors.size(), 2U);
  EXPECT_EQ(o->end_effectors[0].arm, "right");  // the item's default
  EXPECT_EQ(o->end_effectors[0].finger_joints, std::vector<std::string>{"j1"});
  EXPECT_EQ(o->end_effectors[1].arm, "left");
}

TEST(ReplayOptions, RulesNameTheField) {
  EXPECT_EQ(Error({{"width", 4}}), "replay.width: 4 is not in [8, 4096]");
  EXPECT_EQ(Error({{"noop_threshold", 0}}), "replay.noop_threshold: 0 must be greater than 0");
  EXPECT_EQ(Error({{"render", {{"geom_groups", {1, 9}}}}}),
            "replay.render.geom_groups[1]: 9 is not in [0, 5]");
  EXPECT_EQ(Error({{"render", {{"rgb_multisamples", -2}}}}),
            "replay.render.rgb_multisamples: -2 is not in [-1, 64]");
  EXPECT_EQ(Error({{"cameras", {"a", "a"}}}), "replay.cameras: 'a' is listed twice");
  EXPECT_EQ(Error({{"end_effectors", json::parse(R"([{"name": "g", "site": "s"},
                                                     {"name": "h", "site": "t"}])")}}),
            "replay.end_effectors: two end effectors on arm 'right'");
  EXPECT_EQ(Error({{"end_effectors", json::parse(R"([{"name": "g"}])")}}),
            "replay.end_effectors[0].site: required key is missing");
}

}  // namespace
}  // namespace giftprep::replay

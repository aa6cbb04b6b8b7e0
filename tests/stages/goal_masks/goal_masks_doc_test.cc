// goal_masks.json: what the stage writes reads back the same; bad fields name the file and key.
#include "stages/goal_masks/goal_masks_doc.h"

#include <gtest/gtest.h>

#include <string>

namespace giftprep::goal_masks {
namespace {

using nlohmann::json;

GoalMasksDoc SampleDoc() {
  GoalMasksDoc d;
  d.episode_id = "world/pick_0";
  d.views = {"agentview", "wrist"};
  d.grid_height = 16;
  d.grid_width = 8;
  d.binary_threshold = 0.25;
  d.relevant_entities = {{"cube", 1}, {"bowl", 3}};
  d.frames = 2;
  d.per_view["agentview"] = {1, {0.0, 0.125}};
  d.per_view["wrist"] = {0, {0.5, 0.25}};
  return d;
}

void ExpectError(const json& j, const std::string& part) {
  auto read = ParseGoalMasksDoc(j, "gm/goal_masks.json");
  ASSERT_FALSE(read.ok()) << "accepted: " << j.dump();
  EXPECT_NE(read.status().message().find("gm/goal_masks.json: " + part), std::string::npos)
      << read.status().message();
}

TEST(GoalMasksDoc, WhatIsWrittenReadsBackTheSame) {
  const json written = ToJson(SampleDoc());
  auto read = ParseGoalMasksDoc(written, "goal_masks.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_EQ(ToJson(*read), written);
  EXPECT_EQ(read->grid_height, 16);
  EXPECT_EQ(read->grid_width, 8);
  ASSERT_TRUE(read->binary_threshold.has_value());
  EXPECT_EQ(*read->binary_threshold, 0.25);
}

TEST(GoalMasksDoc, TheHeaderHasNoPerFrameFields) {
  const json header = HeaderJson(SampleDoc());
  EXPECT_FALSE(header.contains("frames"));
  EXPECT_FALSE(header.contains("per_view"));
  EXPECT_EQ(header["grid"], json({16, 8}));
}

TEST(GoalMasksDoc, NoThresholdIsNullAndReadsBackUnset) {
  GoalMasksDoc d = SampleDoc();
  d.binary_threshold.reset();
  const json written = ToJson(d);
  EXPECT_TRUE(written["binary_threshold"].is_null());
  auto read = ParseGoalMasksDoc(written, "goal_masks.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_FALSE(read->binary_threshold.has_value());
}

TEST(GoalMasksDoc, TensorNamesArePerView) {
  EXPECT_EQ(FullMaskTensor("agentview"), "agentview/full");
  EXPECT_EQ(GridTensor("agentview"), "agentview/grid");
  EXPECT_EQ(GridBinaryTensor("wrist"), "wrist/grid_binary");
}

TEST(GoalMasksDoc, BadFieldsNameTheirKey) {
  json j = ToJson(SampleDoc());
  j["grid"] = {16};
  ExpectError(j, "grid: [16] is not [h, w]");
  j = ToJson(SampleDoc());
  j["grid"] = {16, 1 << 20};
  ExpectError(j, "grid: [16,1048576] is not [h, w]");
  j = ToJson(SampleDoc());
  j["views"] = {"agentview", "agentview"};
  ExpectError(j, "views: names a view twice");
  j = ToJson(SampleDoc());
  j["per_view"].erase("wrist");
  ExpectError(j, "per_view.wrist: required key is missing");
  j = ToJson(SampleDoc());
  j["per_view"]["wrist"]["area_fraction"] = {0.5};
  ExpectError(j, "per_view.wrist.area_fraction: has 1 values, frames is 2");
  j = ToJson(SampleDoc());
  j["per_view"]["wrist"]["empty_frames"] = 3;
  ExpectError(j, "per_view.wrist.empty_frames: 3 is outside [0, frames]");
  j = ToJson(SampleDoc());
  j["relevant_entities"][1].erase("instance_id");
  ExpectError(j, "relevant_entities[1].instance_id: required key is missing");
  j = ToJson(SampleDoc());
  j["binary_threshold"] = "half";
  ExpectError(j, "binary_threshold: expected a number");
}

}  // namespace
}  // namespace giftprep::goal_masks

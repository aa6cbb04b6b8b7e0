// affordance.json: what the stage writes reads back the same; every missing, mistyped or
// out-of-range field is an error naming the file and the key.
#include "stages/affordance/affordance_doc.h"

#include <gtest/gtest.h>

#include <string>

namespace giftprep::affordance {
namespace {

using nlohmann::json;

AffordanceDoc SampleDoc() {
  AffordanceDoc d;
  d.episode_id = "demos/lift/demo_1";
  d.frames = 5;
  d.slots = 3;
  d.rotation_layout = Rot6dLayout::kColumnsInterleaved;
  d.anchor = {"cube", 2, "grasp_proximity"};
  d.slot_assignment = {{0, kAnchor, "cube", "gripper0"},
                       {1, kRightEndEffector, "gripper0", "gripper0"}};
  d.closure_from = {"gripper_command"};
  d.translation_sums = {{1, 2, 3, 10, 11, 12}, {1, 2, 3, 4, 5, 6}, {1, 4, 9, 16, 25, 36}, 10};
  return d;
}

void ExpectError(const json& j, const std::string& part) {
  auto read = ParseAffordanceDoc(j, "aff/affordance.json");
  ASSERT_FALSE(read.ok()) << "accepted: " << j.dump();
  EXPECT_NE(read.status().message().find("aff/affordance.json: "), std::string::npos)
      << read.status().message();
  EXPECT_NE(read.status().message().find(part), std::string::npos) << read.status().message();
}

TEST(AffordanceDoc, WhatIsWrittenReadsBackTheSame) {
  const json written = ToJson(SampleDoc());
  auto read = ParseAffordanceDoc(written, "affordance.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_EQ(ToJson(*read), written);
  EXPECT_EQ(read->rotation_layout, Rot6dLayout::kColumnsInterleaved);
  EXPECT_EQ(read->anchor.entity, "cube");
  EXPECT_EQ(read->AnchorSlot(), 0);
  EXPECT_EQ(written["conventions"]["token"], kTokenConvention);
}

TEST(AffordanceDoc, NoAnchorSlotIsMinusOne) {
  AffordanceDoc d = SampleDoc();
  d.slot_assignment.erase(d.slot_assignment.begin());
  EXPECT_EQ(d.AnchorSlot(), -1);
}

TEST(AffordanceDoc, SchemaAndVersionAreChecked) {
  json j = ToJson(SampleDoc());
  j["schema"] = "giftprep.goal_masks";
  ExpectError(j, "schema: 'giftprep.goal_masks' is not giftprep.affordance");
  j = ToJson(SampleDoc());
  j["schema_version"] = 2;
  ExpectError(j, "schema_version: 2 is not 1");
  ExpectError(json::array(), "expected an object");
}

TEST(AffordanceDoc, BadFieldsNameTheirKey) {
  json j = ToJson(SampleDoc());
  j["anchor"].erase("frame");
  ExpectError(j, "anchor.frame: required key is missing");
  j = ToJson(SampleDoc());
  j["anchor"]["frame"] = 5;
  ExpectError(j, "anchor.frame: 5 is neither -1 nor a kept frame");
  j = ToJson(SampleDoc());
  j["slots"] = "three";
  ExpectError(j, "slots: expected an integer");
  j = ToJson(SampleDoc());
  j["slots"] = 100000;
  ExpectError(j, "slots: 100000 is not 1..1024");
  j = ToJson(SampleDoc());
  j["rotation_layout"] = "quaternion";
  ExpectError(j, "rotation_layout: 'quaternion' is not columns");
  j = ToJson(SampleDoc());
  j["slot_assignment"][1]["index"] = 3;
  ExpectError(j, "slot_assignment[1].index: 3 is outside [0, slots = 3)");
  j = ToJson(SampleDoc());
  j["slot_assignment"][1]["index"] = 0;
  ExpectError(j, "slot_assignment[1].index: 0 is assigned twice");
  j = ToJson(SampleDoc());
  j["slot_assignment"][0]["role"] = 7;
  ExpectError(j, "slot_assignment[0].role: 7 is not 1..4");
  j = ToJson(SampleDoc());
  j["translation_sums"]["sum"] = {1, 2};
  ExpectError(j, "translation_sums.sum: sum and sum_sq need 6 values each");
  j = ToJson(SampleDoc());
  j["closure_from"] = "gripper_command";
  ExpectError(j, "closure_from: expected an array");
}

}  // namespace
}  // namespace giftprep::affordance

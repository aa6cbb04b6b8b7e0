// The affordance stage's pure steps on hand-made episodes: binary closure, anchor selection,
// slot assignment and the tokens.
#include "stages/affordance/annotate.h"

#include <gtest/gtest.h>

#include <cmath>

namespace giftprep::affordance {
namespace {

using episode::EntityDoc;
using episode::EntityKind;
using episode::EpisodeDoc;

// An episode with the given scene entities (all relevant unless named in `irrelevant`) and end
// effectors (arms), every pose at the origin with identity rotation.
struct Fixture {
  EpisodeDoc doc;
  EpisodeMotion motion;
};

Fixture MakeEpisode(const std::vector<std::string>& entities, const std::vector<std::string>& arms,
                    size_t T) {
  Fixture f;
  for (const std::string& name : entities) {
    EntityDoc e;
    e.name = name;
    e.relevant = true;
    e.instance_id = static_cast<int>(f.doc.entities.size()) + 1;
    f.doc.entities.push_back(e);
  }
  for (size_t a = 0; a < arms.size(); ++a) {
    const int index = static_cast<int>(f.doc.entities.size());
    f.doc.end_effectors.push_back(
        {"gripper" + std::to_string(a), arms[a], "parallel", "", {}, "", "", index});
    EntityDoc e;
    e.name = "gripper" + std::to_string(a);
    e.kind = EntityKind::kEndEffector;
    e.arm = arms[a];
    e.instance_id = index + 1;
    f.doc.entities.push_back(e);
  }
  f.doc.filters.kept_frames = static_cast<int64_t>(T);
  EpisodeMotion& m = f.motion;
  m.T = T;
  m.E = entities.size();
  m.A = arms.size();
  const std::vector<double> identity = {0, 0, 0, 1, 0, 0, 0};
  for (size_t i = 0; i < T * m.E; ++i)
    m.world_from_entity.insert(m.world_from_entity.end(), identity.begin(), identity.end());
  for (size_t i = 0; i < T * m.A; ++i)
    m.world_from_ee.insert(m.world_from_ee.end(), identity.begin(), identity.end());
  m.finger_travel.assign(T * m.A, 0.0f);
  m.gripper_command.assign(T * m.A, std::nanf(""));
  m.fingertip_distance_m.assign(T * m.A, std::nanf(""));
  return f;
}

void SetPosition(std::vector<double>& poses, size_t index, double x, double y, double z) {
  poses[index * 7] = x;
  poses[index * 7 + 1] = y;
  poses[index * 7 + 2] = z;
}

TEST(Hysteresis, KeepsItsStateBetweenTheThresholds) {
  const std::vector<float> signal = {0.0f, 0.55f, 0.7f, 0.5f, 0.45f, 0.3f, 0.5f};
  EXPECT_EQ(Hysteresis(signal, 0.6, 0.4), (std::vector<uint8_t>{0, 0, 1, 1, 1, 0, 0}));
}

TEST(BinarizeClosure, PrefersFingertipsThenTheCommandThenFingerTravel) {
  Fixture f = MakeEpisode({"cube"}, {"right", "left", "right"}, 3);
  EpisodeMotion& m = f.motion;
  // End effector 0: a dexterous hand closing (distance falls below 0.03 m at frame 1).
  for (size_t t = 0; t < 3; ++t) m.fingertip_distance_m[t * 3 + 0] = t == 0 ? 0.08f : 0.02f;
  // End effector 1: a recorded command, closed at frame 2 only.
  for (size_t t = 0; t < 3; ++t) m.gripper_command[t * 3 + 1] = t == 2 ? 1.0f : -1.0f;
  // End effector 2: finger travel only, closed from frame 1 on.
  for (size_t t = 0; t < 3; ++t) m.finger_travel[t * 3 + 2] = t == 0 ? 0.1f : 0.9f;
  const BinaryClosure c = BinarizeClosure(m, ClosureThresholds{});
  EXPECT_EQ(c.from,
            (std::vector<std::string>{"fingertip_distance", "gripper_command", "finger_travel"}));
  EXPECT_EQ(c.closed[0], (std::vector<uint8_t>{0, 1, 1}));
  EXPECT_EQ(c.closed[1], (std::vector<uint8_t>{0, 0, 1}));
  EXPECT_EQ(c.closed[2], (std::vector<uint8_t>{0, 1, 1}));
}

TEST(BinarizeClosure, AMissingCommandOnOneFrameFallsBackToTravel) {
  Fixture f = MakeEpisode({"cube"}, {"right"}, 2);
  f.motion.gripper_command = {1.0f, std::nanf("")};
  f.motion.finger_travel = {0.0f, 0.9f};
  const BinaryClosure c = BinarizeClosure(f.motion, ClosureThresholds{});
  EXPECT_EQ(c.from[0], "finger_travel");
  EXPECT_EQ(c.closed[0], (std::vector<uint8_t>{0, 1}));
}

TEST(BinarizeClosure, AToolWithoutFingersOrCommandIsNeverClosed) {
  // Replay records NaN closure for an end effector without finger joints (a wiping tool).
  Fixture f = MakeEpisode({"cube"}, {"right"}, 3);
  f.motion.finger_travel.assign(3, std::nanf(""));
  f.motion.gripper_command.assign(3, std::nanf(""));
  const BinaryClosure c = BinarizeClosure(f.motion, ClosureThresholds{});
  EXPECT_EQ(c.from[0], "none");
  EXPECT_EQ(c.closed[0], (std::vector<uint8_t>{0, 0, 0}));
}

class SelectAnchorTest : public ::testing::Test {
 protected:
  // Two relevant objects; the gripper closes at frame 2 next to `bowl` (1 cm), 30 cm from
  // `cube`.
  void SetUp() override {
    f_ = MakeEpisode({"cube", "bowl"}, {"right"}, 4);
    for (size_t t = 0; t < 4; ++t) {
      SetPosition(f_.motion.world_from_entity, t * 2 + 0, 0.3, 0, 0);
      SetPosition(f_.motion.world_from_entity, t * 2 + 1, 0.01, 0, 0);
    }
    f_.motion.finger_travel = {0.0f, 0.0f, 0.9f, 0.9f};
    closure_ = BinarizeClosure(f_.motion, ClosureThresholds{});
  }
  StatusOr<Anchor> Select(const std::vector<std::pair<std::string, std::string>>& overrides = {},
                          double grasp_distance_m = 0.05) {
    return SelectAnchor(f_.doc, "lift/demo_0", overrides, f_.motion, closure_, grasp_distance_m);
  }
  Fixture f_;
  BinaryClosure closure_;
};

TEST_F(SelectAnchorTest, WithoutContactsTheNearestRelevantEntityAtTheFirstGrasp) {
  auto a = Select();
  ASSERT_TRUE(a.ok()) << a.status().message();
  EXPECT_EQ(a->entity, 1);
  EXPECT_EQ(a->frame, 2);
  EXPECT_EQ(a->from, "grasp_proximity");
}

TEST_F(SelectAnchorTest, TheFirstContactWinsOverProximity) {
  f_.doc.first_contact = episode::FirstContactDoc{"cube", {3, 7, "gripper0"}};
  auto a = Select();
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->entity, 0);
  EXPECT_EQ(a->frame, 3);
  EXPECT_EQ(a->from, "first_contact");
}

TEST_F(SelectAnchorTest, ARoleHintWinsOverTheFirstContactAndTakesItsGraspFrame) {
  f_.doc.first_contact = episode::FirstContactDoc{"bowl", {1, 1, "gripper0"}};
  f_.doc.entities[0].role_hints = {"anchor"};
  auto a = Select({}, 0.5);
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->entity, 0);
  EXPECT_EQ(a->frame, 2);
  EXPECT_EQ(a->from, "role_hint");
}

TEST_F(SelectAnchorTest, TheFirstMatchingOverrideWins) {
  auto a = Select({{"other/*", "bowl"}, {"lift/*", "cube"}, {"*", "bowl"}});
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->entity, 0);
  EXPECT_EQ(a->frame, -1);
  EXPECT_EQ(a->from, "override lift/*");
}

TEST_F(SelectAnchorTest, AnOverrideNamingNoSceneEntityFailsNamingIt) {
  auto a = Select({{"lift/*", "gripper0"}});
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("anchor_overrides.lift/*: 'gripper0'"), std::string::npos)
      << a.status().message();
}

TEST_F(SelectAnchorTest, NoGraspInReachFallsBackToTheFirstRelevantEntity) {
  auto a = Select({}, 0.001);
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->entity, 0);
  EXPECT_EQ(a->frame, -1);
  EXPECT_EQ(a->from, "none: first relevant entity");
}

TEST_F(SelectAnchorTest, NoRelevantEntityIsAnError) {
  for (auto& e : f_.doc.entities) e.relevant = false;
  EXPECT_FALSE(Select({}, 0.001).ok());
}

TEST(AssignSlots, AnchorThenRelevantEntitiesThenLeftThenRightEndEffectors) {
  Fixture f = MakeEpisode({"peg", "hole", "lid", "table"}, {"right", "left"}, 1);
  f.doc.entities[3].relevant = false;
  f.doc.entities[0].arm = "left";  // the peg's designated arm
  const std::vector<Slot> slots = AssignSlots(f.doc, f.motion, /*anchor=*/1, /*K=*/5);
  ASSERT_EQ(slots.size(), 5u);
  EXPECT_EQ(slots[0].role, kAnchor);
  EXPECT_EQ(slots[0].name, "hole");
  EXPECT_EQ(slots[1].name, "peg");
  EXPECT_EQ(slots[1].ee, 1) << "the designated (left) arm";
  EXPECT_EQ(slots[2].name, "lid");
  EXPECT_EQ(slots[3].role, kLeftEndEffector);
  EXPECT_EQ(slots[3].ee, 1);
  EXPECT_EQ(slots[4].role, kRightEndEffector);
  EXPECT_EQ(slots[4].ee, 0);
}

TEST(AssignSlots, TooFewSlotsKeepRoomForTheEndEffectors) {
  Fixture f = MakeEpisode({"a", "b", "c"}, {"right"}, 1);
  const std::vector<Slot> slots = AssignSlots(f.doc, f.motion, 2, 3);
  ASSERT_EQ(slots.size(), 3u);
  EXPECT_EQ(slots[0].name, "c");
  EXPECT_EQ(slots[1].name, "a");
  EXPECT_EQ(slots[2].role, kRightEndEffector);
}

TEST(AssignSlots, TheEndEffectorThatTouchedAnObjectFirstIsItsOwn) {
  Fixture f = MakeEpisode({"bowl"}, {"right", "left"}, 1);
  f.doc.entities[0].first_contact = episode::ContactDoc{0, 0, "gripper1"};
  EXPECT_EQ(AssignSlots(f.doc, f.motion, 0, 3)[0].ee, 1);
}

TEST(AssignSlots, OtherwiseTheNearestEndEffectorAtTheFirstFrame) {
  Fixture f = MakeEpisode({"bowl"}, {"right", "left"}, 1);
  SetPosition(f.motion.world_from_entity, 0, 1, 0, 0);
  SetPosition(f.motion.world_from_ee, 1, 0.9, 0, 0);
  EXPECT_EQ(AssignSlots(f.doc, f.motion, 0, 3)[0].ee, 1);
}

TEST(ComputeTokens, ValidSlotsCarryTheirRoleAndPaddingStaysZero) {
  Fixture f = MakeEpisode({"cube"}, {"right"}, 2);
  SetPosition(f.motion.world_from_ee, 1, 0.1, 0.2, 0.3);  // frame 1
  f.motion.finger_travel = {0.0f, 0.9f};
  const BinaryClosure closure = BinarizeClosure(f.motion, ClosureThresholds{});
  const std::vector<Slot> slots = AssignSlots(f.doc, f.motion, 0, 4);
  const EpisodeTokens out = ComputeTokens(f.motion, closure, slots, 0, 4, Rot6dLayout::kColumns);
  ASSERT_EQ(out.tokens.size(), 2 * 4 * kTokenWidth);
  EXPECT_EQ(out.valid, (std::vector<uint8_t>{1, 1, 0, 0, 1, 1, 0, 0}));
  EXPECT_EQ(out.closure_binary, (std::vector<uint8_t>{0, 1}));
  const float* ee_slot = &out.tokens[(1 * 4 + 1) * kTokenWidth];  // frame 1, slot 1
  EXPECT_EQ(ee_slot[0], kRightEndEffector);
  EXPECT_FLOAT_EQ(ee_slot[1], 0.1f);
  EXPECT_FLOAT_EQ(ee_slot[3], 0.3f);
  EXPECT_EQ(ee_slot[19], 1.0f) << "closed at frame 1";
  const float* anchor_slot = &out.tokens[(1 * 4 + 0) * kTokenWidth];
  EXPECT_EQ(anchor_slot[0], kAnchor);
  EXPECT_FLOAT_EQ(anchor_slot[10], 0.1f) << "the end effector in the anchor's frame";
  EXPECT_EQ(anchor_slot[19], -1.0f);
  for (size_t k = 2; k < 4; ++k) {
    for (size_t c = 0; c < kTokenWidth; ++c)
      EXPECT_EQ(out.tokens[(1 * 4 + k) * kTokenWidth + c], 0);
  }
  EXPECT_EQ(out.count, 4u);
}

}  // namespace
}  // namespace giftprep::affordance

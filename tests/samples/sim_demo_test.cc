// Scripted demonstrations: success flags from the final state, the failed demo, first contact,
// 20 Hz states taken before each action, action layout, no-op actions.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "samples/sim/demo.h"
#include "samples/sim/scene.h"
#include "tests/support/shared_data.h"

namespace giftprep::samples {
namespace {

// carry_occlude's robosuite meshes (../shared/datasets, as in CI).
SceneOptions Assets() {
  SceneOptions o;
  o.mesh_assets_dir = test_data::RobosuiteMeshAssets().string();
  return o;
}

struct Expected {
  std::string task;
  std::string first_contact;
  std::string first_arm;
};

class SimDemo : public testing::TestWithParam<Expected> {};

TEST_P(SimDemo, ScriptedDemosSucceedAndTheFailedOneFails) {
  const Expected& ex = GetParam();
  for (bool fail : {false, true}) {
    SCOPED_TRACE(ex.task + (fail ? " failed demo" : " successful demo"));
    StatusOr<Scene> scene = BuildScene(ex.task, 11, Assets());
    ASSERT_TRUE(scene.ok()) << scene.status().message();
    DemoOptions options;
    options.scripted_failure = fail;
    options.render = false;
    StatusOr<DemoRecord> demo = RunDemo(*scene, options);
    ASSERT_TRUE(demo.ok()) << demo.status().message();
    const DemoRecord& d = *demo;
    EXPECT_EQ(d.success, !fail);
    EXPECT_EQ(d.first_contact, ex.first_contact);
    EXPECT_EQ(ArmName(d.first_contact_arm), ex.first_arm);

    const int T = d.num_frames;
    EXPECT_GE(T, 40);
    EXPECT_LE(T, 200);
    const int A = scene->num_arms;
    ASSERT_EQ(d.actions.size(), static_cast<size_t>(T) * 7 * A);
    ASSERT_EQ(d.states.size(), static_cast<size_t>(T) * d.state_dim);
    // Row t is taken before action t, at t / 20 Hz.
    for (int t = 0; t < T; ++t) {
      EXPECT_NEAR(d.states[static_cast<size_t>(t) * d.state_dim], t * kControlDt, 1e-9);
    }
    int noops = 0;
    for (uint8_t n : d.noop) noops += n;
    EXPECT_GT(noops, 0);
    EXPECT_LT(noops, T);
    EXPECT_EQ(d.dones.back(), 1);
    EXPECT_EQ(d.rewards.back(), fail ? 0 : 1);
    // Roll and pitch deltas are always zero; gripper commands lie in [-1, 1].
    for (int t = 0; t < T; ++t) {
      for (int a = 0; a < A; ++a) {
        const double* act = &d.actions[(static_cast<size_t>(t) * A + a) * 7];
        EXPECT_EQ(act[3], 0.0);
        EXPECT_EQ(act[4], 0.0);
        EXPECT_LE(std::abs(act[6]), 1.0);
      }
    }
    // The first-contact frame really has a gripper contact with that entity.
    ASSERT_GE(d.first_contact_frame, 0);
    const int E = static_cast<int>(scene->entities.size());
    int e = 0;
    while (scene->entities[e].name != ex.first_contact) ++e;
    const size_t k = (static_cast<size_t>(d.first_contact_frame) * A + d.first_contact_arm) * E + e;
    EXPECT_EQ(d.contact[k], 1);
  }
}

INSTANTIATE_TEST_SUITE_P(Tasks, SimDemo,
                         testing::Values(Expected{"pick_place", "red_cube_1", "right"},
                                         Expected{"open_drawer", "wooden_cabinet_1", "right"},
                                         Expected{"bimanual_insert", "tube_1", "left"},
                                         Expected{"carry_occlude", "panda_hand_1", "right"}),
                         [](const auto& info) { return info.param.task; });

TEST(SimDemoDrawer, OpeningIsRecorded) {
  StatusOr<Scene> scene = BuildScene("open_drawer", 4);
  ASSERT_TRUE(scene.ok());
  DemoOptions options;
  options.render = false;
  StatusOr<DemoRecord> d = RunDemo(*scene, options);
  ASSERT_TRUE(d.ok());
  ASSERT_EQ(d->articulation.size(), static_cast<size_t>(d->num_frames));
  EXPECT_LT(d->articulation.front(), 0.005);
  EXPECT_GT(d->articulation.back(), 0.1);
}

}  // namespace
}  // namespace giftprep::samples

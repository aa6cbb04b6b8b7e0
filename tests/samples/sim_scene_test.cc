// Scenes of the sample world: LIBERO naming, grippers, cameras, BDDL, seeded placement.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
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

mjModel* Load(const std::string& xml) {
  const std::string path = testing::TempDir() + "/sim_scene_test.xml";
  std::ofstream(path) << xml;
  char err[500] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof(err));
  EXPECT_NE(m, nullptr) << err;
  std::remove(path.c_str());
  return m;
}

TEST(SimScene, EveryTaskLoadsWithLiberoNaming) {
  for (const std::string& task : KnownTasks()) {
    SCOPED_TRACE(task);
    StatusOr<Scene> scene = BuildScene(task, 3, Assets());
    ASSERT_TRUE(scene.ok()) << scene.status().message();
    mjModel* m = Load(scene->xml);
    ASSERT_NE(m, nullptr);
    for (const EntitySpec& e : scene->entities) {
      const int body = mj_name2id(m, mjOBJ_BODY, (e.name + "_main").c_str());
      ASSERT_GE(body, 0) << e.name;
      EXPECT_EQ(m->body_parentid[body], 0) << e.name << " is a root body";
      EXPECT_GE(mj_name2id(m, mjOBJ_GEOM, (e.name + "_g0").c_str()), 0) << e.name;
      const int joint = mj_name2id(m, mjOBJ_JOINT, (e.name + "_joint0").c_str());
      if (e.kind == EntityKind::kObject) {
        ASSERT_GE(joint, 0) << e.name;
        EXPECT_EQ(m->jnt_type[joint], mjJNT_FREE);
        EXPECT_EQ(m->jnt_bodyid[joint], body);
      } else {
        EXPECT_LT(joint, 0) << "fixtures have no free joint: " << e.name;
      }
    }
    EXPECT_GE(mj_name2id(m, mjOBJ_CAMERA, "agentview"), 0);
    for (int a = 0; a < scene->num_arms; ++a) {
      const std::string p = GripperPrefix(a);
      EXPECT_GE(mj_name2id(m, mjOBJ_SITE, (p + "_grip_site").c_str()), 0);
      EXPECT_GE(mj_name2id(m, mjOBJ_JOINT, (p + "_finger_joint1").c_str()), 0);
      EXPECT_GE(mj_name2id(m, mjOBJ_JOINT, (p + "_finger_joint2").c_str()), 0);
      EXPECT_GE(mj_name2id(m, mjOBJ_CAMERA, (RobotPrefix(a) + "_eye_in_hand").c_str()), 0);
      // Gripper pose lives in qpos: three slides and a yaw hinge.
      for (const char* j : {"_slide_x", "_slide_y", "_slide_z", "_yaw"}) {
        EXPECT_GE(mj_name2id(m, mjOBJ_JOINT, (p + j).c_str()), 0) << p << j;
      }
    }
    EXPECT_EQ(m->vis.global.offwidth, kImageSize);
    for (const char* section : {"(:objects", "(:fixtures", "(:obj_of_interest", "(:language",
                                "(:init", "(:goal", "(:regions"}) {
      EXPECT_NE(scene->bddl.find(section), std::string::npos) << section;
    }
    EXPECT_NE(scene->bddl.find("(:language " + scene->instruction + ")"), std::string::npos);
    mj_deleteModel(m);
  }
}

TEST(SimScene, DrawerIsAnArticulatedFixture) {
  StatusOr<Scene> scene = BuildScene("open_drawer", 1);
  ASSERT_TRUE(scene.ok());
  mjModel* m = Load(scene->xml);
  ASSERT_NE(m, nullptr);
  const int j = mj_name2id(m, mjOBJ_JOINT, "wooden_cabinet_1_top_level_joint");
  ASSERT_GE(j, 0);
  EXPECT_EQ(m->jnt_type[j], mjJNT_SLIDE);
  const int drawer = mj_name2id(m, mjOBJ_BODY, "wooden_cabinet_1_top_level");
  EXPECT_EQ(m->body_rootid[drawer], mj_name2id(m, mjOBJ_BODY, "wooden_cabinet_1_main"));
  EXPECT_GE(mj_name2id(m, mjOBJ_GEOM, "wooden_cabinet_1_top_handle"), 0);
  mj_deleteModel(m);
}

TEST(SimScene, BimanualTaskHasThreeObjectsWithArms) {
  StatusOr<Scene> scene = BuildScene("bimanual_insert", 1);
  ASSERT_TRUE(scene.ok());
  EXPECT_EQ(scene->num_arms, 2);
  int relevant = 0;
  for (const EntitySpec& e : scene->entities) relevant += e.relevant;
  EXPECT_EQ(relevant + scene->num_arms, 5);  // K = 5
  EXPECT_EQ(scene->entities[0].name, "tube_1");
  EXPECT_EQ(scene->entities[0].arm, "left");
  EXPECT_EQ(scene->entities[1].name, "tube_2");
  EXPECT_EQ(scene->entities[1].arm, "right");
}

TEST(SimScene, PlacementIsSeeded) {
  for (const std::string& task : KnownTasks()) {
    EXPECT_EQ(BuildScene(task, 5, Assets())->xml, BuildScene(task, 5, Assets())->xml) << task;
    EXPECT_NE(BuildScene(task, 5, Assets())->xml, BuildScene(task, 6, Assets())->xml) << task;
  }
}

TEST(SimScene, CarryOccludeUsesScaledRobosuiteMeshesAndASeededTurn) {
  for (uint64_t seed = 0; seed < 20; ++seed) {
    StatusOr<Scene> scene = BuildScene("carry_occlude", seed, Assets());
    ASSERT_TRUE(scene.ok()) << scene.status().message();
    const double turn_deg = scene->values.at("carry_turn_rad") * 180 / M_PI;
    EXPECT_GE(turn_deg, 65);
    EXPECT_LE(turn_deg, 85);
  }
  StatusOr<Scene> scene = BuildScene("carry_occlude", 1, Assets());
  ASSERT_TRUE(scene.ok());
  mjModel* m = Load(scene->xml);
  ASSERT_NE(m, nullptr);
  // Mesh geoms with the file's scale; every mesh object rests on the table: its lowest vertex at
  // the table top (MuJoCo's mesh vertices are in the geom frame).
  mjData* d = mj_makeData(m);
  mj_forward(m, d);
  for (const char* name : {"panda_hand_1", "pedestal_1", "panda_link0_1"}) {
    SCOPED_TRACE(name);
    const int g = mj_name2id(m, mjOBJ_GEOM, (std::string(name) + "_g0").c_str());
    ASSERT_GE(g, 0);
    ASSERT_EQ(m->geom_type[g], mjGEOM_MESH);
    const int mesh = m->geom_dataid[g];
    double lowest = 1e9;
    for (int i = 0; i < m->mesh_vertnum[mesh]; ++i) {
      const float* v = m->mesh_vert + 3 * (m->mesh_vertadr[mesh] + i);
      const mjtNum* R = d->geom_xmat + 9 * g;
      lowest = std::min(lowest, d->geom_xpos[3 * g + 2] + R[6] * v[0] + R[7] * v[1] + R[8] * v[2]);
    }
    EXPECT_NEAR(lowest, kTableZ, 1e-4);
  }
  const int pedestal = m->geom_dataid[mj_name2id(m, mjOBJ_GEOM, "pedestal_1_g0")];
  EXPECT_NEAR(m->mesh_scale[3 * pedestal], 0.2, 1e-9);
  mj_deleteData(d);
  mj_deleteModel(m);
}

TEST(SimScene, UnknownTaskIsInvalidInput) {
  StatusOr<Scene> scene = BuildScene("juggle", 0);
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), StatusCode::kInvalidInput);
  EXPECT_NE(scene.status().message().find("juggle"), std::string::npos);
}

TEST(SimScene, SavedModelXmlReloads) {
  StatusOr<std::string> saved = CanonicalModelXml(BuildScene("pick_place", 2)->xml);
  ASSERT_TRUE(saved.ok()) << saved.status().message();
  mjModel* m = Load(*saved);
  ASSERT_NE(m, nullptr);
  EXPECT_GE(mj_name2id(m, mjOBJ_BODY, "red_cube_1_main"), 0);
  mj_deleteModel(m);
}

}  // namespace
}  // namespace giftprep::samples

// Tabletop scenes of the sample world: MJCF XML with LIBERO naming plus a BDDL task
// definition, for three tasks. Object `X_1` is root body `X_1_main` with free joint `X_1_joint0`
// and geoms `X_1_g0`, `X_1_g1`, ...; fixtures are root bodies `F_main` and keep their internal
// names under the prefix (`wooden_cabinet_1_top_level`, `wooden_cabinet_1_top_handle`).
//
// Grippers are floating parallel grippers: body `gripperK_base` on slide joints
// `gripperK_slide_x/y/z` and hinge `gripperK_yaw` driven by position actuators (so qpos alone
// reproduces them), finger slide joints `gripperK_finger_joint1` (+y, [0, 0.04]) and
// `gripperK_finger_joint2` (-y, [-0.04, 0]), end-effector site `gripperK_grip_site` and camera
// `robotK_eye_in_hand`. Bimanual scenes: gripper0 = right arm, gripper1 = left arm.
//
// Task carry_occlude (not in AllTasks(): it reads robosuite's mesh files from outside the
// project, SceneOptions::mesh_assets_dir) puts real robosuite 1.4 meshes on the table as free
// objects, scaled with the MJCF mesh `scale`: the Panda hand (carried, upside down, 6.3 cm
// across the grasp), a Rethink pedestal (x0.2) and Panda link0 (x0.7), plus a 2.5 cm box that
// the hand ends up hiding from `agentview`. MuJoCo collides meshes by their convex hulls; the
// rest heights come from the STL files' bounds, so nothing starts in or above the table, and the
// table top collides as a plane (several contacts per mesh: nothing rocks or slides).
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::samples {

inline constexpr double kTableZ = 0.8;               // table top height, metres
inline constexpr double kGripSiteBelowBase = 0.055;  // grip site offset below gripperK_base
inline constexpr double kFingerMaxOpening = 0.04;    // per finger, metres
inline constexpr int kImageSize = 128;               // offscreen width = height

enum class EntityKind { kObject, kFixture };

struct EntitySpec {
  std::string name;      // e.g. red_cube_1; root body = name + "_main"
  std::string category;  // BDDL type, e.g. red_cube
  EntityKind kind = EntityKind::kObject;
  bool relevant = false;  // instruction-relevant (goal mask member)
  std::string arm;        // designated arm for bimanual tasks: "left", "right" or ""
};

struct SceneOptions {
  // robosuite's `models/assets` folder (robots/panda/meshes/..., grippers/meshes/..., mounts/
  // meshes/...); relative paths are taken from the current directory. Only carry_occlude reads it.
  std::string mesh_assets_dir = "../shared/datasets/robosuite-lift/assets";
};

struct Scene {
  std::string task;         // pick_place | open_drawer | bimanual_insert | carry_occlude
  std::string instruction;  // natural-language instruction
  std::string bddl_file_name;
  std::string bddl;  // BDDL problem text
  std::string xml;   // MJCF
  int num_arms = 1;
  // Entities: relevant ones first in instruction order, then distractors and fixtures.
  std::vector<EntitySpec> entities;
  // Named key points (world, metres) the scripted demonstrations use: object centres, the
  // drawer handle, rack slots.
  std::map<std::string, std::array<double, 3>> points;
  // Named scalars the scripted demonstrations use (radians, metres), e.g. carry_occlude's
  // `carry_turn_rad`, drawn from the seed like the placements.
  std::map<std::string, double> values;
};

// The tasks of the default sample world in their canonical order (built-in geometry only).
const std::vector<std::string>& AllTasks();
// Every task BuildScene knows: AllTasks() then the ones that need SceneOptions::mesh_assets_dir.
const std::vector<std::string>& KnownTasks();

// The robosuite asset files carry_occlude reads, relative to SceneOptions::mesh_assets_dir.
const std::vector<std::string>& CarryOccludeMeshFiles();

// Builds a task's scene; initial placements are drawn from `seed` (deterministic on every
// platform: mt19937_64 with our own uniform mapping). A missing or unreadable mesh file is
// InvalidInput naming the file.
[[nodiscard]] StatusOr<Scene> BuildScene(const std::string& task, uint64_t seed,
                                         const SceneOptions& options = {});

// Arm names by index: 0 = "right", 1 = "left".
std::string ArmName(int arm);
std::string GripperPrefix(int arm);  // gripper0 / gripper1
std::string RobotPrefix(int arm);    // robot0 / robot1

}  // namespace giftprep::samples

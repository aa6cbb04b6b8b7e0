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

struct Scene {
  std::string task;         // pick_place | open_drawer | bimanual_insert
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
};

// The tasks in their canonical order.
const std::vector<std::string>& AllTasks();

// Builds a task's scene; initial placements are drawn from `seed` (deterministic on every
// platform: mt19937_64 with our own uniform mapping).
[[nodiscard]] StatusOr<Scene> BuildScene(const std::string& task, uint64_t seed);

// Arm names by index: 0 = "right", 1 = "left".
std::string ArmName(int arm);
std::string GripperPrefix(int arm);  // gripper0 / gripper1
std::string RobotPrefix(int arm);    // robot0 / robot1

}  // namespace giftprep::samples

// Scripted demonstrations of the sample world, simulated with mj_step and recorded at 20 Hz.
//
// Actions: per arm 7 values [dx, dy, dz, droll, dpitch, dyaw, gripper]: the change of the
// commanded grip-site target in metres / radians for this control step (roll and pitch are
// always 0: the floating gripper has only a yaw hinge) and the gripper command in [-1, 1]
// (-1 fully open, +1 fully closed, as robosuite). Bimanual actions are [right(7), left(7)].
// `states` rows are [time, qpos..., qvel...] taken BEFORE the action of the same row.
//
// Grasping: fingers close physically (position actuators, friction, condim 4); once both pads
// touch a free object while the gripper is commanded closed, the object is latched: before each
// physics substep its free joint is set to follow the grip site with the relative pose of the
// moment of grasp (a kinematic attachment, chosen over a weld constraint because an equality
// constraint is not part of qpos and would not replay). Opening the gripper releases it. The
// drawer is pulled physically (the rear finger pushes the handle bar).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "samples/sim/scene.h"
#include "stages/replay/render.h"

namespace giftprep::samples {

// The replay stage's renderer, under the samples' names (demos, RGB-D export and their tests).
using replay::CameraModel;
using replay::GetCameraModel;
using replay::RenderedView;
using replay::Renderer;
using replay::RenderRequest;

inline constexpr double kControlDt = 0.05;  // 20 Hz
inline constexpr int kSubsteps = 25;        // physics timestep 0.002 s

struct DemoOptions {
  int index = 0;
  bool scripted_failure = false;  // release too early
  bool render = true;             // record RGB images and goal masks
};

// Row-major arrays; T = number of frames, A = arms, E = scene entities.
struct DemoRecord {
  int index = 0;
  bool scripted_failure = false;
  bool success = false;  // computed from the final state
  int num_frames = 0;
  int num_arms = 1;
  int state_dim = 0;                    // 1 + nq + nv
  std::string model_file;               // XML from mj_saveLastXML
  std::vector<std::string> qpos_names;  // joint name per qpos block start (debug/metadata)
  std::vector<double> actions;          // [T, 7A]
  std::vector<double> states;           // [T, 1 + nq + nv]
  std::vector<uint8_t> rewards;         // [T] 1 where the success predicate holds
  std::vector<uint8_t> dones;           // [T] 1 on the last frame
  std::vector<uint8_t> noop;            // [T] 1 where the action is a no-op
  std::vector<double> robot_states;     // [T, 9A] finger qpos (2), ee pos (3), ee quat xyzw (4)
  std::vector<double> ee_pos;           // [T, 3A]
  std::vector<double> ee_ori;           // [T, 3A] axis-angle
  std::vector<double> ee_quat_xyzw;     // [T, 4A]
  std::vector<double> gripper_states;   // [T, 2A]
  std::vector<double> joint_states;     // [T, 4A] slide x, y, z, yaw
  // Ground truth.
  std::vector<double> world_from_entity;  // [T, E, 7] root body pos + quat wxyz
  std::vector<double> world_from_ee;      // [T, A, 7] grip site pos + quat wxyz
  std::vector<double> closure;            // [T, A] 0 open .. 1 closed (finger travel)
  std::vector<uint8_t> contact;           // [T, A, E] gripper geom touches entity geom
  std::vector<double> articulation;       // [T] drawer opening (m) for open_drawer, else empty
  std::string first_contact;              // first instruction-relevant entity touched, "" = none
  int first_contact_frame = -1;
  int first_contact_arm = -1;
  // Images, upright [T, H, W, 3]; eye_in_hand per arm.
  int image_size = 0;
  std::vector<uint8_t> agentview_rgb;
  std::vector<std::vector<uint8_t>> eye_in_hand_rgb;
  // True goal masks per view (views = agentview, robot0_eye_in_hand[, robot1_eye_in_hand]),
  // upright [T, H, W], 1 where the pixel shows an instruction-relevant entity's geom.
  std::vector<std::string> views;
  std::vector<std::vector<uint8_t>> goal_masks;
  // Camera models: intrinsics per view and cam_from_world per frame [T, V, 12]
  // (row-major R (9) then t (3), OpenCV axes).
  std::vector<CameraModel> cameras;  // at frame 0
  std::vector<double> cam_from_world;
};

// Simulates one scripted demonstration of `scene`.
[[nodiscard]] StatusOr<DemoRecord> RunDemo(const Scene& scene, const DemoOptions& options);

// Writes `text` to a temporary file, loads it with mj_loadXML and returns the XML that
// mj_saveLastXML produces for it (what robosuite/LIBERO store as `model_file`).
[[nodiscard]] StatusOr<std::string> CanonicalModelXml(const std::string& text);

}  // namespace giftprep::samples

// Writers of the HDF5 layouts users have: the LIBERO released layout (images stored
// bottom-up, "opengl"), the robomimic layout (upright images) and robosuite's raw collection
// layout (states, actions, model_file). String attributes are variable-length UTF-8 scalars, as
// h5py writes them. Object timestamps are off, so a file is a pure function of its content.
// Each file is written under a temporary name and renamed into place; a failed write leaves
// nothing behind.
#pragma once

#include <string>
#include <vector>

#include "pipeline/status.h"
#include "samples/sim/demo.h"
#include "samples/sim/scene.h"

namespace giftprep::samples {

// `scene` supplies the task-level attributes (instruction, BDDL); each demo carries its own
// model_file. LIBERO demos are `data/demo_0`, `data/demo_1`, ...
[[nodiscard]] Status WriteLiberoHdf5(const std::string& path, const Scene& scene,
                                     const std::vector<DemoRecord>& demos);
// robomimic: `data/demo_0`, ...; obs keys `agentview_image`, `robot0_eye_in_hand_image`,
// `robot0_eef_pos`, `robot0_eef_quat` (xyzw), `robot0_gripper_qpos`, `robot0_joint_pos`
// (and `robot1_*` for the left arm of bimanual tasks).
[[nodiscard]] Status WriteRobomimicHdf5(const std::string& path, const Scene& scene,
                                        const std::vector<DemoRecord>& demos);
// robosuite raw collection: `data/demo_1`, ... with `states`, `actions`, attr `model_file`.
[[nodiscard]] Status WriteRobosuiteHdf5(const std::string& path, const Scene& scene,
                                        const std::vector<DemoRecord>& demos);

// The JSON strings stored in the attributes (also used by tests).
std::string LiberoProblemInfo(const Scene& scene);
std::string EnvArgs(const Scene& scene);

}  // namespace giftprep::samples

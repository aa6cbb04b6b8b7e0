// object_poses stage: per episode, object poses from masked depth with the estimator of
// estimator.h. Recordings (ingest, `poses_from: object_poses`) always need it: their artifact has
// no object poses, and affordance reads them from here. Simulation episodes have privileged poses;
// with `object_poses.mode: estimate` the same estimator runs on the rendered depth and its error
// against the privileged poses is reported (affordance keeps the privileged ones).
// Output: object_poses/<episode>/poses.safetensors + poses.json (schemas/object_poses).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace giftprep::object_poses {

// 3: timings moved from poses.json to the run log.
inline constexpr int kObjectPosesCodeVersion = 3;

std::unique_ptr<Stage> MakeObjectPosesStage();

}  // namespace giftprep::object_poses

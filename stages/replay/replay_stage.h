// The replay stage: each simulation demo becomes an episode artifact.
// For every kept frame the recorded state [time, qpos, qvel] is set and mj_forward runs (no
// re-simulation); every configured camera is rendered headless (RGB, linear depth in metres,
// instance ids); privileged entity and end-effector poses, gripper closure and contacts are read.
// The artifact format is documented in schemas/episode/README.md.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/replay_options.h"

namespace giftprep::replay {

// 2: source.path relative to the workspace; 3: MuJoCo 3, the replaying and recording MuJoCo
// versions and the GL renderer recorded; 4: episode.json version 2 (the typed EpisodeDoc); 5: the
// source's actions of the kept frames in frames.safetensors; 6: fixture regions the instruction
// names are entities of their own (part_of, mask_rule); RGB drawn with the model's multisampling,
// as robosuite and LIBERO draw their observations; stored-image offset 1 now means stored image
// k shows states[k+1] (LIBERO's obs, recorded after the step); 7: a models/assets path prefers the
// asset root of its own package (robosuite / robocasa).
inline constexpr int kReplayCodeVersion = 7;

std::unique_ptr<Stage> MakeReplayStage();

// How replay loads the model of `episode`'s source: its `asset_roots` against the workspace (the
// HDF5 file's folder when none is given), `missing_assets`, and replay's size limit.
ModelLoadOptions ReplayModelLoadOptions(const EpisodeRef& episode);

}  // namespace giftprep::replay

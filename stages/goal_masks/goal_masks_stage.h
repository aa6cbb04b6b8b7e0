// The goal_masks stage: per view, the union of the
// instruction-relevant entities' visible pixels, at full resolution and area-downsampled to the
// decoder grid (soft u8 = round(255·fraction), plus an optional binary mask at a threshold that
// is recorded in the metadata). Reads the replay stage's episode artifact (schemas/episode);
// writes goal_masks.safetensors and goal_masks.json (schemas/goal_masks/README.md).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace giftprep::goal_masks {

inline constexpr int kGoalMasksCodeVersion = 1;

std::unique_ptr<Stage> MakeGoalMasksStage();

}  // namespace giftprep::goal_masks

// The affordance stage: per frame, K slots of 20-D object-centric
// tokens with a validity mask, from the episode artifact's privileged poses (schemas/episode).
// Format: schemas/affordance/README.md. The dataset stage affordance_stats aggregates the mean
// and std of the translation channels for trainers that normalise.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace giftprep::affordance {

inline constexpr int kAffordanceCodeVersion = 2;

std::unique_ptr<Stage> MakeAffordanceStage();
std::unique_ptr<Stage> MakeAffordanceStatsStage();

}  // namespace giftprep::affordance

// Registers the stages shipped in the `giftprep` binary. Each stage lives in stages/<name>/ and is
// added here as it lands (replay, ingest, goal_masks, object_poses, affordance, teacher_features,
// cache, report).
#pragma once

#include "pipeline/registry.h"

namespace giftprep {

[[nodiscard]] Status RegisterBuiltinStages(Registry& registry);

}  // namespace giftprep

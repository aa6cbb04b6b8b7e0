// The `goal_masks:` section of giftprep.yaml: the decoder grid and the optional binary
// threshold. Each field is declared once in goal_masks_options.cc (pipeline/options.h): schema,
// defaults and parse come from there.
#pragma once

#include <nlohmann/json.hpp>

#include "pipeline/status.h"

namespace giftprep::goal_masks {

struct GoalMasksOptions {
  int grid_height = 16;  // decoder grid rows (16: PaliGemma / OpenVLA at 224; 8: Qwen3-VL)
  int grid_width = 16;
  double binary_threshold = 0;  // > 0: also store grid_binary = fraction >= threshold
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json GoalMasksOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them. No rule relates two
// fields here (the grid against a camera's size is checked per episode).
[[nodiscard]] StatusOr<GoalMasksOptions> ParseGoalMasksOptions(const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json GoalMasksOptionsJson(const GoalMasksOptions& options);

}  // namespace giftprep::goal_masks

#include "stages/goal_masks/goal_masks_options.h"

#include "pipeline/options.h"

namespace giftprep::goal_masks {
namespace {

using nlohmann::json;
using options::FieldTable;

FieldTable<GoalMasksOptions> MakeTable() {
  FieldTable<GoalMasksOptions> t("goal_masks",
                                 "Goal masks: the instruction-relevant entities' pixels per view.");
  t.Field("grid_height", &GoalMasksOptions::grid_height,
          {.doc = "Decoder grid rows (16: PaliGemma / OpenVLA at 224; 8: Qwen3-VL).",
           .min = 1,
           .max = 1024});
  t.Field("grid_width", &GoalMasksOptions::grid_width, {.min = 1, .max = 1024});
  t.Field("binary_threshold", &GoalMasksOptions::binary_threshold,
          {.doc = "> 0: also store grid_binary = fraction >= threshold.",
           .min = 0,
           .max = 1,
           .integer_default = true});
  return t;
}

const FieldTable<GoalMasksOptions>& Table() {
  static const FieldTable<GoalMasksOptions> kTable = MakeTable();
  return kTable;
}

}  // namespace

json GoalMasksOptionsSchema() { return Table().Schema(); }

StatusOr<GoalMasksOptions> ParseGoalMasksOptions(const json& section) {
  return Table().Parse(section);
}

json GoalMasksOptionsJson(const GoalMasksOptions& options) { return Table().ToJson(options); }

}  // namespace giftprep::goal_masks

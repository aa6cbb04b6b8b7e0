// The `affordance:` section of giftprep.yaml: slot count, rotation layout, the anchor's grasp
// distance and overrides, and the closure hysteresis thresholds. Each field is declared once in
// affordance_options.cc (pipeline/options.h): schema, defaults and parse come from there.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/status.h"
#include "stages/affordance/tokens.h"

namespace giftprep::affordance {

struct AffordanceOptions {
  int slots = 4;  // K slots per frame
  Rot6dLayout rotation_layout = Rot6dLayout::kColumns;
  // An anchor without recorded contacts: a gripper closing within this distance of it.
  double grasp_distance_m = 0.05;
  std::map<std::string, std::string> anchor_overrides;  // episode-id glob -> anchor entity
  // Binary closure with hysteresis: each signal has a lower and an upper threshold, and keeps
  // its state between them.
  struct Closure {
    double command_close_above = 0.5;  // recorded gripper command
    // 0, not -0.5: a partly open command (the samples' -0.25 on the drawer handle, a policy's
    // hesitant output) releases; [0, close_above] keeps the state.
    double command_open_below = 0.0;
    double travel_close_above = 0.6;  // finger travel, where there is no command
    double travel_open_below = 0.4;
    double hand_closed_below_m = 0.03;  // dexterous hand: thumb-index fingertip distance
    double hand_open_above_m = 0.05;
  } closure;

  // The rules that relate two fields (each lower threshold at most its upper one).
  [[nodiscard]] Status Validate() const;
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json AffordanceOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them, then Validate().
[[nodiscard]] StatusOr<AffordanceOptions> ParseAffordanceOptions(const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json AffordanceOptionsJson(const AffordanceOptions& options);

}  // namespace giftprep::affordance

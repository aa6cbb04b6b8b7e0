#include "stages/affordance/affordance_options.h"

#include "pipeline/options.h"

namespace giftprep::affordance {
namespace {

using nlohmann::json;
using options::FieldTable;
using Closure = AffordanceOptions::Closure;

FieldTable<AffordanceOptions> MakeTable() {
  FieldTable<AffordanceOptions> t("affordance", "Affordance tokens.");
  t.Field("slots", &AffordanceOptions::slots,
          {.doc = "K slots per frame (bimanual tasks: 5).", .min = 1, .max = 16});
  const auto named = [](Rot6dLayout l) { return std::pair{std::string(Rot6dLayoutName(l)), l}; };
  t.Choice("rotation_layout", &AffordanceOptions::rotation_layout,
           {named(Rot6dLayout::kColumns), named(Rot6dLayout::kColumnsInterleaved),
            named(Rot6dLayout::kRows)},
           {.doc = "6-D rotation layout, recorded in the metadata."});
  t.Field(
      "grasp_distance", &AffordanceOptions::grasp_distance_m,
      {.doc = "Anchor without contacts: a gripper closing within this distance (m).", .above = 0});
  t.Field("anchor_overrides", &AffordanceOptions::anchor_overrides,
          {.doc = "Episode-id glob -> anchor entity, e.g. {\"libero/pick_place/*\": "
                  "red_cube_1}."});
  const auto closure = [](auto member) {
    return [member](auto& o) -> auto& { return o.closure.*member; };
  };
  t.Field("closure.command_close_above", closure(&Closure::command_close_above),
          {.doc = "gripper command hysteresis: closes above"});
  t.Field("closure.command_open_below", closure(&Closure::command_open_below),
          {.doc = "opens below"});
  t.Field("closure.travel_close_above", closure(&Closure::travel_close_above),
          {.doc = "finger travel (no command): closes above"});
  t.Field("closure.travel_open_below", closure(&Closure::travel_open_below),
          {.doc = "opens below"});
  t.Field("closure.hand_closed_below", closure(&Closure::hand_closed_below_m),
          {.doc = "dexterous hand: closed when the thumb-index distance (m) is below"});
  t.Field("closure.hand_open_above", closure(&Closure::hand_open_above_m),
          {.doc = "open when it is above"});
  return t;
}

const FieldTable<AffordanceOptions>& Table() {
  static const FieldTable<AffordanceOptions> kTable = MakeTable();
  return kTable;
}

}  // namespace

Status AffordanceOptions::Validate() const {
  const std::string c = "affordance.closure.";
  GP_RETURN_IF_ERROR(options::CheckAtMost(c + "command_open_below", closure.command_open_below,
                                          c + "command_close_above", closure.command_close_above));
  GP_RETURN_IF_ERROR(options::CheckAtMost(c + "travel_open_below", closure.travel_open_below,
                                          c + "travel_close_above", closure.travel_close_above));
  return options::CheckAtMost(c + "hand_closed_below", closure.hand_closed_below_m,
                              c + "hand_open_above", closure.hand_open_above_m);
}

json AffordanceOptionsSchema() { return Table().Schema(); }

StatusOr<AffordanceOptions> ParseAffordanceOptions(const json& section) {
  GP_ASSIGN_OR_RETURN(AffordanceOptions o, Table().Parse(section));
  GP_RETURN_IF_ERROR(o.Validate());
  return o;
}

json AffordanceOptionsJson(const AffordanceOptions& options) { return Table().ToJson(options); }

}  // namespace giftprep::affordance

// RoboCasa's per-episode metadata (`ep_meta`: the HDF5 demo attribute of that name, or
// extras/episode_XXXXXX/ep_meta.json of a RoboCasa365 folder) as what replay needs of it: the
// instruction, the task entities and the cameras RoboCasa places on the robot.
//
// Decisions (RoboCasa writes these keys in Kitchen.get_ep_meta):
// - Instruction: `lang`. Leftover `{name}` / `{name_lang}` placeholders, which some datasets keep,
//   are resolved from `object_cfgs` as RoboCasa's playback does: both become the object's
//   language name, its `info.cat` with '_' read as ' ' and RoboCasa's special cases ("kettle
//   electric" -> "electric kettle", ...). A placeholder no object resolves is kept, with a
//   warning.
// - Entities, in this order: the target `obj`, then the task's other objects (`obj_container`,
//   ...) and the fixtures `fixture_refs` names (instruction-relevant), then the distractors
//   (`distr_*`, which RoboCasa names so; not relevant), then the other fixtures of `fixtures`
//   (not relevant). An object's root body is `<name>_main`, which the entity naming rule already
//   takes; a fixture keeps its name. A source entry's `entities` list overrides this rule.
// - Bounds: at most 4096 objects, 256 cameras, 32 levels of nesting.
// - Cameras: every `cam_configs` entry {pos, quat (w x y z), parent_body?, camera_attribs?}, in
//   name order, placed as RoboCasa's Kitchen.edit_model_xml does (model_loader.h).
// Every error names `origin` and the key, e.g.
//   "ep_meta.json: cam_configs.robot0_eye_in_hand.quat: expected 4 numbers".
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/entities.h"
#include "stages/replay/model_loader.h"

namespace giftprep::replay {

struct RoboCasaEpisodeMeta {
  std::string instruction;
  std::vector<EntitySpec> entities;
  std::vector<CameraPlacement> cameras;
  std::vector<std::string> warnings;
};

// The language name RoboCasa gives an object category ("kettle_electric" -> "electric kettle").
std::string RoboCasaObjectLang(const std::string& category);

// What `inspect` shows of an episode's metadata: its instruction, objects and fixtures (name,
// category, relevant) and camera configs (name, parent_body).
nlohmann::json DescribeRoboCasaEpMeta(const RoboCasaEpisodeMeta& meta);

// Parses `ep_meta` (JSON text). `origin` names where it came from in errors.
[[nodiscard]] StatusOr<RoboCasaEpisodeMeta> ParseRoboCasaEpMeta(std::string_view text,
                                                                const std::string& origin);

}  // namespace giftprep::replay

// Entities of a replayed scene: which model geoms belong to which task entity,
// and the end effectors. MuJoCo stays in entities.cc.
//
// Naming rules (LIBERO / robosuite, ../shared/datasets/README.md): object `X` is root body
// `X_main` (geoms `X_g0`, ...); fixtures keep their internal names under the prefix
// (`wooden_cabinet_1_top_level`). A body belongs to entity X when its name is `X`, `X_main` or
// starts with `X_` (the longest matching X wins, so `plate_10` is not `plate_1`); otherwise it
// belongs to its parent's entity. A geom belongs to its body's entity, or, in a body of none, to
// the entity its own name matches. An end effector `gripperK` owns the bodies named `gripperK_*`
// and their descendants.
//
// A fixture region an instruction names (BDDL `wooden_cabinet_1_top_region`) is its own entity,
// so that its mask is the part of the fixture the region names, by the first rule that applies:
//   site_body: the model has a site of the region's name on a named body (not the world) that,
//              with the bodies fixed to it (descendants with no joint between), has geoms. The
//              region entity is the geoms of those bodies, posed by the site's body. LIBERO's
//              drawer regions sit on the drawer `wooden_cabinet_1_cabinet_top`; a frame region
//              (`top_side`, on `wooden_cabinet_1_base`) leaves out the drawers, which slide on
//              joints; the stove's `cook_region` is on `flat_stove_1_burner`, whose plate is a
//              fixed child body; a table region's site is on the arena's body `table`, so the
//              table is its mask.
//   fixture:   otherwise (no such site, or one on the world body, an unnamed body or bodies
//              without geoms): the whole fixture stands for the region; the entity is the fixture
//              (by its own name, at the region's place in the order) and the fixture's own entry
//              is folded into it.
// A region that takes the same part as an earlier one is folded into that one, with a warning.
// The rule used, with the site and body, is kept in EntitySpec::mask_rule.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/bddl.h"

struct mjModel_;

namespace giftprep::replay {

struct EntitySpec {
  std::string name;
  std::string kind;  // "object" | "fixture" | "end_effector"
  std::string category;
  bool relevant = false;  // instruction-relevant
  std::string arm;        // designated arm ("left" / "right"), "" when not designated
  // A fixture region (see above): its site name in the model and the fixture it is on; "" else.
  std::string region_site;
  std::string part_of;
  // How the entity's pixels were chosen, for region entities ("site_body: ..." / "fixture: ...");
  // set by IndexEntities.
  std::string mask_rule;
};

struct EndEffectorSpec {
  std::string name;  // e.g. gripper0; also the body-name prefix of its geoms
  std::string site;  // grip site: world_from_ee
  std::vector<std::string> finger_joints;
  std::string arm;  // "right" | "left"
  // Dexterous hands: the thumb and index fingertip sites, whose distance gives the closure in
  // the affordance stage ("" = a parallel gripper).
  std::string thumb_site;
  std::string index_site;
};

// Objects of interest first (in the BDDL's order), then the other objects, then fixtures.
std::vector<EntitySpec> EntitiesFromBddl(const BddlTask& task);
// An explicit list (sources without BDDL, e.g. robosuite Lift: `cube`): objects, all relevant.
std::vector<EntitySpec> EntitiesFromList(const std::vector<std::string>& names);

// The bodies that move freely (own a free joint), "_main" dropped as an entity name would have
// it ("cube_main" -> "cube"), in model order: the candidate entities of a source without BDDL.
std::vector<std::string> FreeBodyNames(const mjModel_* model);

// `gripperK_grip_site` for every K the model has, with `gripperK_finger_joint1/2`; arm 0 is
// "right" (a single arm is "right"), arm 1 "left". robosuite 1.5 names a gripper per arm,
// `gripperK_right` / `gripperK_left` (arm "right" / "left"); a Fourier hand among them gets its
// thumb and index sites (`<prefix>_site_R_thumb_distal_link`, `..._R_index_intermediate_link`).
// A hand has no `_finger_joint1/2`: its closure comes from the thumb-index distance.
std::vector<EndEffectorSpec> DefaultEndEffectors(const mjModel_* model);

struct FingerJoint {
  int qpos_address = -1;
  double closed = 0;  // the range end nearer zero travel
  double open = 0;    // the other end
};

struct EntityIndex {
  // Scene entities then one entity per end effector; instance id = index + 1.
  std::vector<EntitySpec> entities;
  std::vector<int> pose_body;    // per scene entity: the body whose pose is world_from_entity
  std::vector<int> geom_entity;  // per model geom: entity index or -1
  std::vector<EndEffectorSpec> end_effectors;
  std::vector<int> ee_entity;  // per end effector: its entity index
  std::vector<int> ee_site;
  std::vector<std::vector<FingerJoint>> ee_fingers;
  std::vector<std::array<int, 2>> ee_fingertips;  // thumb, index site ids; -1 = none
  std::vector<std::string> warnings;              // entities dropped because the model lacks them
  size_t num_scene_entities = 0;
};

// Resolves the names against the model. A relevant entity or an end effector the model lacks is
// an error naming `label` and the missing name; an irrelevant entity without bodies is dropped
// with a warning. A finger joint must be a slide or hinge joint with a range.
[[nodiscard]] StatusOr<EntityIndex> IndexEntities(const mjModel_* model,
                                                  std::vector<EntitySpec> entities,
                                                  std::vector<EndEffectorSpec> end_effectors,
                                                  const std::string& label);

// 0 open .. 1 closed: one minus the mean finger travel fraction from the closed end; NaN (unknown)
// for an end effector without finger joints.
double Closure(const std::vector<FingerJoint>& fingers, const double* qpos);

}  // namespace giftprep::replay

// The affordance stage's steps, as pure functions of plain inputs: binary closure, anchor
// selection, slot assignment and the tokens. The stage reads the episode artifact, calls them
// in this order and writes what they return.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/status.h"
#include "stages/affordance/affordance_options.h"
#include "stages/affordance/tokens.h"
#include "stages/episode/episode_doc.h"

namespace giftprep::affordance {

// Hysteresis thresholds of the binary closure: each signal closes above / opens below.
using ClosureThresholds = AffordanceOptions::Closure;

// Per-frame signals of one episode: T frames, E scene entities, A end effectors.
struct EpisodeMotion {
  size_t T = 0, E = 0, A = 0;
  std::vector<double> world_from_entity;  // [T,E,7] x y z qw qx qy qz
  std::vector<double> world_from_ee;      // [T,A,7]
  // [T,E,A] end effector to the entity's estimated surface (m), NaN where unknown; empty when
  // the poses are not estimated.
  std::vector<float> ee_surface_distance_m;
  std::vector<float> finger_travel;         // [T,A] 0 open .. 1 closed
  std::vector<float> gripper_command;       // [T,A], NaN when not recorded
  std::vector<float> fingertip_distance_m;  // [T,A], NaN for parallel grippers
};

// Binary closure with hysteresis: closes above `close_above`, opens below `open_below`, else
// keeps the previous state (open before the first frame).
std::vector<uint8_t> Hysteresis(const std::vector<float>& signal, double close_above,
                                double open_below);

struct BinaryClosure {
  std::vector<std::vector<uint8_t>> closed;  // [A][T]
  // Per end effector: fingertip_distance (dexterous hand), gripper_command (where recorded:
  // finger travel cannot tell a half-open gripper from one closed on a cube), finger_travel, or
  // none (a tool without fingers or command: never closed).
  std::vector<std::string> from;
};
BinaryClosure BinarizeClosure(const EpisodeMotion& motion, const ClosureThresholds& thresholds);

struct Anchor {
  int entity = -1;   // scene entity index; -1: the world (a scene without objects)
  int frame = -1;    // the grasp or first contact; -1 when none
  std::string from;  // override <glob> / role_hint / first_contact / grasp_proximity / none: ...
};
// The anchor entity: an override whose glob matches `episode_id` (first match in the given
// order), a recording's role hint "anchor", the first contact, the nearest relevant entity at
// the first grasp within `grasp_distance_m`, else the first relevant entity. A scene without
// entities (robosuite Wipe) has the world as its anchor: entity -1, from "world: ...".
[[nodiscard]] StatusOr<Anchor> SelectAnchor(
    const episode::EpisodeDoc& doc, const std::string& episode_id,
    const std::vector<std::pair<std::string, std::string>>& anchor_overrides,
    const EpisodeMotion& motion, const BinaryClosure& closure, double grasp_distance_m);

struct Slot {
  int role = kPadding;
  int entity = -1;  // scene entity index (object slots)
  int ee = -1;      // end effector index: e(k) of an object slot, or the slot's own
  std::string name;
};
// Slots in order: the anchor, other relevant entities in instruction order, end effectors
// (left, then right); at most `K`, keeping room for the end effectors. With the world as the
// anchor (-1), slot 0 is padding: slot 0 always means the anchor.
std::vector<Slot> AssignSlots(const episode::EpisodeDoc& doc, const EpisodeMotion& motion,
                              int anchor, size_t K);

// Channels whose dataset statistics are kept: p(k|a) and p(e(k)|k).
inline constexpr int kStatChannels[] = {1, 2, 3, 10, 11, 12};

struct EpisodeTokens {
  std::vector<float> tokens;            // [T,K,kTokenWidth]
  std::vector<uint8_t> valid;           // [T,K]
  std::vector<uint8_t> closure_binary;  // [T,A]
  double sums[6] = {};                  // over kStatChannels of every valid slot
  double sum_squares[6] = {};
  size_t count = 0;
};
EpisodeTokens ComputeTokens(const EpisodeMotion& motion, const BinaryClosure& closure,
                            const std::vector<Slot>& slots, int anchor, size_t K,
                            Rot6dLayout layout);

}  // namespace giftprep::affordance

#include "stages/affordance/annotate.h"

#include <fnmatch.h>

#include <algorithm>
#include <cmath>

#include "stages/episode/pose.h"

namespace giftprep::affordance {

namespace {

Eigen::Vector3d Position(const std::vector<double>& poses, size_t index) {
  return Eigen::Vector3d(&poses[index * 7]);
}

// The first frame a gripper closes within `grasp_distance_m` of one of `candidates` (its
// surface where object_poses measured it, else its origin): {entity, frame}, or {-1, -1}.
std::pair<int, int> FirstGrasp(const EpisodeMotion& m, const BinaryClosure& closure,
                               const std::vector<int>& candidates, double grasp_distance_m) {
  for (size_t t = 0; t < m.T; ++t) {
    double best = grasp_distance_m;
    int found = -1;
    for (size_t a = 0; a < m.A; ++a) {
      if (!closure.closed[a][t] || (t > 0 && closure.closed[a][t - 1])) continue;
      const Eigen::Vector3d p = Position(m.world_from_ee, t * m.A + a);
      for (int e : candidates) {
        const auto eu = static_cast<size_t>(e);
        const double origin = (Position(m.world_from_entity, t * m.E + eu) - p).norm();
        const float surface = m.ee_surface_distance_m.empty()
                                  ? std::nanf("")
                                  : m.ee_surface_distance_m[(t * m.E + eu) * m.A + a];
        // The nearer of the two: a gripper inside a thick object is near its origin.
        const double dist =
            std::isfinite(surface) && !(origin < surface) ? static_cast<double>(surface) : origin;
        if (dist <= best) best = dist, found = e;
      }
    }
    if (found >= 0) return {found, static_cast<int>(t)};
  }
  return {-1, -1};
}

std::vector<int> RelevantEntities(const episode::EpisodeDoc& doc) {
  std::vector<int> relevant;
  for (size_t e = 0; e < doc.NumSceneEntities(); ++e) {
    if (doc.entities[e].relevant) relevant.push_back(static_cast<int>(e));
  }
  return relevant;
}

int EndEffectorRole(const episode::EndEffectorDoc& ee) {
  return ee.arm == "left" ? kLeftEndEffector : kRightEndEffector;
}

// e(k): the designated arm's end effector, else the one that touched it first, else the only
// one, else the nearest at the first frame.
int AssociatedEndEffector(const episode::EpisodeDoc& doc, const EpisodeMotion& m, int e) {
  const episode::EntityDoc& entity = doc.entities[static_cast<size_t>(e)];
  for (size_t a = 0; a < m.A && !entity.arm.empty(); ++a) {
    if (doc.end_effectors[a].arm == entity.arm) return static_cast<int>(a);
  }
  if (entity.first_contact) {
    const int a = doc.EndEffectorIndex(entity.first_contact->end_effector);
    if (a >= 0) return a;
  }
  if (m.A == 1 || m.T == 0) return 0;
  int best = 0;
  double best_d = 1e300;
  for (size_t a = 0; a < m.A; ++a) {
    const double dist =
        (Position(m.world_from_entity, static_cast<size_t>(e)) - Position(m.world_from_ee, a))
            .norm();
    if (dist < best_d) best_d = dist, best = static_cast<int>(a);
  }
  return best;
}

}  // namespace

std::vector<uint8_t> Hysteresis(const std::vector<float>& signal, double close_above,
                                double open_below) {
  std::vector<uint8_t> out(signal.size());
  uint8_t state = 0;
  for (size_t i = 0; i < signal.size(); ++i) {
    if (signal[i] > close_above) state = 1;
    if (signal[i] < open_below) state = 0;
    out[i] = state;
  }
  return out;
}

BinaryClosure BinarizeClosure(const EpisodeMotion& m, const ClosureThresholds& th) {
  BinaryClosure out;
  out.closed.resize(m.A);
  out.from.resize(m.A);
  for (size_t a = 0; a < m.A; ++a) {
    std::vector<float> cmd(m.T);
    std::vector<float> trav(m.T);
    std::vector<float> neg_tip(m.T);
    bool has_command = m.T > 0;
    bool has_tips = m.T > 0;
    bool has_travel = m.T > 0;
    for (size_t t = 0; t < m.T; ++t) {
      cmd[t] = m.gripper_command[t * m.A + a];
      trav[t] = m.finger_travel[t * m.A + a];
      neg_tip[t] = -m.fingertip_distance_m[t * m.A + a];
      has_command = has_command && std::isfinite(cmd[t]);
      has_tips = has_tips && std::isfinite(neg_tip[t]);
      has_travel = has_travel && std::isfinite(trav[t]);
    }
    // A distance closes when it falls: hysteresis on its negation.
    if (has_tips) {
      out.closed[a] = Hysteresis(neg_tip, -th.hand_closed_below_m, -th.hand_open_above_m);
      out.from[a] = "fingertip_distance";
    } else if (has_command) {
      out.closed[a] = Hysteresis(cmd, th.command_close_above, th.command_open_below);
      out.from[a] = "gripper_command";
    } else if (has_travel) {
      out.closed[a] = Hysteresis(trav, th.travel_close_above, th.travel_open_below);
      out.from[a] = "finger_travel";
    } else {
      // No fingers and no command (a tool): nothing says it closes; f stays 0.
      out.closed[a].assign(m.T, 0);
      out.from[a] = "none";
    }
  }
  return out;
}

StatusOr<Anchor> SelectAnchor(
    const episode::EpisodeDoc& doc, const std::string& episode_id,
    const std::vector<std::pair<std::string, std::string>>& anchor_overrides,
    const EpisodeMotion& motion, const BinaryClosure& closure, double grasp_distance_m) {
  Anchor anchor;
  if (doc.NumSceneEntities() == 0) {
    anchor.from = "world: the scene has no objects; tokens are in the world frame";
    return anchor;
  }
  for (const auto& [pattern, name] : anchor_overrides) {
    if (::fnmatch(pattern.c_str(), episode_id.c_str(), 0) != 0) continue;
    anchor.entity = doc.EntityIndex(name);
    if (anchor.entity < 0 || static_cast<size_t>(anchor.entity) >= doc.NumSceneEntities()) {
      return InvalidInput("affordance.anchor_overrides." + pattern + ": '" + name +
                          "' is not an entity of " + episode_id);
    }
    anchor.from = "override " + pattern;
    return anchor;
  }
  // A recording may name its anchor (role hint "anchor"); its frame is its first grasp, if any.
  for (size_t e = 0; e < doc.NumSceneEntities(); ++e) {
    const auto& hints = doc.entities[e].role_hints;
    if (std::find(hints.begin(), hints.end(), "anchor") != hints.end()) {
      anchor.entity = static_cast<int>(e);
    }
    if (anchor.entity >= 0) break;
  }
  if (anchor.entity >= 0) {
    anchor.from = "role_hint";
    anchor.frame = FirstGrasp(motion, closure, {anchor.entity}, grasp_distance_m).second;
    return anchor;
  }
  if (doc.first_contact) {
    anchor.entity = doc.EntityIndex(doc.first_contact->entity);
    anchor.frame = static_cast<int>(doc.first_contact->contact.frame);
    anchor.from = "first_contact";
    if (anchor.entity >= 0 && static_cast<size_t>(anchor.entity) < doc.NumSceneEntities()) {
      return anchor;
    }
  }
  // No contacts recorded: the nearest relevant entity at the first grasp.
  const std::vector<int> relevant = RelevantEntities(doc);
  std::tie(anchor.entity, anchor.frame) = FirstGrasp(motion, closure, relevant, grasp_distance_m);
  if (anchor.entity >= 0) {
    anchor.from = "grasp_proximity";
    return anchor;
  }
  if (!relevant.empty()) {
    anchor.entity = relevant.front();
    anchor.from = "none: first relevant entity";
    return anchor;
  }
  return InvalidInput("no instruction-relevant entity");
}

std::vector<Slot> AssignSlots(const episode::EpisodeDoc& doc, const EpisodeMotion& motion,
                              int anchor, size_t K) {
  const size_t A = motion.A;
  std::vector<size_t> ee_order(A);
  for (size_t a = 0; a < A; ++a) ee_order[a] = a;
  std::stable_sort(ee_order.begin(), ee_order.end(), [&](size_t x, size_t y) {
    return EndEffectorRole(doc.end_effectors[x]) < EndEffectorRole(doc.end_effectors[y]);
  });
  std::vector<Slot> slots;
  const size_t object_capacity = K > A ? K - A : 1;
  const auto& ents = doc.entities;
  if (anchor < 0) {
    slots.push_back({kPadding, -1, -1, ""});
  } else {
    slots.push_back({kAnchor, anchor, AssociatedEndEffector(doc, motion, anchor),
                     ents[static_cast<size_t>(anchor)].name});
  }
  for (int e : RelevantEntities(doc)) {
    if (e == anchor || slots.size() >= object_capacity) continue;
    slots.push_back(
        {kObject, e, AssociatedEndEffector(doc, motion, e), ents[static_cast<size_t>(e)].name});
  }
  for (size_t a : ee_order) {
    if (slots.size() >= K) break;
    slots.push_back({EndEffectorRole(doc.end_effectors[a]), -1, static_cast<int>(a),
                     doc.end_effectors[a].name});
  }
  return slots;
}

EpisodeTokens ComputeTokens(const EpisodeMotion& m, const BinaryClosure& closure,
                            const std::vector<Slot>& slots, int anchor, size_t K,
                            Rot6dLayout layout) {
  const size_t T = m.T;
  const size_t E = m.E;
  const size_t A = m.A;
  EpisodeTokens out;
  out.tokens.assign(T * K * kTokenWidth, 0.0f);
  out.valid.assign(T * K, 0);
  out.closure_binary.resize(T * A);
  for (size_t t = 0; t < T; ++t) {
    const Eigen::Isometry3d world_from_anchor =
        anchor < 0 ? Eigen::Isometry3d::Identity()
                   : episode::PoseFromXyzWxyz(
                         &m.world_from_entity[(t * E + static_cast<size_t>(anchor)) * 7]);
    for (size_t a = 0; a < A; ++a) out.closure_binary[t * A + a] = closure.closed[a][t];
    for (size_t k = 0; k < slots.size(); ++k) {
      const Slot& s = slots[k];
      if (s.role == kPadding) continue;  // zeros, not valid
      const auto ee = static_cast<size_t>(s.ee);
      const Eigen::Isometry3d world_from_ee =
          episode::PoseFromXyzWxyz(&m.world_from_ee[(t * A + ee) * 7]);
      const Token tok =
          s.entity >= 0
              ? ObjectToken(s.role, world_from_anchor,
                            episode::PoseFromXyzWxyz(
                                &m.world_from_entity[(t * E + static_cast<size_t>(s.entity)) * 7]),
                            world_from_ee, layout)
              : EndEffectorToken(s.role, world_from_anchor, world_from_ee, closure.closed[ee][t],
                                 layout);
      std::copy(tok.begin(), tok.end(),
                out.tokens.begin() + static_cast<std::ptrdiff_t>((t * K + k) * kTokenWidth));
      out.valid[t * K + k] = 1;
      for (int c = 0; c < 6; ++c) {
        out.sums[c] += tok[kStatChannels[c]];
        out.sum_squares[c] += static_cast<double>(tok[kStatChannels[c]]) * tok[kStatChannels[c]];
      }
      ++out.count;
    }
  }
  return out;
}

}  // namespace giftprep::affordance

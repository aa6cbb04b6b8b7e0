#include "stages/replay/entities.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <string_view>

namespace giftprep::replay {
namespace {

std::string Name(const mjModel* m, int type, int id) {
  const char* n = mj_id2name(m, type, id);
  return n ? n : "";
}

// Index of the entity whose name `name` matches (longest match), or -1.
int MatchEntity(const std::string& name, const std::vector<std::string>& names) {
  int best = -1;
  size_t best_len = 0;
  for (size_t e = 0; e < names.size(); ++e) {
    const std::string& x = names[e];
    const bool match =
        name == x || name == x + "_main" ||
        (name.size() > x.size() + 1 && name.compare(0, x.size(), x) == 0 && name[x.size()] == '_');
    if (match && x.size() > best_len) {
      best = static_cast<int>(e);
      best_len = x.size();
    }
  }
  return best;
}

// The part of the model a fixture region takes: the body its site is on, with the bodies fixed to
// it (rule site_body in the header), or the whole fixture (body -1, rule fixture).
struct RegionPart {
  int body = -1;
  std::vector<int> bodies;  // `body` and its descendants joined to it without a joint
  std::string rule;
};

// `body` and the descendants that move with it: no joint between them and it (parents have lower
// ids than their children in MuJoCo).
std::vector<int> BodiesFixedTo(const mjModel* m, int body) {
  std::vector<char> fixed(m->nbody, 0);
  fixed[body] = 1;
  std::vector<int> out = {body};
  for (int b = body + 1; b < m->nbody; ++b) {
    if (fixed[m->body_parentid[b]] && m->body_jntnum[b] == 0) {
      fixed[b] = 1;
      out.push_back(b);
    }
  }
  return out;
}

RegionPart WholeFixture(const EntitySpec& region, const std::string& why) {
  return {-1,
          {},
          "fixture: " + why + "; the whole fixture '" + region.part_of + "' stands for the region"};
}

RegionPart ResolveRegion(const mjModel* m, const EntitySpec& region) {
  const std::string& site_name = region.region_site;
  const int site = mj_name2id(m, mjOBJ_SITE, site_name.c_str());
  if (site < 0) return WholeFixture(region, "the model has no site '" + site_name + "'");
  const int body = m->site_bodyid[site];
  const std::string body_name = Name(m, mjOBJ_BODY, body);
  if (body == 0) return WholeFixture(region, "site '" + site_name + "' is on the world body");
  if (body_name.empty()) {
    return WholeFixture(region, "site '" + site_name + "' is on a body without a name");
  }
  RegionPart part{body, BodiesFixedTo(m, body), ""};
  int geoms = 0;
  for (const int b : part.bodies) geoms += m->body_geomnum[b];
  if (geoms == 0) {
    return WholeFixture(region, "site '" + site_name + "' is on body '" + body_name +
                                    "', which has no geoms, nor have the bodies fixed to it");
  }
  part.rule = "site_body: site '" + site_name + "' is on body '" + body_name +
              "'; the mask is the geoms of that body and of the bodies fixed to it";
  return part;
}

// Whether regions `a` and `b` take the same pixels.
bool SamePart(const RegionPart& a, const EntitySpec& a_spec, const RegionPart& b,
              const EntitySpec& b_spec) {
  return a.body >= 0 ? a.body == b.body : b.body < 0 && a_spec.part_of == b_spec.part_of;
}

}  // namespace

std::vector<EntitySpec> EntitiesFromBddl(const BddlTask& task) {
  std::vector<EntitySpec> out;
  std::set<std::string> seen;
  auto category_of = [&](const std::string& name) -> std::pair<std::string, std::string> {
    for (const auto& o : task.objects)
      if (o.name == name) return {"object", o.type};
    for (const auto& f : task.fixtures)
      if (f.name == name) return {"fixture", f.type};
    return {"object", ""};
  };
  for (const auto& interest : task.objects_of_interest) {
    const bool region = interest.kind == "region";
    if (!seen.insert(region ? interest.name : interest.entity).second) continue;
    auto [kind, category] = category_of(interest.entity);
    if (!region) {
      out.push_back({interest.entity, kind, category, true, ""});
      continue;
    }
    EntitySpec part{interest.name, kind, category, true, ""};
    part.region_site = interest.name;
    part.part_of = interest.entity;
    out.push_back(std::move(part));
  }
  for (const auto& o : task.objects) {
    if (seen.insert(o.name).second) out.push_back({o.name, "object", o.type, false, ""});
  }
  for (const auto& f : task.fixtures) {
    if (seen.insert(f.name).second) out.push_back({f.name, "fixture", f.type, false, ""});
  }
  return out;
}

std::vector<EntitySpec> EntitiesFromList(const std::vector<std::string>& names) {
  std::vector<EntitySpec> out;
  out.reserve(names.size());
  for (const auto& n : names) out.push_back({n, "object", "", true, ""});
  return out;
}

std::vector<std::string> FreeBodyNames(const mjModel_* model) {
  const mjModel* m = model;
  std::vector<std::string> out;
  for (int j = 0; j < m->njnt; ++j) {
    if (m->jnt_type[j] != mjJNT_FREE) continue;
    std::string name = Name(m, mjOBJ_BODY, m->jnt_bodyid[j]);
    if (name.ends_with("_main")) name.resize(name.size() - 5);
    if (!name.empty()) out.push_back(std::move(name));
  }
  return out;
}

std::vector<EndEffectorSpec> DefaultEndEffectors(const mjModel_* model) {
  const mjModel* m = model;
  auto has_site = [m](const std::string& name) {
    return mj_name2id(m, mjOBJ_SITE, name.c_str()) >= 0;
  };
  std::vector<EndEffectorSpec> out;
  for (int k = 0; k < 8; ++k) {
    // One gripper per robot arm: `gripperK` (robosuite < 1.5, one arm per robot) or
    // `gripperK_right` / `gripperK_left` (robosuite 1.5, each arm of a robot).
    for (const char* side : {"", "_right", "_left"}) {
      const std::string prefix = "gripper" + std::to_string(k) + side;
      if (!has_site(prefix + "_grip_site")) continue;
      EndEffectorSpec ee;
      ee.name = prefix;
      ee.site = prefix + "_grip_site";
      for (const char* j : {"_finger_joint1", "_finger_joint2"}) {
        if (mj_name2id(m, mjOBJ_JOINT, (prefix + j).c_str()) >= 0)
          ee.finger_joints.push_back(prefix + j);
      }
      // A dexterous hand (robosuite's Fourier hands): the sites on its thumb's distal link and
      // its index finger's intermediate link, R_ or L_ by the hand.
      for (const char* hand : {"R", "L"}) {
        const std::string thumb = prefix + "_site_" + hand + "_thumb_distal_link";
        const std::string index = prefix + "_site_" + hand + "_index_intermediate_link";
        if (has_site(thumb) && has_site(index)) {
          ee.thumb_site = thumb;
          ee.index_site = index;
        }
      }
      // The side names the arm, unless an earlier robot took it (two one-armed robots are both
      // `_right` in robosuite 1.5): then the robot's number does, as for `gripperK`.
      const std::string_view named = side;
      auto taken = [&out](const std::string& arm) {
        return std::any_of(out.begin(), out.end(),
                           [&arm](const EndEffectorSpec& e) { return e.arm == arm; });
      };
      ee.arm = named.empty() ? "" : std::string(named.substr(1));
      if (ee.arm.empty() || taken(ee.arm)) {
        ee.arm = k == 0 ? "right" : k == 1 ? "left" : "arm" + std::to_string(k);
      }
      if (taken(ee.arm)) ee.arm = "arm" + std::to_string(k);
      out.push_back(std::move(ee));
    }
  }
  return out;
}

StatusOr<EntityIndex> IndexEntities(const mjModel_* model, std::vector<EntitySpec> entities,
                                    std::vector<EndEffectorSpec> end_effectors,
                                    const std::string& label) {
  const mjModel* m = model;
  EntityIndex index;
  // Scene entities: keep those with at least one matching body.
  std::vector<std::string> all_names;
  all_names.reserve(entities.size() + end_effectors.size());
  for (const auto& e : entities) all_names.push_back(e.name);
  for (const auto& ee : end_effectors) all_names.push_back(ee.name);
  // Regions: the part each takes. A region that takes the same part as an earlier one, and a
  // fixture whose whole body stands for a region, are folded into that region's entity: their
  // names match nothing, so the fixture's bodies match the region's entry (named after the
  // fixture).
  std::vector<RegionPart> parts(entities.size());
  std::vector<int> folded_into(entities.size(), -1);
  for (size_t e = 0; e < entities.size(); ++e) {
    EntitySpec& spec = entities[e];
    if (spec.region_site.empty()) continue;
    if (spec.part_of.empty()) {
      return InvalidInput(label + ": region '" + spec.name + "' names no fixture it belongs to");
    }
    parts[e] = ResolveRegion(m, spec);
    spec.mask_rule = parts[e].rule;
    for (size_t other = 0; other < e && folded_into[e] < 0; ++other) {
      if (entities[other].region_site.empty() || folded_into[other] >= 0) continue;
      if (!SamePart(parts[e], spec, parts[other], entities[other])) continue;
      folded_into[e] = static_cast<int>(other);
      index.warnings.push_back("region '" + spec.name +
                               "' takes the same part of the model as "
                               "region '" +
                               entities[other].name + "'; folded into it");
    }
    if (folded_into[e] < 0 && parts[e].body < 0) all_names[e] = spec.part_of;
  }
  for (size_t e = 0; e < entities.size(); ++e) {
    if (!entities[e].region_site.empty()) continue;
    for (size_t r = 0; r < entities.size() && folded_into[e] < 0; ++r) {
      if (entities[r].region_site.empty() || folded_into[r] >= 0 || parts[r].body >= 0) continue;
      if (entities[r].part_of != entities[e].name) continue;
      folded_into[e] = static_cast<int>(r);
      index.warnings.push_back(
          "fixture '" + entities[e].name + "' stands for region '" + entities[r].name +
          "' the instruction names; its own entry is folded into the region's");
    }
  }
  for (size_t e = 0; e < entities.size(); ++e) {
    if (folded_into[e] >= 0) all_names[e].clear();  // an empty name matches no body or geom
  }
  std::vector<int> body_match(m->nbody, -1);
  for (int b = 1; b < m->nbody; ++b) body_match[b] = MatchEntity(Name(m, mjOBJ_BODY, b), all_names);

  std::vector<int> remap(all_names.size(), -1);
  for (size_t e = 0; e < entities.size(); ++e) {
    if (folded_into[e] >= 0) continue;
    const std::string& name = all_names[e];
    int pose_body =
        parts[e].body >= 0 ? parts[e].body : mj_name2id(m, mjOBJ_BODY, (name + "_main").c_str());
    if (pose_body < 0) pose_body = mj_name2id(m, mjOBJ_BODY, name.c_str());
    if (pose_body < 0) {
      for (int b = 1; b < m->nbody && pose_body < 0; ++b) {
        if (body_match[b] == static_cast<int>(e)) pose_body = b;  // the first (top-most) body
      }
    }
    if (pose_body < 0) {
      if (entities[e].relevant) {
        return InvalidConfig(label + ": entity '" + name + "' has no body '" + name + "_main', '" +
                             name + "' or '" + name + "_*' in the model");
      }
      index.warnings.push_back("entity '" + name + "' is not in the model; dropped");
      continue;
    }
    remap[e] = static_cast<int>(index.entities.size());
    index.entities.push_back(entities[e]);
    if (!entities[e].region_site.empty() && parts[e].body < 0) {
      // The whole fixture stands for the region: the entity is the fixture, by its own name.
      index.entities.back().name = entities[e].part_of;
      index.entities.back().part_of.clear();
    }
    index.pose_body.push_back(pose_body);
  }
  index.num_scene_entities = index.entities.size();
  for (size_t a = 0; a < end_effectors.size(); ++a) {
    const EndEffectorSpec& ee = end_effectors[a];
    const int site = mj_name2id(m, mjOBJ_SITE, ee.site.c_str());
    if (site < 0) {
      return InvalidConfig(label + ": end effector '" + ee.name + "': site '" + ee.site +
                           "' is not in the model");
    }
    std::vector<FingerJoint> fingers;
    for (const auto& jn : ee.finger_joints) {
      const int j = mj_name2id(m, mjOBJ_JOINT, jn.c_str());
      if (j < 0) {
        return InvalidConfig(label + ": end effector '" + ee.name + "': finger joint '" + jn +
                             "' is not in the model");
      }
      if ((m->jnt_type[j] != mjJNT_SLIDE && m->jnt_type[j] != mjJNT_HINGE) || !m->jnt_limited[j]) {
        return InvalidInput(label + ": end effector '" + ee.name + "': finger joint '" + jn +
                            "' must be a slide or hinge joint with a range");
      }
      const double lo = m->jnt_range[2 * static_cast<size_t>(j)];
      const double hi = m->jnt_range[2 * static_cast<size_t>(j) + 1];
      FingerJoint f;
      f.qpos_address = m->jnt_qposadr[j];
      const bool lo_closed = std::abs(lo) <= std::abs(hi);
      f.closed = lo_closed ? lo : hi;
      f.open = lo_closed ? hi : lo;
      fingers.push_back(f);
    }
    remap[entities.size() + a] = static_cast<int>(index.entities.size());
    index.ee_entity.push_back(static_cast<int>(index.entities.size()));
    index.entities.push_back({ee.name, "end_effector", "gripper", false, ee.arm});
    index.pose_body.push_back(m->site_bodyid[site]);
    index.end_effectors.push_back(ee);
    index.ee_site.push_back(site);
    index.ee_fingers.push_back(std::move(fingers));
    std::array<int, 2> tips = {-1, -1};
    if (!ee.thumb_site.empty() || !ee.index_site.empty()) {
      for (int k = 0; k < 2; ++k) {
        const std::string& name = k == 0 ? ee.thumb_site : ee.index_site;
        tips[k] = mj_name2id(m, mjOBJ_SITE, name.c_str());
        if (tips[k] < 0) {
          return InvalidConfig(label + ": end effector '" + ee.name +
                               "': " + (k == 0 ? "thumb_site '" : "index_site '") + name +
                               "' is not in the model");
        }
      }
    }
    index.ee_fingertips.push_back(tips);
  }
  // Bodies: own match, else the parent's entity (parents have lower ids in MuJoCo).
  std::vector<int> body_entity(m->nbody, -1);
  for (int b = 1; b < m->nbody; ++b) {
    const int own = body_match[b] >= 0 ? remap[body_match[b]] : -1;
    body_entity[b] = own >= 0 ? own : body_entity[m->body_parentid[b]];
  }
  // A region's bodies: that body and those fixed to it, not its children on joints (the drawers
  // of a frame), so this comes after every body took its entity.
  for (size_t e = 0; e < entities.size(); ++e) {
    if (remap[e] < 0) continue;
    for (const int b : parts[e].bodies) body_entity[b] = remap[e];
  }
  index.geom_entity.assign(m->ngeom, -1);
  for (int g = 0; g < m->ngeom; ++g) {
    int e = body_entity[m->geom_bodyid[g]];
    if (e < 0) {
      const int match = MatchEntity(Name(m, mjOBJ_GEOM, g), all_names);
      if (match >= 0) e = remap[match];
    }
    index.geom_entity[g] = e;
  }
  return index;
}

double Closure(const std::vector<FingerJoint>& fingers, const double* qpos) {
  // A tool without fingers (a wiping pad, a suction cup modelled rigid): closure is unknown, not
  // "open".
  if (fingers.empty()) return std::numeric_limits<double>::quiet_NaN();
  double travel = 0;
  for (const auto& f : fingers) {
    const double span = f.open - f.closed;
    travel += span == 0 ? 0 : (qpos[f.qpos_address] - f.closed) / span;
  }
  return std::clamp(1.0 - travel / static_cast<double>(fingers.size()), 0.0, 1.0);
}

}  // namespace giftprep::replay

#include "stages/replay/entities.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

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
  std::vector<EndEffectorSpec> out;
  for (int k = 0; k < 8; ++k) {
    const std::string prefix = "gripper" + std::to_string(k);
    if (mj_name2id(m, mjOBJ_SITE, (prefix + "_grip_site").c_str()) < 0) continue;
    EndEffectorSpec ee;
    ee.name = prefix;
    ee.site = prefix + "_grip_site";
    for (const char* j : {"_finger_joint1", "_finger_joint2"}) {
      if (mj_name2id(m, mjOBJ_JOINT, (prefix + j).c_str()) >= 0)
        ee.finger_joints.push_back(prefix + j);
    }
    ee.arm = k == 0 ? "right" : k == 1 ? "left" : "arm" + std::to_string(k);
    out.push_back(std::move(ee));
  }
  return out;
}

namespace {

// The body whose own geoms a region entity takes (rule site_body in the header), or -1 when the
// whole fixture stands for it; `rule` says which and why.
int RegionBody(const mjModel* m, const EntitySpec& region, std::string& rule) {
  const int site = mj_name2id(m, mjOBJ_SITE, region.region_site.c_str());
  if (site < 0) {
    rule = "fixture: the model has no site '" + region.region_site + "'; the whole fixture '" +
           region.part_of + "' stands for the region";
    return -1;
  }
  const int body = m->site_bodyid[site];
  const std::string body_name = Name(m, mjOBJ_BODY, body);
  if (body == 0 || m->body_geomnum[body] == 0) {
    rule = "fixture: site '" + region.region_site + "' is on body '" +
           (body == 0 ? std::string("world") : body_name) +
           "', which has no geoms of its own; the whole fixture '" + region.part_of +
           "' stands for the region";
    return -1;
  }
  rule = "site_body: site '" + region.region_site + "' is on body '" + body_name +
         "'; the mask is that body's own geoms";
  return body;
}

}  // namespace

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
  // Regions: the body each takes (-1: the whole fixture, matched by the fixture's name, whose own
  // entry is then folded into the region's).
  std::vector<int> region_body(entities.size(), -1);
  std::set<std::string> folded_fixtures;
  for (size_t e = 0; e < entities.size(); ++e) {
    EntitySpec& spec = entities[e];
    if (spec.region_site.empty()) continue;
    region_body[e] = RegionBody(m, spec, spec.mask_rule);
    for (size_t other = 0; other < e && region_body[e] >= 0; ++other) {
      if (region_body[other] == region_body[e]) {
        spec.mask_rule = "fixture: site '" + spec.region_site + "' is on the body of region '" +
                         entities[other].name + "'; the whole fixture '" + spec.part_of +
                         "' stands for the region";
        region_body[e] = -1;
      }
    }
    if (region_body[e] < 0 && folded_fixtures.insert(spec.part_of).second) {
      all_names[e] = spec.part_of;
    } else if (region_body[e] < 0) {
      return InvalidConfig(label + ": regions of fixture '" + spec.part_of +
                           "' that the model has no part for are named twice (" + spec.name +
                           "); name the fixture instead");
    }
  }
  std::vector<int> body_match(m->nbody, -1);
  for (int b = 1; b < m->nbody; ++b) body_match[b] = MatchEntity(Name(m, mjOBJ_BODY, b), all_names);

  std::vector<int> remap(all_names.size(), -1);
  for (size_t e = 0; e < entities.size(); ++e) {
    if (entities[e].region_site.empty() && folded_fixtures.contains(entities[e].name)) {
      index.warnings.push_back("fixture '" + entities[e].name +
                               "' stands for a region the instruction names; its own entry is "
                               "folded into the region's");
      continue;
    }
    const std::string& name = all_names[e];
    int pose_body =
        region_body[e] >= 0 ? region_body[e] : mj_name2id(m, mjOBJ_BODY, (name + "_main").c_str());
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
    if (!entities[e].region_site.empty() && region_body[e] < 0) {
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
  // A region's body: its own geoms only, so this comes after its children took their entity.
  for (size_t e = 0; e < entities.size(); ++e) {
    if (region_body[e] >= 0 && remap[e] >= 0) body_entity[region_body[e]] = remap[e];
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

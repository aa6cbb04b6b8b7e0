#include "samples/sim/demo.h"

#include <mujoco/mujoco.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>

#include "samples/sim/mjcf_load.h"
#include "stages/replay/render.h"

namespace giftprep::samples {
namespace {

struct Waypoint {
  std::array<double, 3> pos;  // grip-site target
  double yaw = 0;
  double grip = -1;        // gripper command
  int hold = 0;            // frames to hold after reaching
  double max_step = 0.02;  // metres per control step
};

struct ArmController {
  std::vector<Waypoint> script;
  size_t next = 0;
  int held = 0;
  std::array<double, 3> target{};
  double yaw = 0;
  double grip = -1;
  int latched_body = -1;  // body id of a latched object
  mjtNum rel_pos[3] = {0, 0, 0};
  mjtNum rel_quat[4] = {1, 0, 0, 0};
  bool done() const { return next >= script.size(); }
};

double Clamp(double v, double lim) { return std::max(-lim, std::min(lim, v)); }

// carry_occlude: grasp the upside-down hand, lift it, turn it by carry_turn_rad while moving
// to the front of the static objects, sweep across in front of both (slowly: a stretch of
// occluded frames), set it down broadside in front of the small box. The failure skips the turn
// and sets the hand down 13 cm beside its goal, so the box stays visible.
std::vector<Waypoint> CarryOccludeScript(const Scene& s, bool fail,
                                         const std::array<double, 3>& start) {
  const auto grasp = s.points.at("grasp");
  const auto carry_start = s.points.at("carry_start");
  const auto carry_end = s.points.at("carry_end");
  auto set_down = s.points.at("set_down");
  const double yaw0 = s.values.at("grasp_yaw_rad");
  const double yaw1 = fail ? yaw0 : yaw0 + s.values.at("carry_turn_rad");
  if (fail) set_down[1] -= 0.13;
  const double lift = carry_start[2] - grasp[2];
  auto up = [](std::array<double, 3> p, double dz) {
    p[2] += dz;
    return p;
  };
  std::vector<Waypoint> w;
  w.push_back({start, 0, -1, 3});
  w.push_back({up(grasp, 0.12), yaw0, -1, 1});
  w.push_back({grasp, yaw0, -1, 1, 0.015});
  w.push_back({grasp, yaw0, 1, 6});  // close: the latch engages when both pads touch
  w.push_back({up(grasp, lift), yaw0, 1, 0});
  w.push_back({carry_start, yaw1, 1, 1});
  w.push_back({carry_end, yaw1, 1, 1, 0.01});
  w.push_back({up(set_down, lift), yaw1, 1, 1});
  // 3 mm above the grasp height: the hand drops onto the table, never pressed into it.
  w.push_back({up(set_down, 0.003), yaw1, 1, 2, 0.01});
  w.push_back({up(set_down, 0.003), yaw1, -1, 5});  // open
  w.push_back({up(set_down, 0.12), yaw1, -1, 3});
  return w;
}

// Scene-specific script per arm.
std::vector<std::vector<Waypoint>> MakeScript(const Scene& s, bool fail,
                                              const std::vector<std::array<double, 3>>& start) {
  std::vector<std::vector<Waypoint>> arms(s.num_arms);
  auto at = [](std::array<double, 3> p, double dz) {
    p[2] += dz;
    return p;
  };
  if (s.task == "pick_place") {
    const auto c = s.points.at("red_cube_1");
    const auto b = s.points.at("basket_1");
    auto& w = arms[0];
    w.push_back({start[0], 0, -1, 3});  // no-op at the start
    w.push_back({at(c, 0.12), 0, -1, 0});
    w.push_back({at(c, 0.0), 0, -1, 1, 0.015});
    w.push_back({at(c, 0.0), 0, 1, 6});  // close
    w.push_back({at(c, 0.15), 0, 1, 0});
    if (fail) w.push_back({at(c, 0.15), 0, -1, 4});  // released too early
    w.push_back({{b[0], b[1], kTableZ + 0.17}, 0, fail ? -1.0 : 1.0, 0});
    w.push_back({{b[0], b[1], kTableZ + 0.09}, 0, fail ? -1.0 : 1.0, 0});
    w.push_back({{b[0], b[1], kTableZ + 0.09}, 0, -1, 5});  // open
    w.push_back({{b[0], b[1], kTableZ + 0.2}, 0, -1, 2});
  } else if (s.task == "open_drawer") {
    const auto h = s.points.at("handle");
    const double yaw = M_PI / 2, open = -0.25;  // fingers across the bar, partly open
    auto& w = arms[0];
    w.push_back({start[0], 0, -1, 3});
    w.push_back({at(h, 0.12), yaw, open, 2});
    w.push_back({at(h, 0.0), yaw, open, 1, 0.015});
    w.push_back({at(h, 0.0), yaw, 1, 5});
    const double pull = fail ? 0.04 : 0.15;
    w.push_back({{h[0] + pull, h[1], h[2]}, yaw, 1, 2, 0.01});
    w.push_back({{h[0] + pull, h[1], h[2]}, yaw, open, 4});
    w.push_back({{h[0] + pull + 0.03, h[1], h[2] + 0.1}, yaw, open, 2});
  } else if (s.task == "carry_occlude") {
    arms[0] = CarryOccludeScript(s, fail, start[0]);
  } else {  // bimanual_insert: arm 0 = right (tube_2), arm 1 = left (tube_1)
    for (int a = 0; a < 2; ++a) {
      const auto t = s.points.at(a == 1 ? "tube_1" : "tube_2");
      const auto slot = s.points.at(a == 1 ? "slot_1" : "slot_2");
      const bool arm_fails = fail && a == 1;
      auto& w = arms[a];
      // The right arm waits: the left arm touches tube_1 first (the anchor).
      w.push_back({start[a], 0, -1, a == 0 ? 12 : 3});
      w.push_back({at(t, 0.14), 0, -1, 0});
      w.push_back({at(t, 0.02), 0, -1, 1, 0.015});
      w.push_back({at(t, 0.02), 0, 1, 6});
      w.push_back({at(t, 0.2), 0, 1, 0});
      if (arm_fails) w.push_back({at(t, 0.2), 0, -1, 4});
      const double g = arm_fails ? -1 : 1;
      w.push_back({{slot[0], slot[1], kTableZ + 0.22}, 0, g, 1});
      w.push_back({{slot[0], slot[1], kTableZ + 0.135}, 0, g, 1, 0.01});
      w.push_back({{slot[0], slot[1], kTableZ + 0.135}, 0, -1, 5});
      w.push_back({{slot[0], slot[1], kTableZ + 0.25}, 0, -1, 1});
    }
  }
  return arms;
}

bool Success(const Scene& s, const mjModel* m, const mjData* d) {
  auto body = [&](const std::string& name) {
    return mj_name2id(m, mjOBJ_BODY, (name + "_main").c_str());
  };
  if (s.task == "pick_place") {
    const mjtNum* c = d->xpos + 3 * body("red_cube_1");
    const mjtNum* b = d->xpos + 3 * body("basket_1");
    return std::abs(c[0] - b[0]) < 0.075 && std::abs(c[1] - b[1]) < 0.075 && c[2] > b[2] &&
           c[2] < b[2] + 0.06;
  }
  if (s.task == "carry_occlude") {
    // On the table broadside in front of the box: 4-12 cm towards the camera, within 4 cm
    // sideways, upright (flipped: body z down), long axis (body y) within 20 deg of world y.
    const int hand = body("panda_hand_1");
    const mjtNum* h = d->xpos + 3 * hand;
    const mjtNum* b = d->xpos + 3 * body("small_box_1");
    const mjtNum* R = d->xmat + 9 * hand;
    const double dx = h[0] - b[0], dy = h[1] - b[1];
    return dx > 0.04 && dx < 0.12 && std::abs(dy) < 0.04 && R[8] < -0.98 &&
           std::abs(R[1]) < std::sin(20 * M_PI / 180) &&
           h[2] < s.values.at("panda_hand_1_rest_z") + 0.01;
  }
  if (s.task == "open_drawer") {
    const int j = mj_name2id(m, mjOBJ_JOINT, "wooden_cabinet_1_top_level_joint");
    return d->qpos[m->jnt_qposadr[j]] > 0.1;
  }
  const int rack = body("rack_1");
  for (int i = 1; i <= 2; ++i) {
    const mjtNum* t = d->xpos + 3 * body("tube_" + std::to_string(i));
    const double sy = i == 1 ? 0.06 : -0.06;  // slot in the rack frame
    const mjtNum* R = d->xmat + 9 * rack;
    const mjtNum* r = d->xpos + 3 * rack;
    const double slot[3] = {r[0] + R[1] * sy, r[1] + R[4] * sy, r[2] + R[7] * sy};
    if (std::hypot(t[0] - slot[0], t[1] - slot[1]) > 0.02 || t[2] - slot[2] > 0.075) return false;
  }
  return true;
}

}  // namespace

StatusOr<std::string> CanonicalModelXml(const std::string& text) {
  std::string saved;
  GP_ASSIGN_OR_RETURN(ModelPtr m, LoadMjcfText(text, "model XML", &saved));
  return saved;
}

StatusOr<DemoRecord> RunDemo(const Scene& scene, const DemoOptions& options) {
  DemoRecord rec;
  rec.index = options.index;
  rec.scripted_failure = options.scripted_failure;
  rec.num_arms = scene.num_arms;
  // Simulate on the model as the file stores it (mj_saveLastXML rounds numbers), so the ground
  // truth describes exactly what a replay of the stored model_file sees.
  std::string saved;
  { GP_ASSIGN_OR_RETURN(ModelPtr first, LoadMjcfText(scene.xml, "generated scene XML", &saved)); }
  GP_ASSIGN_OR_RETURN(ModelPtr model, LoadMjcfText(saved, "saved scene XML", &rec.model_file));
  mjModel* m = model.get();
  DataPtr data(mj_makeData(m));
  mjData* d = data.get();
  const int A = scene.num_arms;
  const int E = static_cast<int>(scene.entities.size());

  // Name lookups.
  std::vector<int> entity_body(E), body_entity(m->nbody, -1);
  for (int e = 0; e < E; ++e) {
    entity_body[e] = mj_name2id(m, mjOBJ_BODY, (scene.entities[e].name + "_main").c_str());
    if (entity_body[e] < 0) return Internal("scene lacks body " + scene.entities[e].name + "_main");
    body_entity[entity_body[e]] = e;
  }
  struct ArmIds {
    int base, site, slide[3], yaw, finger[2], act[6], pad[2];
  };
  std::vector<ArmIds> ids(A);
  std::vector<int> geom_arm(m->ngeom, -1);
  for (int a = 0; a < A; ++a) {
    const std::string p = GripperPrefix(a);
    ArmIds& id = ids[a];
    id.base = mj_name2id(m, mjOBJ_BODY, (p + "_base").c_str());
    id.site = mj_name2id(m, mjOBJ_SITE, (p + "_grip_site").c_str());
    const char* axes[3] = {"x", "y", "z"};
    for (int k = 0; k < 3; ++k) {
      id.slide[k] = mj_name2id(m, mjOBJ_JOINT, (p + "_slide_" + axes[k]).c_str());
      id.act[k] = mj_name2id(m, mjOBJ_ACTUATOR, (p + "_act_" + axes[k]).c_str());
    }
    id.yaw = mj_name2id(m, mjOBJ_JOINT, (p + "_yaw").c_str());
    id.act[3] = mj_name2id(m, mjOBJ_ACTUATOR, (p + "_act_yaw").c_str());
    for (int f = 0; f < 2; ++f) {
      const std::string n = std::to_string(f + 1);
      id.finger[f] = mj_name2id(m, mjOBJ_JOINT, (p + "_finger_joint" + n).c_str());
      id.act[4 + f] = mj_name2id(m, mjOBJ_ACTUATOR, (p + "_act_finger" + n).c_str());
      id.pad[f] = mj_name2id(m, mjOBJ_GEOM, (p + "_finger" + n + "_pad").c_str());
    }
    for (int g = 0; g < m->ngeom; ++g) {
      if (m->body_rootid[m->geom_bodyid[g]] == id.base) geom_arm[g] = a;
    }
  }
  const int drawer_joint = mj_name2id(m, mjOBJ_JOINT, "wooden_cabinet_1_top_level_joint");

  // Start with the fingers open (qpos0 has them closed), matching the initial open command.
  for (int a = 0; a < A; ++a) {
    d->qpos[m->jnt_qposadr[ids[a].finger[0]]] = kFingerMaxOpening;
    d->qpos[m->jnt_qposadr[ids[a].finger[1]]] = -kFingerMaxOpening;
  }
  mj_forward(m, d);
  std::vector<std::array<double, 3>> start(A);
  std::vector<ArmController> arms(A);
  const auto scripts = MakeScript(scene, options.scripted_failure, start);
  for (int a = 0; a < A; ++a) {
    const mjtNum* s = d->site_xpos + 3 * ids[a].site;
    start[a] = {s[0], s[1], s[2]};
    arms[a].target = start[a];
    arms[a].script = scripts[a];
    arms[a].script[0].pos = start[a];  // the leading no-op waypoint stays in place
  }

  rec.views.push_back("agentview");
  for (int a = 0; a < A; ++a) rec.views.push_back(RobotPrefix(a) + "_eye_in_hand");
  std::vector<uint8_t> geom_relevant(m->ngeom, 0);
  for (int g = 0; g < m->ngeom; ++g) {
    const int e = body_entity[m->body_rootid[m->geom_bodyid[g]]];
    geom_relevant[g] = e >= 0 && scene.entities[e].relevant;
  }
  std::unique_ptr<Renderer> renderer;
  if (options.render) {
    // The stored images are drawn as robosuite draws its observations: RGB with the model's
    // multisampling.
    replay::RenderSettings settings;
    settings.rgb_multisamples = -1;
    GP_ASSIGN_OR_RETURN(renderer, Renderer::Create(m, settings));
    rec.image_size = renderer->width();
    rec.eye_in_hand_rgb.resize(A);
    rec.goal_masks.resize(rec.views.size());
  }

  auto apply_controls = [&]() {
    for (int a = 0; a < A; ++a) {
      const ArmIds& id = ids[a];
      const mjtNum* p0 = m->body_pos + 3 * id.base;
      // The z actuator (kp 3000) sags under the gripper's weight: offset its set point.
      const double sag = m->body_subtreemass[id.base] * 9.81 / 3000.0;
      d->ctrl[id.act[0]] = arms[a].target[0] - p0[0];
      d->ctrl[id.act[1]] = arms[a].target[1] - p0[1];
      d->ctrl[id.act[2]] = arms[a].target[2] + kGripSiteBelowBase - p0[2] + sag;
      d->ctrl[id.act[3]] = arms[a].yaw;
      const double opening = kFingerMaxOpening * (1.0 - arms[a].grip) / 2.0;
      d->ctrl[id.act[4]] = opening;
      d->ctrl[id.act[5]] = -opening;
    }
  };
  auto apply_latches = [&]() {
    for (int a = 0; a < A; ++a) {
      if (arms[a].latched_body < 0) continue;
      const int b = arms[a].latched_body;
      mjtNum site_quat[4], pos[3], quat[4];
      mju_mat2Quat(site_quat, d->site_xmat + 9 * ids[a].site);
      mju_rotVecQuat(pos, arms[a].rel_pos, site_quat);
      mju_addTo3(pos, d->site_xpos + 3 * ids[a].site);
      mju_mulQuat(quat, site_quat, arms[a].rel_quat);
      const int j = m->body_jntadr[b];
      mju_copy3(d->qpos + m->jnt_qposadr[j], pos);
      mju_copy4(d->qpos + m->jnt_qposadr[j] + 3, quat);
      mju_zero(d->qvel + m->jnt_dofadr[j], 6);
    }
  };
  auto update_latches = [&]() {
    for (int a = 0; a < A; ++a) {
      ArmController& c = arms[a];
      if (c.grip < 0) c.latched_body = -1;
      if (c.grip < 0.5 || c.latched_body >= 0) continue;
      int touched[2] = {-1, -1};
      for (int i = 0; i < d->ncon; ++i) {
        const mjContact& con = d->contact[i];
        for (int f = 0; f < 2; ++f) {
          int other = -1;
          if (con.geom1 == ids[a].pad[f]) other = con.geom2;
          if (con.geom2 == ids[a].pad[f]) other = con.geom1;
          if (other < 0) continue;
          const int root = m->body_rootid[m->geom_bodyid[other]];
          const int j = m->body_jntadr[root];
          if (body_entity[root] >= 0 && j >= 0 && m->jnt_type[j] == mjJNT_FREE) touched[f] = root;
        }
      }
      if (touched[0] >= 0 && touched[0] == touched[1]) {
        const int b = touched[0];
        mjtNum site_quat[4], inv[4], body_quat[4], dp[3];
        mju_mat2Quat(site_quat, d->site_xmat + 9 * ids[a].site);
        mju_negQuat(inv, site_quat);
        mju_copy4(body_quat, d->xquat + 4 * b);
        mju_sub3(dp, d->xpos + 3 * b, d->site_xpos + 3 * ids[a].site);
        mju_rotVecQuat(c.rel_pos, dp, inv);
        mju_mulQuat(c.rel_quat, inv, body_quat);
        c.latched_body = b;
      }
    }
  };

  const int nq = m->nq, nv = m->nv;
  rec.state_dim = 1 + nq + nv;
  const int kMaxFrames = 260;
  for (int t = 0; t < kMaxFrames; ++t) {
    bool all_done = true;
    for (const auto& c : arms) all_done = all_done && c.done();
    if (all_done) break;
    mj_forward(m, d);
    // ---- record the state before the action
    rec.states.push_back(d->time);
    rec.states.insert(rec.states.end(), d->qpos, d->qpos + nq);
    rec.states.insert(rec.states.end(), d->qvel, d->qvel + nv);
    for (int e = 0; e < E; ++e) {
      const int b = entity_body[e];
      rec.world_from_entity.insert(rec.world_from_entity.end(), d->xpos + 3 * b,
                                   d->xpos + 3 * b + 3);
      rec.world_from_entity.insert(rec.world_from_entity.end(), d->xquat + 4 * b,
                                   d->xquat + 4 * b + 4);
    }
    for (int a = 0; a < A; ++a) {
      const ArmIds& id = ids[a];
      mjtNum q[4], aa[3];
      mju_mat2Quat(q, d->site_xmat + 9 * id.site);
      const mjtNum* p = d->site_xpos + 3 * id.site;
      rec.world_from_ee.insert(rec.world_from_ee.end(), p, p + 3);
      rec.world_from_ee.insert(rec.world_from_ee.end(), q, q + 4);
      const double f1 = d->qpos[m->jnt_qposadr[id.finger[0]]];
      const double f2 = d->qpos[m->jnt_qposadr[id.finger[1]]];
      rec.closure.push_back(std::clamp(1.0 - (f1 - f2) / (2 * kFingerMaxOpening), 0.0, 1.0));
      rec.robot_states.insert(rec.robot_states.end(),
                              {f1, f2, p[0], p[1], p[2], q[1], q[2], q[3], q[0]});
      rec.ee_pos.insert(rec.ee_pos.end(), p, p + 3);
      mju_quat2Vel(aa, q, 1.0);
      rec.ee_ori.insert(rec.ee_ori.end(), aa, aa + 3);
      rec.ee_quat_xyzw.insert(rec.ee_quat_xyzw.end(), {q[1], q[2], q[3], q[0]});
      rec.gripper_states.insert(rec.gripper_states.end(), {f1, f2});
      for (int k = 0; k < 3; ++k) rec.joint_states.push_back(d->qpos[m->jnt_qposadr[id.slide[k]]]);
      rec.joint_states.push_back(d->qpos[m->jnt_qposadr[id.yaw]]);
    }
    std::vector<uint8_t> flags(static_cast<size_t>(A) * E, 0);
    for (int i = 0; i < d->ncon; ++i) {
      const int g1 = d->contact[i].geom1, g2 = d->contact[i].geom2;
      for (auto [ga, gb] : {std::pair{g1, g2}, std::pair{g2, g1}}) {
        const int a = geom_arm[ga];
        const int e = body_entity[m->body_rootid[m->geom_bodyid[gb]]];
        if (a >= 0 && e >= 0) flags[static_cast<size_t>(a) * E + e] = 1;
      }
    }
    if (rec.first_contact_frame < 0) {
      for (int e = 0; e < E && rec.first_contact_frame < 0; ++e) {
        if (!scene.entities[e].relevant) continue;
        for (int a = 0; a < A; ++a) {
          if (flags[static_cast<size_t>(a) * E + e]) {
            rec.first_contact = scene.entities[e].name;
            rec.first_contact_frame = t;
            rec.first_contact_arm = a;
            break;
          }
        }
      }
    }
    rec.contact.insert(rec.contact.end(), flags.begin(), flags.end());
    if (drawer_joint >= 0) rec.articulation.push_back(d->qpos[m->jnt_qposadr[drawer_joint]]);
    rec.rewards.push_back(Success(scene, m, d) ? 1 : 0);
    for (size_t v = 0; v < rec.views.size(); ++v) {
      GP_ASSIGN_OR_RETURN(CameraModel cam, GetCameraModel(m, d, rec.views[v]));
      if (t == 0) rec.cameras.push_back(cam);
      rec.cam_from_world.insert(rec.cam_from_world.end(), cam.cam_from_world_rotation,
                                cam.cam_from_world_rotation + 9);
      rec.cam_from_world.insert(rec.cam_from_world.end(), cam.cam_from_world_translation,
                                cam.cam_from_world_translation + 3);
    }
    if (renderer) {
      for (size_t v = 0; v < rec.views.size(); ++v) {
        RenderRequest req;
        req.camera = rec.views[v];
        req.segmentation = true;
        GP_ASSIGN_OR_RETURN(RenderedView view, renderer->Render(m, d, req));
        auto& rgb = v == 0 ? rec.agentview_rgb : rec.eye_in_hand_rgb[v - 1];
        rgb.insert(rgb.end(), view.rgb.begin(), view.rgb.end());
        auto& mask = rec.goal_masks[v];
        for (int32_t g : view.geom_id) {
          mask.push_back(g >= 0 && geom_relevant[g] ? 1 : 0);
        }
      }
    }

    // ---- scripted action
    bool noop = true;
    for (int a = 0; a < A; ++a) {
      ArmController& c = arms[a];
      double act[7] = {0, 0, 0, 0, 0, 0, c.grip};
      if (!c.done()) {
        const Waypoint& w = c.script[c.next];
        double n = 0;
        double delta[3];
        for (int k = 0; k < 3; ++k) {
          delta[k] = w.pos[k] - c.target[k];
          n += delta[k] * delta[k];
        }
        n = std::sqrt(n);
        const double scale = n > w.max_step ? w.max_step / n : 1.0;
        for (int k = 0; k < 3; ++k) act[k] = delta[k] * scale;
        act[5] = Clamp(w.yaw - c.yaw, 0.15);
        act[6] = w.grip;
        const bool reached = n * (1 - scale) < 1e-12 && std::abs(w.yaw - c.yaw - act[5]) < 1e-12;
        if (reached) {
          const mjtNum* s = d->site_xpos + 3 * ids[a].site;
          const double err = std::hypot(s[0] - w.pos[0], s[1] - w.pos[1], s[2] - w.pos[2]);
          if ((c.held >= w.hold && err < 0.01) || c.held >= w.hold + 15) {
            ++c.next;
            c.held = 0;
          } else {
            ++c.held;
          }
        }
      }
      for (int k = 0; k < 3; ++k) c.target[k] += act[k];
      c.yaw += act[5];
      for (int k = 0; k < 6; ++k) noop = noop && act[k] == 0.0;
      noop = noop && act[6] == c.grip;
      c.grip = act[6];
      rec.actions.insert(rec.actions.end(), act, act + 7);
    }
    rec.noop.push_back(noop ? 1 : 0);
    ++rec.num_frames;
    apply_controls();
    for (int k = 0; k < kSubsteps; ++k) {
      mj_kinematics(m, d);
      apply_latches();
      mj_step(m, d);
      update_latches();
    }
  }
  if (rec.num_frames == 0) return Internal("scripted demo produced no frames");
  mj_forward(m, d);
  rec.success = Success(scene, m, d);
  rec.dones.assign(rec.num_frames, 0);
  rec.dones.back() = 1;
  return rec;
}

}  // namespace giftprep::samples

#include "samples/sim/scene.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

namespace giftprep::samples {
namespace {

// Deterministic uniform doubles from mt19937_64 (whose output the standard fixes), mapped with
// our own 53-bit conversion instead of std::uniform_real_distribution (implementation-defined).
class Rng {
 public:
  explicit Rng(uint64_t seed) : gen_(seed) {}
  double Uniform(double lo, double hi) {
    const double u = static_cast<double>(gen_() >> 11) * 0x1.0p-53;
    return lo + (hi - lo) * u;
  }

 private:
  std::mt19937_64 gen_;
};

std::string F(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.6f", v);
  return buf;
}
std::string V3(double x, double y, double z) { return F(x) + " " + F(y) + " " + F(z); }
std::string V3(const std::array<double, 3>& p) { return V3(p[0], p[1], p[2]); }
std::string YawQuat(double yaw) { return F(std::cos(yaw / 2)) + " 0 0 " + F(std::sin(yaw / 2)); }

struct Region {
  std::string name;
  double x0, y0, x1, y1;  // table-relative ranges, BDDL order (xmin ymin xmax ymax)
};

// Builds the XML body by body, naming geoms X_g0, X_g1, ... per entity.
class XmlBuilder {
 public:
  void BeginEntity(const std::string& name, const std::array<double, 3>& pos, double yaw,
                   bool free_joint) {
    BeginEntityQuat(name, pos, YawQuat(yaw), free_joint);
  }
  // `quat` is MJCF text, wxyz.
  void BeginEntityQuat(const std::string& name, const std::array<double, 3>& pos,
                       const std::string& quat, bool free_joint) {
    prefix_ = name;
    geom_index_ = 0;
    os_ << "    <body name=\"" << name << "_main\" pos=\"" << V3(pos) << "\" quat=\"" << quat
        << "\">\n";
    if (free_joint) os_ << "      <joint name=\"" << name << "_joint0\" type=\"free\"/>\n";
  }
  void EndBody() { os_ << "    </body>\n"; }
  // Adds geom `<prefix>_g<i>`. `extra` holds more attributes.
  void Geom(const std::string& type, const std::string& pos, const std::string& size,
            const std::string& rgba, const std::string& extra = "") {
    os_ << "      <geom name=\"" << prefix_ << "_g" << geom_index_++ << "\" type=\"" << type
        << "\" pos=\"" << pos << "\" size=\"" << size << "\" rgba=\"" << rgba << "\" " << extra
        << "/>\n";
  }
  // Adds mesh geom `<prefix>_g<i>` of asset `mesh` at the body origin.
  void MeshGeom(const std::string& mesh, const std::string& rgba, const std::string& extra) {
    os_ << "      <geom name=\"" << prefix_ << "_g" << geom_index_++ << "\" type=\"mesh\" mesh=\""
        << mesh << "\" rgba=\"" << rgba << "\" " << extra << "/>\n";
  }
  std::ostringstream& os() { return os_; }

 private:
  std::ostringstream os_;
  std::string prefix_;
  int geom_index_ = 0;
};

const char* kObjectContact = "friction=\"1.2 0.02 0.001\" condim=\"3\"";

// With `plane_top`, the top collides as a plane (geom g5, group 3: not drawn) and its box only
// looks: MuJoCo collides a mesh with a box through one general convex contact, and the
// carry_occlude meshes rocked on it, sank 4-7 mm and slid (link0 5.6 cm in 8 s); a plane gives a
// mesh several contacts and they rest within a millimetre.
void AddTable(XmlBuilder& b, bool plane_top = false) {
  b.BeginEntity("main_table", {0, 0, kTableZ}, 0, false);
  b.Geom("box", V3(0, 0, -0.025), "0.45 0.6 0.025", "0.55 0.4 0.25 1",
         plane_top ? "contype=\"0\" conaffinity=\"0\"" : kObjectContact);
  for (int i = 0; i < 4; ++i) {
    const double x = (i & 1) ? 0.4 : -0.4, y = (i & 2) ? 0.55 : -0.55;
    b.Geom("box", V3(x, y, -kTableZ / 2), F(0.02) + " 0.02 " + F(kTableZ / 2 - 0.03),
           "0.4 0.3 0.2 1");
  }
  if (plane_top) {
    b.Geom("plane", "0 0 0", "0.45 0.6 0.01", "0.55 0.4 0.25 1",
           std::string(kObjectContact) + " group=\"3\"");
  }
  b.EndBody();
}

void AddCube(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos, double yaw,
             const std::string& rgba) {
  b.BeginEntity(name, pos, yaw, true);
  b.Geom("box", "0 0 0", "0.02 0.02 0.02", rgba, std::string(kObjectContact) + " mass=\"0.1\"");
  b.EndBody();
}

// L-shaped block (6 x 5 x 3 cm): a bar and a foot at one end, so no rotation maps it onto
// itself: the samples' small non-symmetric object (the pose-accuracy tests' non-symmetric case).
void AddLBlock(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos, double yaw,
               const std::string& rgba) {
  const std::string extra = std::string(kObjectContact) + " mass=\"0.08\"";
  b.BeginEntity(name, pos, yaw, true);
  b.Geom("box", "0 0 0", "0.03 0.01 0.015", rgba, extra);
  b.Geom("box", V3(0.02, 0.025, 0), "0.01 0.015 0.015", rgba, extra);
  b.EndBody();
}

void AddCylinder(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos,
                 double radius, double half_length, const std::string& rgba) {
  b.BeginEntity(name, pos, 0, true);
  b.Geom("cylinder", "0 0 0", F(radius) + " " + F(half_length), rgba,
         std::string(kObjectContact) + " mass=\"0.08\"");
  b.EndBody();
}

// Open box: bottom plate + four walls, inner half-width 0.075, wall height 0.05.
void AddBasket(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos) {
  const std::string rgba = "0.6 0.45 0.2 1";
  const std::string extra = std::string(kObjectContact) + " mass=\"0.1\"";
  b.BeginEntity(name, pos, 0, true);
  b.Geom("box", V3(0, 0, 0.005), "0.085 0.085 0.005", rgba, extra);
  b.Geom("box", V3(0.08, 0, 0.03), "0.005 0.085 0.025", rgba, extra);
  b.Geom("box", V3(-0.08, 0, 0.03), "0.005 0.085 0.025", rgba, extra);
  b.Geom("box", V3(0, 0.08, 0.03), "0.075 0.005 0.025", rgba, extra);
  b.Geom("box", V3(0, -0.08, 0.03), "0.075 0.005 0.025", rgba, extra);
  b.EndBody();
}

// Rack: base plate with two square sockets (inner half-width 0.022) at local y = +/-0.06.
void AddRack(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos) {
  const std::string rgba = "0.3 0.3 0.7 1";
  const std::string extra = std::string(kObjectContact) + " mass=\"0.3\"";
  b.BeginEntity(name, pos, 0, true);
  b.Geom("box", V3(0, 0, 0.005), "0.04 0.11 0.005", rgba, extra);
  for (double sy : {0.06, -0.06}) {
    b.Geom("box", V3(0.027, sy, 0.03), "0.005 0.032 0.02", rgba, extra);
    b.Geom("box", V3(-0.027, sy, 0.03), "0.005 0.032 0.02", rgba, extra);
    b.Geom("box", V3(0, sy + 0.027, 0.03), "0.022 0.005 0.02", rgba, extra);
    b.Geom("box", V3(0, sy - 0.027, 0.03), "0.022 0.005 0.02", rgba, extra);
  }
  b.EndBody();
}

// Cabinet with three levels opening towards +x; the top level is a drawer on slide joint
// `<name>_top_level_joint` (range 0..0.18 m) with handle geom `<name>_top_handle`. Carcass
// geoms use collision bits 2 so the drawer (bits 1) slides freely; grippers use bits 3.
void AddCabinet(XmlBuilder& b, const std::string& name, const std::array<double, 3>& pos) {
  const std::string wood = "0.55 0.35 0.2 1";
  const std::string carcass = "contype=\"2\" conaffinity=\"2\"";
  b.BeginEntity(name, pos, 0, false);
  b.Geom("box", V3(-0.095, 0, 0.15), "0.005 0.12 0.15", wood, carcass);  // back
  b.Geom("box", V3(0, 0.115, 0.15), "0.1 0.005 0.15", wood, carcass);    // sides
  b.Geom("box", V3(0, -0.115, 0.15), "0.1 0.005 0.15", wood, carcass);
  b.Geom("box", V3(0, 0, 0.295), "0.1 0.12 0.005", wood, carcass);        // top
  b.Geom("box", V3(0, 0, 0.005), "0.1 0.12 0.005", wood, carcass);        // bottom
  b.Geom("box", V3(0.097, 0, 0.15), "0.003 0.11 0.048", wood, carcass);   // middle front
  b.Geom("box", V3(0.097, 0, 0.055), "0.003 0.11 0.045", wood, carcass);  // bottom front
  b.Geom("box", V3(0, 0, 0.1), "0.095 0.11 0.003", wood, carcass);        // shelves
  b.Geom("box", V3(0, 0, 0.2), "0.095 0.11 0.003", wood, carcass);
  auto& os = b.os();
  os << "      <body name=\"" << name << "_top_level\" pos=\"0 0 0.25\">\n"
     << "        <joint name=\"" << name
     << "_top_level_joint\" type=\"slide\" axis=\"1 0 0\" limited=\"true\" range=\"0 0.18\" "
        "damping=\"8\"/>\n";
  auto geom = [&](const std::string& n, const std::string& p, const std::string& s,
                  const std::string& rgba) {
    os << "        <geom name=\"" << name << "_" << n << "\" type=\"box\" pos=\"" << p
       << "\" size=\"" << s << "\" rgba=\"" << rgba << "\" " << kObjectContact
       << " mass=\"0.1\"/>\n";
  };
  geom("top_front", V3(0.097, 0, 0), "0.003 0.11 0.043", "0.65 0.45 0.3 1");
  geom("top_bottom", V3(0, 0, -0.035), "0.09 0.1 0.003", wood);
  geom("top_left", V3(0, 0.1, -0.01), "0.09 0.003 0.025", wood);
  geom("top_right", V3(0, -0.1, -0.01), "0.09 0.003 0.025", wood);
  geom("top_back", V3(-0.09, 0, -0.01), "0.003 0.1 0.025", wood);
  geom("top_handle_post0", V3(0.125, 0.045, 0), "0.025 0.005 0.005", "0.8 0.8 0.8 1");
  geom("top_handle_post1", V3(0.125, -0.045, 0), "0.025 0.005 0.005", "0.8 0.8 0.8 1");
  geom("top_handle", V3(0.15, 0, 0), "0.008 0.05 0.008", "0.8 0.8 0.8 1");
  os << "      </body>\n";
  b.EndBody();
}

void AddGripper(std::ostringstream& os, int arm, const std::array<double, 3>& site_pos) {
  const std::string p = GripperPrefix(arm);
  const std::string base = V3(site_pos[0], site_pos[1], site_pos[2] + kGripSiteBelowBase);
  const std::string coll = "contype=\"3\" conaffinity=\"3\"";
  os << "    <body name=\"" << p << "_base\" pos=\"" << base << "\">\n"
     << "      <inertial pos=\"0 0 0\" mass=\"1\" diaginertia=\"0.01 0.01 0.01\"/>\n";
  for (const char* ax : {"x", "y", "z"}) {
    const std::string axis = ax[0] == 'x' ? "1 0 0" : ax[0] == 'y' ? "0 1 0" : "0 0 1";
    os << "      <joint name=\"" << p << "_slide_" << ax << "\" type=\"slide\" axis=\"" << axis
       << "\" damping=\"120\"/>\n";
  }
  os << "      <joint name=\"" << p << "_yaw\" type=\"hinge\" axis=\"0 0 1\" damping=\"2\"/>\n"
     << "      <geom name=\"" << p << "_palm\" type=\"box\" size=\"0.015 0.04 0.01\" rgba=\"0.25 "
     << "0.25 0.28 1\" " << coll << "/>\n"
     << "      <site name=\"" << p << "_grip_site\" pos=\"0 0 " << F(-kGripSiteBelowBase)
     << "\" size=\"0.004\" rgba=\"1 0 0 0\"/>\n"
     << "      <camera name=\"" << RobotPrefix(arm)
     << "_eye_in_hand\" pos=\"0.0 0 -0.012\" fovy=\"75\"/>\n";
  for (int f = 1; f <= 2; ++f) {
    const double sgn = f == 1 ? 1 : -1;
    os << "      <body name=\"" << p << "_finger" << f << "\" pos=\"0 0 -0.04\">\n"
       << "        <joint name=\"" << p << "_finger_joint" << f
       << "\" type=\"slide\" axis=\"0 1 0\" limited=\"true\" range=\""
       << (f == 1 ? "0 0.04" : "-0.04 0") << "\" damping=\"4\"/>\n"
       << "        <geom name=\"" << p << "_finger" << f << "_pad\" type=\"box\" pos=\"0 "
       << F(sgn * 0.006) << " 0\" size=\"0.01 0.006 0.025\" rgba=\"0.35 0.35 0.4 1\" "
       << "friction=\"2 0.05 0.001\" condim=\"4\" mass=\"0.05\" " << coll << "/>\n"
       << "      </body>\n";
  }
  os << "    </body>\n";
}

void AddGripperActuators(std::ostringstream& os, int arm) {
  const std::string p = GripperPrefix(arm);
  for (const char* ax : {"x", "y", "z"}) {
    os << "    <position name=\"" << p << "_act_" << ax << "\" joint=\"" << p << "_slide_" << ax
       << "\" kp=\"3000\" ctrllimited=\"true\" ctrlrange=\"-1 1\"/>\n";
  }
  os << "    <position name=\"" << p << "_act_yaw\" joint=\"" << p
     << "_yaw\" kp=\"50\" ctrllimited=\"true\" ctrlrange=\"-3.2 3.2\"/>\n";
  for (int f = 1; f <= 2; ++f) {
    os << "    <position name=\"" << p << "_act_finger" << f << "\" joint=\"" << p
       << "_finger_joint" << f << "\" kp=\"300\" ctrllimited=\"true\" ctrlrange=\""
       << (f == 1 ? "0 0.04" : "-0.04 0") << "\" forcelimited=\"true\" forcerange=\"-15 15\"/>\n";
  }
}

// Camera at `pos` looking at `target`, with world z up in the image.
std::string LookAt(const std::string& name, std::array<double, 3> pos, std::array<double, 3> target,
                   double fovy) {
  double f[3] = {target[0] - pos[0], target[1] - pos[1], target[2] - pos[2]};
  double n = std::sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
  for (double& v : f) v /= n;
  double x[3] = {f[1], -f[0], 0};  // f x up
  n = std::sqrt(x[0] * x[0] + x[1] * x[1]);
  x[0] /= n;
  x[1] /= n;
  const double z[3] = {-f[0], -f[1], -f[2]};
  const double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2],
                       z[0] * x[1] - z[1] * x[0]};
  return "    <camera name=\"" + name + "\" mode=\"fixed\" pos=\"" + V3(pos) + "\" xyaxes=\"" +
         V3(x[0], x[1], x[2]) + " " + V3(y[0], y[1], y[2]) + "\" fovy=\"" + F(fovy) + "\"/>\n";
}

// `assets` (mesh elements) gets an <asset> section only when non-empty, so the scenes without
// meshes keep the XML text of earlier sample worlds.
std::string AssembleXml(const std::string& task, const std::string& bodies,
                        const std::string& actuators, const std::string& contacts,
                        const std::string& assets = "") {
  std::ostringstream os;
  os << "<mujoco model=\"giftprep_" << task << "\">\n"
     << "  <compiler angle=\"radian\"/>\n"
     << "  <option timestep=\"0.002\" gravity=\"0 0 -9.81\"/>\n"
     << "  <visual>\n    <global offwidth=\"" << kImageSize << "\" offheight=\"" << kImageSize
     << "\"/>\n    <quality shadowsize=\"0\"/>\n  </visual>\n";
  if (!assets.empty()) os << "  <asset>\n" << assets << "  </asset>\n";
  os << "  <worldbody>\n"
     << "    <light name=\"key\" pos=\"0.5 0 2.5\" dir=\"-0.2 0 -1\" directional=\"true\" "
        "diffuse=\"0.7 0.7 0.7\"/>\n"
     << "    <geom name=\"floor\" type=\"plane\" size=\"3 3 0.1\" rgba=\"0.75 0.75 0.75 1\"/>\n"
     << LookAt("agentview", {0.6, 0, 1.3}, {-0.05, 0, kTableZ + 0.02}, 45) << bodies
     << "  </worldbody>\n";
  if (!contacts.empty()) os << "  <contact>\n" << contacts << "  </contact>\n";
  os << "  <actuator>\n" << actuators << "  </actuator>\n</mujoco>\n";
  return os.str();
}

std::string RegionsBddl(const std::vector<Region>& regions, const std::string& extra) {
  std::ostringstream os;
  os << "  (:regions\n";
  for (const Region& r : regions) {
    os << "    (" << r.name << "\n        (:target main_table)\n        (:ranges (\n            ("
       << r.x0 << " " << r.y0 << " " << r.x1 << " " << r.y1 << ")\n          )\n        )\n    )\n";
  }
  os << extra << "  )\n";
  return os.str();
}

std::string BddlProblem(const Scene& s, const std::vector<Region>& regions,
                        const std::string& extra_regions, const std::string& obj_of_interest,
                        const std::string& init, const std::string& goal) {
  std::ostringstream os;
  os << "(define (problem LIBERO_Tabletop_Manipulation)\n  (:domain robosuite)\n  (:language "
     << s.instruction << ")\n"
     << RegionsBddl(regions, extra_regions) << "\n  (:fixtures\n";
  for (const EntitySpec& e : s.entities) {
    if (e.kind == EntityKind::kFixture) os << "    " << e.name << " - " << e.category << "\n";
  }
  os << "  )\n\n  (:objects\n";
  for (const EntitySpec& e : s.entities) {
    if (e.kind == EntityKind::kObject) os << "    " << e.name << " - " << e.category << "\n";
  }
  os << "  )\n\n  (:obj_of_interest\n"
     << obj_of_interest << "  )\n\n  (:init\n"
     << init << "  )\n\n  (:goal\n    " << goal << "\n  )\n\n)\n";
  return os.str();
}

std::array<double, 3> Sample(Rng& rng, const Region& r, double z) {
  return {rng.Uniform(r.x0, r.x1), rng.Uniform(r.y0, r.y1), z};
}

Scene PickPlace(Rng& rng) {
  Scene s;
  s.task = "pick_place";
  s.instruction = "put the red cube in the basket";
  s.entities = {{"red_cube_1", "red_cube", EntityKind::kObject, true, ""},
                {"basket_1", "basket", EntityKind::kObject, true, ""},
                {"blue_cube_1", "blue_cube", EntityKind::kObject, false, ""},
                {"green_cylinder_1", "green_cylinder", EntityKind::kObject, false, ""},
                {"main_table", "table", EntityKind::kFixture, false, ""}};
  const std::vector<Region> regions = {{"red_cube_region", -0.06, -0.2, 0.06, -0.1},
                                       {"basket_region", -0.05, 0.1, 0.05, 0.18},
                                       {"blue_cube_region", 0.12, -0.22, 0.2, -0.12},
                                       {"green_cylinder_region", -0.22, -0.05, -0.14, 0.05}};
  const auto cube = Sample(rng, regions[0], kTableZ + 0.02);
  const auto basket = Sample(rng, regions[1], kTableZ);
  const auto blue = Sample(rng, regions[2], kTableZ + 0.02);
  const double blue_yaw = rng.Uniform(-0.8, 0.8);
  const auto green = Sample(rng, regions[3], kTableZ + 0.03);
  XmlBuilder b;
  AddTable(b);
  AddCube(b, "red_cube_1", cube, 0, "0.85 0.1 0.1 1");
  AddBasket(b, "basket_1", basket);
  AddCube(b, "blue_cube_1", blue, blue_yaw, "0.1 0.2 0.85 1");
  AddCylinder(b, "green_cylinder_1", green, 0.02, 0.03, "0.1 0.7 0.2 1");
  AddGripper(b.os(), 0, {0.1, 0, kTableZ + 0.25});
  std::ostringstream act, contacts;
  AddGripperActuators(act, 0);
  contacts << "    <exclude body1=\"gripper0_finger1\" body2=\"gripper0_finger2\"/>\n";
  s.xml = AssembleXml(s.task, b.os().str(), act.str(), contacts.str());
  s.points["red_cube_1"] = cube;
  s.points["basket_1"] = basket;
  s.bddl_file_name = "put_the_red_cube_in_the_basket.bddl";
  s.bddl = BddlProblem(s, regions, "    (contain_region\n        (:target basket_1)\n    )\n",
                       "    red_cube_1\n    basket_1\n",
                       "    (On red_cube_1 main_table_red_cube_region)\n"
                       "    (On basket_1 main_table_basket_region)\n"
                       "    (On blue_cube_1 main_table_blue_cube_region)\n"
                       "    (On green_cylinder_1 main_table_green_cylinder_region)\n",
                       "(And (In red_cube_1 basket_1_contain_region))");
  return s;
}

Scene OpenDrawer(Rng& rng) {
  Scene s;
  s.task = "open_drawer";
  s.instruction = "open the top drawer of the cabinet";
  s.entities = {{"wooden_cabinet_1", "wooden_cabinet", EntityKind::kFixture, true, ""},
                {"blue_cube_1", "blue_cube", EntityKind::kObject, false, ""},
                {"yellow_block_1", "yellow_block", EntityKind::kObject, false, ""},
                {"main_table", "table", EntityKind::kFixture, false, ""}};
  const std::vector<Region> regions = {{"cabinet_region", -0.2, -0.04, -0.16, 0.04},
                                       {"blue_cube_region", 0.1, 0.2, 0.18, 0.28},
                                       {"yellow_block_region", 0.08, -0.26, 0.16, -0.18}};
  const auto cabinet = Sample(rng, regions[0], kTableZ);
  const auto blue = Sample(rng, regions[1], kTableZ + 0.02);
  XmlBuilder b;
  AddTable(b);
  AddCabinet(b, "wooden_cabinet_1", cabinet);
  AddCube(b, "blue_cube_1", blue, rng.Uniform(-0.8, 0.8), "0.1 0.2 0.85 1");
  // Drawn after the others: their placements stay those of earlier sample worlds.
  const auto block = Sample(rng, regions[2], kTableZ + 0.015);
  AddLBlock(b, "yellow_block_1", block, rng.Uniform(-3.0, 3.0), "0.9 0.8 0.15 1");
  AddGripper(b.os(), 0, {0.15, 0, kTableZ + 0.4});
  std::ostringstream act, contacts;
  AddGripperActuators(act, 0);
  contacts << "    <exclude body1=\"gripper0_finger1\" body2=\"gripper0_finger2\"/>\n";
  s.xml = AssembleXml(s.task, b.os().str(), act.str(), contacts.str());
  s.points["handle"] = {cabinet[0] + 0.15, cabinet[1], cabinet[2] + 0.25};
  s.bddl_file_name = "open_the_top_drawer_of_the_cabinet.bddl";
  s.bddl = BddlProblem(s, regions,
                       "    (top_region\n        (:target wooden_cabinet_1)\n    )\n"
                       "    (middle_region\n        (:target wooden_cabinet_1)\n    )\n"
                       "    (bottom_region\n        (:target wooden_cabinet_1)\n    )\n",
                       "    wooden_cabinet_1_top_region\n",
                       "    (On wooden_cabinet_1 main_table_cabinet_region)\n"
                       "    (On blue_cube_1 main_table_blue_cube_region)\n"
                       "    (On yellow_block_1 main_table_yellow_block_region)\n",
                       "(And (Open wooden_cabinet_1_top_region))");
  return s;
}

Scene BimanualInsert(Rng& rng) {
  Scene s;
  s.task = "bimanual_insert";
  s.instruction = "insert both tubes into the rack";
  s.num_arms = 2;
  s.entities = {{"tube_1", "tube", EntityKind::kObject, true, "left"},
                {"tube_2", "tube", EntityKind::kObject, true, "right"},
                {"rack_1", "rack", EntityKind::kObject, true, ""},
                {"green_cylinder_1", "green_cylinder", EntityKind::kObject, false, ""},
                {"main_table", "table", EntityKind::kFixture, false, ""}};
  const std::vector<Region> regions = {{"tube_1_region", -0.04, 0.2, 0.04, 0.26},
                                       {"tube_2_region", -0.04, -0.26, 0.04, -0.2},
                                       {"rack_region", -0.03, -0.02, 0.03, 0.02},
                                       {"green_cylinder_region", -0.22, -0.1, -0.16, 0.1}};
  const auto tube1 = Sample(rng, regions[0], kTableZ + 0.05);
  const auto tube2 = Sample(rng, regions[1], kTableZ + 0.05);
  const auto rack = Sample(rng, regions[2], kTableZ);
  const auto green = Sample(rng, regions[3], kTableZ + 0.03);
  XmlBuilder b;
  AddTable(b);
  AddCylinder(b, "tube_1", tube1, 0.015, 0.05, "0.9 0.6 0.1 1");
  AddCylinder(b, "tube_2", tube2, 0.015, 0.05, "0.9 0.2 0.6 1");
  AddRack(b, "rack_1", rack);
  AddCylinder(b, "green_cylinder_1", green, 0.02, 0.03, "0.1 0.7 0.2 1");
  AddGripper(b.os(), 0, {0.05, -0.3, kTableZ + 0.3});
  AddGripper(b.os(), 1, {0.05, 0.3, kTableZ + 0.3});
  std::ostringstream act, contacts;
  AddGripperActuators(act, 0);
  AddGripperActuators(act, 1);
  for (int a = 0; a < 2; ++a) {
    const std::string p = GripperPrefix(a);
    contacts << "    <exclude body1=\"" << p << "_finger1\" body2=\"" << p << "_finger2\"/>\n";
  }
  s.xml = AssembleXml(s.task, b.os().str(), act.str(), contacts.str());
  s.points["tube_1"] = tube1;
  s.points["tube_2"] = tube2;
  s.points["rack_1"] = rack;
  s.points["slot_1"] = {rack[0], rack[1] + 0.06, rack[2]};  // tube_1 (left arm)
  s.points["slot_2"] = {rack[0], rack[1] - 0.06, rack[2]};  // tube_2 (right arm)
  s.bddl_file_name = "insert_both_tubes_into_the_rack.bddl";
  s.bddl = BddlProblem(
      s, regions,
      "    (left_slot\n        (:target rack_1)\n    )\n"
      "    (right_slot\n        (:target rack_1)\n    )\n",
      "    tube_1\n    tube_2\n    rack_1\n",
      "    (On tube_1 main_table_tube_1_region)\n    (On tube_2 main_table_tube_2_region)\n"
      "    (On rack_1 main_table_rack_region)\n"
      "    (On green_cylinder_1 main_table_green_cylinder_region)\n",
      "(And (In tube_1 rack_1_left_slot) (In tube_2 rack_1_right_slot))");
  return s;
}

// ---- carry_occlude: real robosuite meshes.

const char* const kHandStl = "grippers/meshes/panda_gripper/hand.stl";
const char* const kPedestalStl = "mounts/meshes/rethink_mount/pedestal.stl";
const char* const kLink0Stl = "robots/panda/meshes/link0.stl";
// Scales to tabletop size: the hand stays 6.3 x 20.4 x 9.2 cm (6.3 cm fits the 8 cm opening),
// the pedestal becomes 15 x 14 x 19 cm, link0 16 x 13 x 10 cm.
constexpr double kHandScale = 1.0;
constexpr double kPedestalScale = 0.2;
constexpr double kLink0Scale = 0.7;
constexpr double kSmallBoxHalf = 0.0125;
constexpr double kPalmHalfHeight = 0.01;  // gripperK_palm half height

struct ZRange {
  double min_m = 0, max_m = 0;  // in the file's frame, before scaling
};

// Reads the z extent of an STL file (binary, or ASCII "vertex x y z" lines), the one number the
// scene needs from a mesh before MuJoCo compiles it: how far below the origin the mesh reaches,
// so the object is placed resting on the table.
StatusOr<ZRange> StlZRange(const std::filesystem::path& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return InvalidInput(what + ": mesh file not found: " + path.string());
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ZRange r{1e30, -1e30};
  auto add = [&r](double z) { r.min_m = std::min(r.min_m, z), r.max_m = std::max(r.max_m, z); };
  uint32_t n = 0;
  if (bytes.size() >= 84) std::memcpy(&n, bytes.data() + 80, 4);  // little-endian hosts only
  if (bytes.size() >= 84 && bytes.size() == 84 + 50ull * n) {
    for (uint32_t t = 0; t < n; ++t) {
      for (int k = 0; k < 3; ++k) {
        float z = 0;
        std::memcpy(&z, bytes.data() + 84 + 50ull * t + 12 + 12 * k + 8, 4);
        add(z);
      }
    }
  } else {
    std::istringstream text(bytes);
    for (std::string word; text >> word;) {
      double x, y, z;
      if (word == "vertex" && text >> x >> y >> z) add(z);
    }
  }
  if (!(r.min_m <= r.max_m) || !std::isfinite(r.min_m) || !std::isfinite(r.max_m))
    return InvalidInput(what + ": " + path.string() + " is not an STL mesh with vertices");
  return r;
}

std::string MeshAsset(const std::string& name, const std::filesystem::path& file, double scale) {
  return "    <mesh name=\"" + name + "\" file=\"" + file.string() + "\" scale=\"" +
         V3(scale, scale, scale) + "\"/>\n";
}

// Upside down (rotated by pi about x: the flat finger-mount face is the one that rests stably),
// then yawed by `yaw` about world z: MJCF wxyz of yaw(yaw) * rotx(pi).
std::string FlippedYawQuat(double yaw) {
  return "0 " + F(std::cos(yaw / 2)) + " " + F(std::sin(yaw / 2)) + " 0";
}

// The z extents of the three STL files, in CarryOccludeMeshFiles() order; InvalidInput names the
// folder or the file that is missing.
StatusOr<std::array<ZRange, 3>> ReadCarryMeshes(const std::filesystem::path& dir) {
  const std::string what = "carry_occlude (--mesh-assets " + dir.string() + ")";
  if (!std::filesystem::is_directory(dir)) {
    return InvalidInput(what + ": folder not found; it must hold robosuite 1.4's " + kHandStl +
                        ", " + kPedestalStl + " and " + kLink0Stl);
  }
  std::array<ZRange, 3> z;
  const char* const files[3] = {kHandStl, kPedestalStl, kLink0Stl};
  for (int i = 0; i < 3; ++i) {
    GP_ASSIGN_OR_RETURN(z[i], StlZRange(dir / files[i], what));
  }
  return z;
}

// Placements of carry_occlude, resting on the table (body z from the meshes' z extents).
struct CarryPlacement {
  double turn_rad = 0, grasp_yaw_rad = 0, box_yaw = 0, pedestal_yaw = 0, link_yaw = 0;
  std::array<double, 3> hand{}, box{}, pedestal{}, link{};
};

const std::vector<Region>& CarryRegions() {
  static const std::vector<Region> regions = {{"hand_region", 0.13, -0.27, 0.17, -0.23},
                                              {"small_box_region", -0.02, -0.04, 0.02, 0.04},
                                              {"pedestal_region", -0.24, 0.1, -0.2, 0.14},
                                              {"link_region", -0.24, -0.14, -0.2, -0.1}};
  return regions;
}

CarryPlacement DrawCarryPlacement(Rng& rng, const std::array<ZRange, 3>& z) {
  const auto& r = CarryRegions();
  CarryPlacement p;
  // The turn is drawn first; the start yaw makes the hand end broadside to the camera (its long
  // axis within 5 degrees of world y) for every turn, which is what hides the box.
  p.turn_rad = rng.Uniform(65.0, 85.0) * M_PI / 180.0;
  p.grasp_yaw_rad = M_PI / 2 - p.turn_rad + rng.Uniform(-0.087, 0.087);
  p.hand = Sample(rng, r[0], kTableZ + kHandScale * z[0].max_m);  // upside down: max rests
  p.box = Sample(rng, r[1], kTableZ + kSmallBoxHalf);
  p.box_yaw = rng.Uniform(-0.5, 0.5);
  p.pedestal = Sample(rng, r[2], kTableZ - kPedestalScale * z[1].min_m);
  p.pedestal_yaw = rng.Uniform(-0.15, 0.15);  // its +x extent stays 5 cm behind the carry
  p.link = Sample(rng, r[3], kTableZ - kLink0Scale * z[2].min_m);
  p.link_yaw = rng.Uniform(-0.4, 0.4);
  return p;
}

std::string CarryOccludeXml(const std::filesystem::path& dir, const CarryPlacement& p) {
  std::ostringstream assets;
  assets << MeshAsset("panda_hand_1_mesh", dir / kHandStl, kHandScale)
         << MeshAsset("pedestal_1_mesh", dir / kPedestalStl, kPedestalScale)
         << MeshAsset("panda_link0_1_mesh", dir / kLink0Stl, kLink0Scale);
  const std::string contact = kObjectContact;
  XmlBuilder b;
  AddTable(b, /*plane_top=*/true);
  // Hand yaw = grasp yaw + 90 deg: its 6.3 cm width lies across the fingers (gripper y).
  b.BeginEntityQuat("panda_hand_1", p.hand, FlippedYawQuat(p.grasp_yaw_rad + M_PI / 2), true);
  b.MeshGeom("panda_hand_1_mesh", "0.85 0.85 0.88 1", contact + " mass=\"0.3\"");
  b.EndBody();
  b.BeginEntity("small_box_1", p.box, p.box_yaw, true);
  b.Geom("box", "0 0 0", V3(kSmallBoxHalf, kSmallBoxHalf, kSmallBoxHalf), "0.9 0.45 0.1 1",
         contact + " mass=\"0.05\"");
  b.EndBody();
  b.BeginEntity("pedestal_1", p.pedestal, p.pedestal_yaw, true);
  b.MeshGeom("pedestal_1_mesh", "0.25 0.25 0.28 1", contact + " mass=\"2\"");
  b.EndBody();
  b.BeginEntity("panda_link0_1", p.link, p.link_yaw, true);
  b.MeshGeom("panda_link0_1_mesh", "0.92 0.92 0.92 1", contact + " mass=\"1\"");
  b.EndBody();
  AddGripper(b.os(), 0, {0.1, 0, kTableZ + 0.25});
  std::ostringstream act, contacts;
  AddGripperActuators(act, 0);
  contacts << "    <exclude body1=\"gripper0_finger1\" body2=\"gripper0_finger2\"/>\n";
  return AssembleXml("carry_occlude", b.os().str(), act.str(), contacts.str(), assets.str());
}

// The key points and scalars of the scripted demo (demo.cc CarryOccludeScript).
void SetCarryPoints(const CarryPlacement& p, double hand_height_m, Scene& s) {
  // Grip site at grasp: the palm 8 mm above the hand's top, the pads over its upper 4.7 cm.
  const double grasp_z = kTableZ + hand_height_m - (kGripSiteBelowBase - kPalmHalfHeight) + 0.008;
  s.points["panda_hand_1"] = p.hand;
  s.points["small_box_1"] = p.box;
  s.points["grasp"] = {p.hand[0], p.hand[1], grasp_z};
  // Set down broadside 6.5 cm in front of the box (towards the camera at +x): the 9.2 cm tall
  // hand then covers the 2.5 cm box from agentview's 36 degree elevation.
  s.points["set_down"] = {p.box[0] + 0.065, p.box[1], grasp_z};
  // The carry passes 16-20 cm in front of the static objects, lifted 11 cm, across both.
  s.points["carry_start"] = {-0.04, -0.26, grasp_z + 0.11};
  s.points["carry_end"] = {-0.04, 0.24, grasp_z + 0.11};
  s.values["carry_turn_rad"] = p.turn_rad;
  s.values["grasp_yaw_rad"] = p.grasp_yaw_rad;
  s.values["panda_hand_1_rest_z"] = p.hand[2];
}

StatusOr<Scene> CarryOcclude(Rng& rng, const SceneOptions& options) {
  Scene s;
  s.task = "carry_occlude";
  s.instruction = "put the robot hand down in front of the small box";
  s.entities = {{"panda_hand_1", "robot_hand", EntityKind::kObject, true, ""},
                {"small_box_1", "small_box", EntityKind::kObject, true, ""},
                {"pedestal_1", "pedestal", EntityKind::kObject, false, ""},
                {"panda_link0_1", "robot_link", EntityKind::kObject, false, ""},
                {"main_table", "table", EntityKind::kFixture, false, ""}};
  // MuJoCo reads the meshes from the temporary folder the XML is loaded from: absolute paths.
  const std::filesystem::path dir =
      std::filesystem::absolute(options.mesh_assets_dir).lexically_normal();
  GP_ASSIGN_OR_RETURN(const auto z, ReadCarryMeshes(dir));
  const CarryPlacement p = DrawCarryPlacement(rng, z);
  s.xml = CarryOccludeXml(dir, p);
  SetCarryPoints(p, kHandScale * (z[0].max_m - z[0].min_m), s);

  s.bddl_file_name = "put_the_robot_hand_down_in_front_of_the_small_box.bddl";
  std::vector<Region> regions = CarryRegions();
  regions.push_back(
      {"hand_goal_region", p.box[0] + 0.04, p.box[1] - 0.04, p.box[0] + 0.12, p.box[1] + 0.04});
  s.bddl = BddlProblem(s, regions, "", "    panda_hand_1\n    small_box_1\n",
                       "    (On panda_hand_1 main_table_hand_region)\n"
                       "    (On small_box_1 main_table_small_box_region)\n"
                       "    (On pedestal_1 main_table_pedestal_region)\n"
                       "    (On panda_link0_1 main_table_link_region)\n",
                       "(And (On panda_hand_1 main_table_hand_goal_region))");
  return s;
}

}  // namespace

const std::vector<std::string>& AllTasks() {
  static const std::vector<std::string> tasks = {"pick_place", "open_drawer", "bimanual_insert"};
  return tasks;
}

const std::vector<std::string>& KnownTasks() {
  static const std::vector<std::string> tasks = {"pick_place", "open_drawer", "bimanual_insert",
                                                 "carry_occlude"};
  return tasks;
}

const std::vector<std::string>& CarryOccludeMeshFiles() {
  static const std::vector<std::string> files = {kHandStl, kPedestalStl, kLink0Stl};
  return files;
}

std::string ArmName(int arm) { return arm == 0 ? "right" : "left"; }
std::string GripperPrefix(int arm) { return "gripper" + std::to_string(arm); }
std::string RobotPrefix(int arm) { return "robot" + std::to_string(arm); }

StatusOr<Scene> BuildScene(const std::string& task, uint64_t seed, const SceneOptions& options) {
  // Each task draws from its own stream so adding a task never moves another's placements.
  uint64_t task_salt = 0;
  for (char c : task) task_salt = task_salt * 131 + static_cast<unsigned char>(c);
  Rng rng(seed * 0x9E3779B97F4A7C15ull ^ task_salt);
  if (task == "pick_place") return PickPlace(rng);
  if (task == "open_drawer") return OpenDrawer(rng);
  if (task == "bimanual_insert") return BimanualInsert(rng);
  if (task == "carry_occlude") return CarryOcclude(rng, options);
  return InvalidInput("unknown sample task '" + task +
                      "' (expected pick_place, open_drawer, bimanual_insert or carry_occlude)");
}

}  // namespace giftprep::samples

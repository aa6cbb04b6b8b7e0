#include "samples/sim/ground_truth.h"

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

namespace giftprep::samples {
namespace {

using nlohmann::json;

// [T, N, width] slices of a flat array as nested JSON lists.
json Nested(const std::vector<double>& v, int frames, int n, int width) {
  json out = json::array();
  for (int t = 0; t < frames; ++t) {
    json row = json::array();
    for (int i = 0; i < n; ++i) {
      const auto it = v.begin() + (static_cast<size_t>(t) * n + i) * width;
      row.push_back(std::vector<double>(it, it + width));
    }
    out.push_back(std::move(row));
  }
  return out;
}

const char* KindName(EntityKind k) { return k == EntityKind::kObject ? "object" : "fixture"; }

}  // namespace

Status WriteFileAtomically(const std::string& path, const std::string& bytes) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(fs::path(path).parent_path(), ec);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.close();
    if (!f) {
      fs::remove(tmp, ec);
      return IoError(path + ": cannot write");
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) return IoError(path + ": cannot rename into place: " + ec.message());
  return Status::Ok();
}

Status WriteNpyU8(const std::string& path, const std::vector<uint8_t>& data,
                  const std::vector<int64_t>& shape) {
  std::string dims;
  for (int64_t d : shape) dims += std::to_string(d) + ", ";
  if (shape.size() > 1) dims.resize(dims.size() - 1);  // "(T, H, W)" ; "(N,)" for 1-D
  std::string header = "{'descr': '|u1', 'fortran_order': False, 'shape': (" +
                       (shape.size() == 1 ? dims.substr(0, dims.size() - 1) : dims) + "), }";
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header.push_back('\n');
  std::string bytes = "\x93NUMPY";
  bytes.push_back('\x01');
  bytes.push_back('\x00');
  bytes.push_back(static_cast<char>(header.size() & 0xff));
  bytes.push_back(static_cast<char>(header.size() >> 8));
  bytes += header;
  bytes.append(reinterpret_cast<const char*>(data.data()), data.size());
  return WriteFileAtomically(path, bytes);
}

Status WriteGroundTruth(const std::string& out_dir, const Scene& scene, uint64_t seed,
                        const std::vector<DemoRecord>& demos) {
  json j;
  j["schema"] = "giftprep.samples.ground_truth";
  j["schema_version"] = kGroundTruthSchemaVersion;
  j["conventions"] = {
      {"units", "metres, radians"},
      {"world_from_entity", "[x, y, z, qw, qx, qy, qz]: entity root body in world, MuJoCo wxyz"},
      {"world_from_ee", "[x, y, z, qw, qx, qy, qz]: end-effector site in world, wxyz"},
      {"cam_from_world", "row-major R (9) then t (3), OpenCV camera axes (+z forward, y down)"},
      {"images", "upright (row 0 = top); LIBERO files store them bottom-up"},
      {"closure", "0 open .. 1 closed (finger travel)"},
      {"frames", "frame t = row t of the HDF5 states / actions (state before action t)"}};
  j["task"] = scene.task;
  j["instruction"] = scene.instruction;
  j["seed"] = seed;
  j["bddl_file_name"] = scene.bddl_file_name;
  j["files"] = {{"libero", "libero/" + scene.task + "_demo.hdf5"},
                {"robomimic", "robomimic/" + scene.task + ".hdf5"},
                {"robosuite", "robosuite/" + scene.task + "/demo.hdf5"}};
  json entities = json::array();
  for (size_t e = 0; e < scene.entities.size(); ++e) {
    const EntitySpec& s = scene.entities[e];
    entities.push_back({{"name", s.name},
                        {"instance_id", e + 1},
                        {"kind", KindName(s.kind)},
                        {"category", s.category},
                        {"relevant", s.relevant},
                        {"arm", s.arm},
                        {"root_body", s.name + "_main"}});
  }
  j["entities"] = entities;
  json ees = json::array();
  for (int a = 0; a < scene.num_arms; ++a) {
    ees.push_back({{"name", GripperPrefix(a)},
                   {"kind", "end_effector"},
                   {"arm", ArmName(a)},
                   {"site", GripperPrefix(a) + "_grip_site"},
                   {"finger_joints",
                    {GripperPrefix(a) + "_finger_joint1", GripperPrefix(a) + "_finger_joint2"}},
                   {"camera", RobotPrefix(a) + "_eye_in_hand"}});
  }
  j["end_effectors"] = ees;
  json jd = json::array();
  for (size_t i = 0; i < demos.size(); ++i) {
    const DemoRecord& d = demos[i];
    const int T = d.num_frames, A = d.num_arms;
    const int E = static_cast<int>(scene.entities.size());
    const int V = static_cast<int>(d.views.size());
    json demo;
    demo["name"] = "demo_" + std::to_string(i);
    demo["robosuite_name"] = "demo_" + std::to_string(i + 1);
    demo["num_frames"] = T;
    demo["success"] = d.success;
    demo["scripted_failure"] = d.scripted_failure;
    demo["first_contact"] = {{"entity", d.first_contact},
                             {"frame", d.first_contact_frame},
                             {"arm", d.first_contact_arm < 0 ? "" : ArmName(d.first_contact_arm)}};
    json events = json::array();
    for (int t = 0; t < T; ++t) {
      for (int a = 0; a < A; ++a) {
        for (int e = 0; e < E; ++e) {
          const size_t k = (static_cast<size_t>(t) * A + a) * E + e;
          const uint8_t now = d.contact[k];
          const uint8_t before = t == 0 ? 0 : d.contact[k - static_cast<size_t>(A) * E];
          if (now != before) {
            events.push_back({{"frame", t},
                              {"end_effector", GripperPrefix(a)},
                              {"entity", scene.entities[e].name},
                              {"event", now ? "begin" : "end"}});
          }
        }
      }
    }
    demo["contact_events"] = events;
    demo["noop"] = d.noop;
    json cams = json::array();
    for (int v = 0; v < V; ++v) {
      const CameraModel& c = d.cameras[v];
      json cam = {{"name", d.views[v]}, {"width", c.width}, {"height", c.height}, {"fx", c.fx},
                  {"fy", c.fy},         {"cx", c.cx},       {"cy", c.cy}};
      if (!d.goal_masks.empty()) {
        const std::string file =
            scene.task + "/demo_" + std::to_string(i) + "_goal_mask_" + d.views[v] + ".npy";
        GP_RETURN_IF_ERROR(WriteNpyU8(out_dir + "/ground_truth/" + file, d.goal_masks[v],
                                      {T, d.image_size, d.image_size}));
        cam["goal_mask_file"] = file;
      }
      cams.push_back(cam);
    }
    demo["cameras"] = cams;
    json frames;
    std::vector<double> time;
    for (int t = 0; t < T; ++t) time.push_back(d.states[static_cast<size_t>(t) * d.state_dim]);
    frames["time"] = time;
    frames["world_from_entity"] = Nested(d.world_from_entity, T, E, 7);
    frames["world_from_ee"] = Nested(d.world_from_ee, T, A, 7);
    frames["closure"] = Nested(d.closure, T, A, 1);
    frames["cam_from_world"] = Nested(d.cam_from_world, T, V, 12);
    if (!d.articulation.empty()) {
      frames["articulation"] = {{"wooden_cabinet_1_top_level_joint", d.articulation}};
    }
    demo["frames"] = frames;
    jd.push_back(std::move(demo));
  }
  j["demos"] = jd;
  return WriteFileAtomically(out_dir + "/ground_truth/" + scene.task + ".json", j.dump(1) + "\n");
}

}  // namespace giftprep::samples

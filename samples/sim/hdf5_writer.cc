#include "samples/sim/hdf5_writer.h"

#include <hdf5.h>
#include <mujoco/mujoco.h>

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

namespace giftprep::samples {
namespace {

// Owns an HDF5 identifier and closes it with the matching function.
class Hid {
 public:
  Hid(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  ~Hid() {
    if (id_ >= 0) close_(id_);
  }
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

class Writer {
 public:
  explicit Writer(std::string path) : path_(std::move(path)) {}

  Status Open(const std::string& tmp) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    fcpl_ = H5Pcreate(H5P_FILE_CREATE);
    H5Pset_obj_track_times(fcpl_, false);
    gcpl_ = H5Pcreate(H5P_GROUP_CREATE);
    H5Pset_obj_track_times(gcpl_, false);
    dcpl_ = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_obj_track_times(dcpl_, false);
    file_ = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, fcpl_, H5P_DEFAULT);
    if (file_ < 0) return IoError(path_ + ": cannot create HDF5 file");
    return Status::Ok();
  }
  ~Writer() {
    if (file_ >= 0) H5Fclose(file_);
    for (hid_t p : {fcpl_, gcpl_, dcpl_}) {
      if (p >= 0) H5Pclose(p);
    }
  }
  Status Close() {
    const herr_t rc = H5Fclose(file_);
    file_ = -1;
    if (rc < 0) return IoError(path_ + ": closing the HDF5 file failed");
    return Status::Ok();
  }
  hid_t file() const { return file_; }

  StatusOr<hid_t> Group(hid_t parent, const std::string& name) {
    hid_t g = H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, gcpl_, H5P_DEFAULT);
    if (g < 0) return IoError(path_ + ": cannot create group " + name);
    groups_.push_back(g);
    return g;
  }
  void CloseGroups() {
    for (hid_t g : groups_) H5Gclose(g);
    groups_.clear();
  }

  Status StrAttr(hid_t obj, const std::string& name, const std::string& value) {
    Hid type(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(type.get(), H5T_VARIABLE);
    H5Tset_cset(type.get(), H5T_CSET_UTF8);
    Hid space(H5Screate(H5S_SCALAR), H5Sclose);
    Hid attr(H5Acreate2(obj, name.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
             H5Aclose);
    const char* p = value.c_str();
    if (!attr.ok() || H5Awrite(attr.get(), type.get(), &p) < 0) {
      return IoError(path_ + ": cannot write attribute " + name);
    }
    return Status::Ok();
  }
  Status IntAttr(hid_t obj, const std::string& name, int64_t value) {
    Hid space(H5Screate(H5S_SCALAR), H5Sclose);
    Hid attr(H5Acreate2(obj, name.c_str(), H5T_STD_I64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
             H5Aclose);
    if (!attr.ok() || H5Awrite(attr.get(), H5T_NATIVE_INT64, &value) < 0) {
      return IoError(path_ + ": cannot write attribute " + name);
    }
    return Status::Ok();
  }
  Status DoublesAttr(hid_t obj, const std::string& name, const std::vector<double>& v) {
    const hsize_t n = v.size();
    Hid space(H5Screate_simple(1, &n, nullptr), H5Sclose);
    Hid attr(H5Acreate2(obj, name.c_str(), H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
             H5Aclose);
    if (!attr.ok() || H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, v.data()) < 0) {
      return IoError(path_ + ": cannot write attribute " + name);
    }
    return Status::Ok();
  }
  Status Dataset(hid_t loc, const std::string& name, hid_t file_type, hid_t mem_type,
                 const void* data, const std::vector<hsize_t>& dims) {
    Hid space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
    Hid ds(H5Dcreate2(loc, name.c_str(), file_type, space.get(), H5P_DEFAULT, dcpl_, H5P_DEFAULT),
           H5Dclose);
    if (!ds.ok() || H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) {
      return IoError(path_ + ": cannot write dataset " + name);
    }
    return Status::Ok();
  }
  Status Doubles(hid_t loc, const std::string& name, const std::vector<double>& v, hsize_t rows) {
    const hsize_t cols = rows == 0 ? 0 : v.size() / rows;
    return Dataset(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v.data(), {rows, cols});
  }
  Status Bytes(hid_t loc, const std::string& name, const std::vector<uint8_t>& v,
               const std::vector<hsize_t>& dims) {
    return Dataset(loc, name, H5T_STD_U8LE, H5T_NATIVE_UINT8, v.data(), dims);
  }
  // Image stacks [T, H, W, 3]: one chunk per frame, gzip level 1 (as robomimic's image datasets).
  Status Images(hid_t loc, const std::string& name, const std::vector<uint8_t>& v,
                const std::vector<hsize_t>& dims) {
    Hid dcpl(H5Pcopy(dcpl_), H5Pclose);
    const hsize_t chunk[4] = {1, dims[1], dims[2], dims[3]};
    H5Pset_chunk(dcpl.get(), 4, chunk);
    H5Pset_deflate(dcpl.get(), 1);
    Hid space(H5Screate_simple(4, dims.data(), nullptr), H5Sclose);
    Hid ds(H5Dcreate2(loc, name.c_str(), H5T_STD_U8LE, space.get(), H5P_DEFAULT, dcpl.get(),
                      H5P_DEFAULT),
           H5Dclose);
    if (!ds.ok() ||
        H5Dwrite(ds.get(), H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
      return IoError(path_ + ": cannot write dataset " + name);
    }
    return Status::Ok();
  }

 private:
  std::string path_;
  hid_t file_ = -1, fcpl_ = -1, gcpl_ = -1, dcpl_ = -1;
  std::vector<hid_t> groups_;
};

// Writes via `body` into a temporary file renamed over `path` on success.
template <typename Body>
Status WriteAtomically(const std::string& path, Body body) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path parent = fs::path(path).parent_path();
  if (!parent.empty()) fs::create_directories(parent, ec);
  const std::string tmp = path + ".tmp";
  Status st;
  {
    Writer w(path);
    st = w.Open(tmp);
    if (st.ok()) st = body(w);
    w.CloseGroups();
    if (st.ok()) st = w.Close();
  }
  if (!st.ok()) {
    fs::remove(tmp, ec);
    return st;
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return IoError(path + ": cannot rename into place: " + ec.message());
  }
  return Status::Ok();
}

std::vector<uint8_t> FlipRows(const std::vector<uint8_t>& images, int frames, int size) {
  std::vector<uint8_t> out(images.size());
  const size_t row = static_cast<size_t>(size) * 3;
  for (int t = 0; t < frames; ++t) {
    const size_t base = static_cast<size_t>(t) * size * row;
    for (int y = 0; y < size; ++y) {
      std::copy_n(images.begin() + base + y * row, row, out.begin() + base + (size - 1 - y) * row);
    }
  }
  return out;
}

// Columns [arm*width, (arm+1)*width) of a [T, A*width] array.
std::vector<double> ArmColumns(const std::vector<double>& v, int frames, int arms, int width,
                               int arm) {
  std::vector<double> out;
  out.reserve(static_cast<size_t>(frames) * width);
  for (int t = 0; t < frames; ++t) {
    const auto it = v.begin() + (static_cast<size_t>(t) * arms + arm) * width;
    out.insert(out.end(), it, it + width);
  }
  return out;
}

std::vector<hsize_t> ImageDims(const DemoRecord& d) {
  return {static_cast<hsize_t>(d.num_frames), static_cast<hsize_t>(d.image_size),
          static_cast<hsize_t>(d.image_size), 3};
}

int64_t TotalFrames(const std::vector<DemoRecord>& demos) {
  int64_t n = 0;
  for (const auto& d : demos) n += d.num_frames;
  return n;
}

Status CommonDemoData(Writer& w, hid_t g, const DemoRecord& d) {
  const hsize_t T = d.num_frames;
  GP_RETURN_IF_ERROR(w.Doubles(g, "actions", d.actions, T));
  GP_RETURN_IF_ERROR(w.Doubles(g, "states", d.states, T));
  GP_RETURN_IF_ERROR(w.Bytes(g, "rewards", d.rewards, {T}));
  GP_RETURN_IF_ERROR(w.Bytes(g, "dones", d.dones, {T}));
  GP_RETURN_IF_ERROR(w.IntAttr(g, "num_samples", d.num_frames));
  GP_RETURN_IF_ERROR(w.StrAttr(g, "model_file", d.model_file));
  return Status::Ok();
}

std::string EnvName(const Scene& s) { return "GiftprepSample_" + s.task; }

}  // namespace

std::string LiberoProblemInfo(const Scene& scene) {
  nlohmann::json j = {{"problem_name", "libero_tabletop_manipulation"},
                      {"domain_name", "robosuite"},
                      {"language_instruction", scene.instruction}};
  return j.dump();
}

std::string EnvArgs(const Scene& scene) {
  nlohmann::json kwargs = {
      {"robots", scene.num_arms == 2 ? nlohmann::json{"FloatingGripper", "FloatingGripper"}
                                     : nlohmann::json{"FloatingGripper"}},
      {"control_freq", 20},
      {"camera_names", scene.num_arms == 2
                           ? nlohmann::json{"agentview", "robot0_eye_in_hand", "robot1_eye_in_hand"}
                           : nlohmann::json{"agentview", "robot0_eye_in_hand"}},
      {"camera_heights", kImageSize},
      {"camera_widths", kImageSize},
      {"controller_configs",
       {{"type", "GIFTPREP_DELTA_SITE"},
        {"action_layout", "per arm [dx,dy,dz,droll,dpitch,dyaw,gripper], metres/radians"},
        {"arm_order",
         scene.num_arms == 2 ? nlohmann::json{"right", "left"} : nlohmann::json{"right"}}}},
      {"bddl_file_name", scene.bddl_file_name}};
  // The MuJoCo that simulated the demos, as robomimic-style files may say.
  nlohmann::json j = {{"env_name", EnvName(scene)},
                      {"type", 1},
                      {"env_kwargs", kwargs},
                      {"mujoco_version", mj_versionString()}};
  return j.dump();
}

Status WriteLiberoHdf5(const std::string& path, const Scene& scene,
                       const std::vector<DemoRecord>& demos) {
  return WriteAtomically(path, [&](Writer& w) -> Status {
    GP_ASSIGN_OR_RETURN(hid_t data, w.Group(w.file(), "data"));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "problem_info", LiberoProblemInfo(scene)));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "bddl_file_name", scene.bddl_file_name));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "bddl_file_content", scene.bddl));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "env_args", EnvArgs(scene)));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "macros_image_convention", "opengl"));
    GP_RETURN_IF_ERROR(w.IntAttr(data, "num_demos", static_cast<int64_t>(demos.size())));
    GP_RETURN_IF_ERROR(w.IntAttr(data, "total", TotalFrames(demos)));
    for (size_t i = 0; i < demos.size(); ++i) {
      const DemoRecord& d = demos[i];
      const hsize_t T = d.num_frames;
      GP_ASSIGN_OR_RETURN(hid_t g, w.Group(data, "demo_" + std::to_string(i)));
      GP_RETURN_IF_ERROR(CommonDemoData(w, g, d));
      GP_RETURN_IF_ERROR(w.Doubles(g, "robot_states", d.robot_states, T));
      const std::vector<double> init(d.states.begin(), d.states.begin() + d.state_dim);
      GP_RETURN_IF_ERROR(w.DoublesAttr(g, "init_state", init));
      GP_ASSIGN_OR_RETURN(hid_t obs, w.Group(g, "obs"));
      if (d.image_size > 0) {
        GP_RETURN_IF_ERROR(w.Images(obs, "agentview_rgb",
                                    FlipRows(d.agentview_rgb, d.num_frames, d.image_size),
                                    ImageDims(d)));
        for (int a = 0; a < d.num_arms; ++a) {
          const std::string key = a == 0 ? "eye_in_hand_rgb" : "robot1_eye_in_hand_rgb";
          GP_RETURN_IF_ERROR(w.Images(
              obs, key, FlipRows(d.eye_in_hand_rgb[a], d.num_frames, d.image_size), ImageDims(d)));
        }
      }
      GP_RETURN_IF_ERROR(w.Doubles(obs, "ee_pos", d.ee_pos, T));
      GP_RETURN_IF_ERROR(w.Doubles(obs, "ee_ori", d.ee_ori, T));
      GP_RETURN_IF_ERROR(w.Doubles(obs, "gripper_states", d.gripper_states, T));
      GP_RETURN_IF_ERROR(w.Doubles(obs, "joint_states", d.joint_states, T));
    }
    return Status::Ok();
  });
}

Status WriteRobomimicHdf5(const std::string& path, const Scene& scene,
                          const std::vector<DemoRecord>& demos) {
  return WriteAtomically(path, [&](Writer& w) -> Status {
    GP_ASSIGN_OR_RETURN(hid_t data, w.Group(w.file(), "data"));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "env_args", EnvArgs(scene)));
    GP_RETURN_IF_ERROR(w.IntAttr(data, "total", TotalFrames(demos)));
    for (size_t i = 0; i < demos.size(); ++i) {
      const DemoRecord& d = demos[i];
      const int T = d.num_frames, A = d.num_arms;
      GP_ASSIGN_OR_RETURN(hid_t g, w.Group(data, "demo_" + std::to_string(i)));
      GP_RETURN_IF_ERROR(CommonDemoData(w, g, d));
      GP_ASSIGN_OR_RETURN(hid_t obs, w.Group(g, "obs"));
      if (d.image_size > 0) {
        GP_RETURN_IF_ERROR(w.Images(obs, "agentview_image", d.agentview_rgb, ImageDims(d)));
      }
      for (int a = 0; a < A; ++a) {
        const std::string r = RobotPrefix(a) + "_";
        if (d.image_size > 0) {
          GP_RETURN_IF_ERROR(
              w.Images(obs, r + "eye_in_hand_image", d.eye_in_hand_rgb[a], ImageDims(d)));
        }
        GP_RETURN_IF_ERROR(w.Doubles(obs, r + "eef_pos", ArmColumns(d.ee_pos, T, A, 3, a), T));
        GP_RETURN_IF_ERROR(
            w.Doubles(obs, r + "eef_quat", ArmColumns(d.ee_quat_xyzw, T, A, 4, a), T));
        GP_RETURN_IF_ERROR(
            w.Doubles(obs, r + "gripper_qpos", ArmColumns(d.gripper_states, T, A, 2, a), T));
        GP_RETURN_IF_ERROR(
            w.Doubles(obs, r + "joint_pos", ArmColumns(d.joint_states, T, A, 4, a), T));
      }
    }
    return Status::Ok();
  });
}

Status WriteRobosuiteHdf5(const std::string& path, const Scene& scene,
                          const std::vector<DemoRecord>& demos) {
  return WriteAtomically(path, [&](Writer& w) -> Status {
    GP_ASSIGN_OR_RETURN(hid_t data, w.Group(w.file(), "data"));
    // A fixed date keeps the file a function of the seed (robosuite writes month-day-year).
    GP_RETURN_IF_ERROR(w.StrAttr(data, "date", "1-1-2026"));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "time", "0:0:0"));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "repository_version", "giftprep-samples 0.1.0"));
    GP_RETURN_IF_ERROR(w.StrAttr(data, "env", EnvName(scene)));
    GP_RETURN_IF_ERROR(
        w.StrAttr(data, "env_info", nlohmann::json::parse(EnvArgs(scene))["env_kwargs"].dump()));
    for (size_t i = 0; i < demos.size(); ++i) {
      const DemoRecord& d = demos[i];
      GP_ASSIGN_OR_RETURN(hid_t g, w.Group(data, "demo_" + std::to_string(i + 1)));
      GP_RETURN_IF_ERROR(w.StrAttr(g, "model_file", d.model_file));
      GP_RETURN_IF_ERROR(w.Doubles(g, "states", d.states, d.num_frames));
      GP_RETURN_IF_ERROR(w.Doubles(g, "actions", d.actions, d.num_frames));
    }
    return Status::Ok();
  });
}

}  // namespace giftprep::samples

// HDF5 source readers. See hdf5_source.h for the decisions.
#include "stages/replay/hdf5_source.h"

#include <hdf5.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>
#include <utility>

#include "pipeline/isolation.h"
#include "stages/replay/bddl.h"
#include "stages/replay/robocasa_meta.h"

namespace giftprep::replay {
namespace {

// Owns one HDF5 identifier and closes it with the matching H5*close.
class Hid {
 public:
  Hid() = default;
  Hid(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  Hid(Hid&& other) noexcept : id_(other.id_), close_(other.close_) { other.id_ = -1; }
  Hid& operator=(Hid&& other) noexcept {
    if (this != &other) {
      Reset();
      id_ = std::exchange(other.id_, -1);
      close_ = other.close_;
    }
    return *this;
  }
  ~Hid() { Reset(); }

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  void Reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = -1;
  }
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

// Debian's HDF5 is not built thread-safe: every public entry point holds this lock.
std::mutex& Hdf5Mutex() {
  static std::mutex mu;
  return mu;
}

// Called on every entry (under the lock): thread-safe HDF5 builds keep the setting per thread.
void SilenceHdf5Errors() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// Error helpers: "FILE: HDF5_PATH: message".
Status Bad(const std::string& file, const std::string& hpath, const std::string& message) {
  return InvalidInput(file + ": " + hpath + ": " + message);
}

std::string DemoPath(const std::string& demo) { return "/data/" + demo; }

StatusOr<Hid> OpenFile(const std::string& path) {
  SilenceHdf5Errors();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return NotFound(path + ": no such file");
  if (std::filesystem::is_directory(path, ec)) {
    return InvalidInput(path + ": is a directory, not an HDF5 file");
  }
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    return InvalidInput(path + ": not a readable HDF5 file (no HDF5 signature)");
  }
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) {
    return InvalidInput(path + ": not a readable HDF5 file (truncated or corrupt)");
  }
  return Hid(f, H5Fclose);
}

// True when `name` (one path component) is a link in group `loc`.
bool HasChild(hid_t loc, const std::string& name) {
  return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0;
}

bool HasAttr(hid_t obj, const std::string& name) { return H5Aexists(obj, name.c_str()) > 0; }

// Opens the group or dataset at absolute `hpath`, checking each component so that the error names
// what is missing.
StatusOr<Hid> OpenObject(hid_t file, const std::string& file_label, const std::string& hpath,
                         bool want_group) {
  const char* kind = want_group ? "group" : "dataset";
  std::string prefix;
  std::stringstream parts(hpath);
  std::string part;
  while (std::getline(parts, part, '/')) {
    if (part.empty()) continue;
    prefix += "/" + part;
    htri_t e = H5Lexists(file, prefix.c_str(), H5P_DEFAULT);
    if (e <= 0) {
      bool last = prefix.size() == hpath.size();
      return Bad(file_label, prefix, std::string("missing ") + (last ? kind : "group"));
    }
  }
  hid_t obj = H5Oopen(file, hpath.c_str(), H5P_DEFAULT);
  if (obj < 0)
    return Bad(file_label, hpath, std::string("cannot open ") + kind + " (corrupt file?)");
  Hid owned(obj, H5Oclose);
  H5I_type_t type = H5Iget_type(obj);
  if (want_group && type != H5I_GROUP) return Bad(file_label, hpath, "expected a group");
  if (!want_group && type != H5I_DATASET) return Bad(file_label, hpath, "expected a dataset");
  return owned;
}

// The longest string attribute read: the largest, a composed model's XML, is a few MB.
constexpr size_t kMaxStringAttrBytes = size_t{256} << 20;

// Reads a string attribute: variable- or fixed-length, ASCII or UTF-8, scalar or one element.
StatusOr<std::string> ReadStringAttr(hid_t obj, const std::string& name,
                                     const std::string& file_label, const std::string& hpath) {
  const std::string where = hpath + " attribute " + name;
  if (!HasAttr(obj, name)) return Bad(file_label, hpath, "missing attribute " + name);
  Hid attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  if (!attr.valid()) return Bad(file_label, where, "cannot open");
  Hid ftype(H5Aget_type(attr.get()), H5Tclose);
  Hid space(H5Aget_space(attr.get()), H5Sclose);
  if (!ftype.valid() || !space.valid()) return Bad(file_label, where, "cannot read its type");
  if (H5Tget_class(ftype.get()) != H5T_STRING) return Bad(file_label, where, "not a string");
  hssize_t n = H5Sget_simple_extent_npoints(space.get());
  if (n != 1) {
    return Bad(file_label, where, "expected one string, found " + std::to_string(n));
  }
  H5T_cset_t cset = H5Tget_cset(ftype.get());
  Hid mtype(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_cset(mtype.get(), cset);
  if (H5Tis_variable_str(ftype.get()) > 0) {
    H5Tset_size(mtype.get(), H5T_VARIABLE);
    char* value = nullptr;
    if (H5Aread(attr.get(), mtype.get(), &value) < 0) return Bad(file_label, where, "read failed");
    std::string out = value != nullptr ? std::string(value) : std::string();
    H5Dvlen_reclaim(mtype.get(), space.get(), H5P_DEFAULT, &value);
    return out;
  }
  size_t size = H5Tget_size(ftype.get());
  if (size > kMaxStringAttrBytes) {
    return Bad(file_label, where,
               "claims " + std::to_string(size) + " bytes, more than the " +
                   std::to_string(kMaxStringAttrBytes >> 20) + " MiB a string attribute may hold");
  }
  H5Tset_size(mtype.get(), size);
  H5Tset_strpad(mtype.get(), H5Tget_strpad(ftype.get()));
  std::string buf(size, '\0');
  if (size > 0 && H5Aread(attr.get(), mtype.get(), buf.data()) < 0) {
    return Bad(file_label, where, "read failed");
  }
  if (size_t nul = buf.find('\0'); nul != std::string::npos) buf.resize(nul);
  if (H5Tget_strpad(ftype.get()) == H5T_STR_SPACEPAD) {
    while (!buf.empty() && buf.back() == ' ') buf.pop_back();
  }
  return buf;
}

herr_t CollectName(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->emplace_back(name);
  return 0;
}

// All attributes of `obj` that are strings or numeric scalars, as text.
std::map<std::string, std::string> ReadAttributes(hid_t obj, const std::string& file_label,
                                                  const std::string& hpath) {
  std::vector<std::string> names;
  hsize_t idx = 0;
  H5Aiterate2(obj, H5_INDEX_NAME, H5_ITER_INC, &idx, CollectName, &names);
  std::map<std::string, std::string> out;
  for (const std::string& name : names) {
    Hid attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
    if (!attr.valid()) continue;
    Hid ftype(H5Aget_type(attr.get()), H5Tclose);
    Hid space(H5Aget_space(attr.get()), H5Sclose);
    H5T_class_t cls = H5Tget_class(ftype.get());
    if (cls == H5T_STRING) {
      auto s = ReadStringAttr(obj, name, file_label, hpath);
      if (s.ok()) out[name] = *s;
    } else if ((cls == H5T_INTEGER || cls == H5T_FLOAT) &&
               H5Sget_simple_extent_npoints(space.get()) == 1) {
      if (cls == H5T_INTEGER) {
        long long v = 0;
        if (H5Aread(attr.get(), H5T_NATIVE_LLONG, &v) >= 0) out[name] = std::to_string(v);
      } else {
        double v = 0;
        if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &v) >= 0) {
          std::ostringstream os;
          os.precision(17);
          os << v;
          out[name] = os.str();
        }
      }
    }
  }
  return out;
}

herr_t CollectLink(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->emplace_back(name);
  return 0;
}

std::vector<std::string> ChildNames(hid_t group) {
  std::vector<std::string> names;
  hsize_t idx = 0;
  H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, &idx, CollectLink, &names);
  return names;
}

struct DatasetInfo {
  std::vector<hsize_t> dims;
  H5T_class_t cls = H5T_NO_CLASS;
  size_t type_size = 0;
  std::string Describe() const {
    std::string s = std::to_string(dims.size()) + "-D ";
    if (cls == H5T_FLOAT) {
      s += "float" + std::to_string(type_size * 8);
    } else if (cls == H5T_INTEGER) {
      s += "int" + std::to_string(type_size * 8);
    } else if (cls == H5T_STRING) {
      s += "string";
    } else {
      s += "non-numeric";
    }
    s += " [";
    for (size_t i = 0; i < dims.size(); ++i) s += (i ? ", " : "") + std::to_string(dims[i]);
    return s + "]";
  }
};

StatusOr<DatasetInfo> GetInfo(hid_t dset, const std::string& file_label, const std::string& hpath) {
  Hid space(H5Dget_space(dset), H5Sclose);
  Hid type(H5Dget_type(dset), H5Tclose);
  if (!space.valid() || !type.valid()) return Bad(file_label, hpath, "cannot read its shape");
  DatasetInfo info;
  int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) return Bad(file_label, hpath, "cannot read its shape");
  info.dims.resize(rank);
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), info.dims.data(), nullptr);
  info.cls = H5Tget_class(type.get());
  info.type_size = H5Tget_size(type.get());
  return info;
}

bool IsNumeric(const DatasetInfo& info) { return info.cls == H5T_FLOAT || info.cls == H5T_INTEGER; }

// The largest buffer one read may allocate. A demo's biggest dataset, its stored camera images,
// is hundreds of MB; a corrupt header can claim exabytes, and the shape is known before the read.
constexpr uint64_t kMaxReadBytes = uint64_t{4} << 30;

// The element count of the dataset's shape, refused when `element_bytes` per element would pass
// kMaxReadBytes (or overflow).
StatusOr<size_t> ElementsWithinLimit(const DatasetInfo& info, uint64_t element_bytes,
                                     const std::string& file_label, const std::string& hpath) {
  uint64_t elements = 1;
  for (hsize_t d : info.dims) {
    if (d != 0 && elements > kMaxReadBytes / element_bytes / d) {
      return Bad(file_label, hpath,
                 info.Describe() + " needs more than the " + std::to_string(kMaxReadBytes >> 30) +
                     " GiB one read may use (a corrupt shape?)");
    }
    elements *= d;
  }
  return static_cast<size_t>(elements);
}

// Reads the whole dataset, converted by HDF5 to `mem_type`, into `out` (already sized).
Status ReadAll(hid_t dset, hid_t mem_type, void* out, const std::string& file_label,
               const std::string& hpath) {
  if (H5Dread(dset, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0) {
    return Bad(file_label, hpath, "read failed (truncated or corrupt data)");
  }
  return Status::Ok();
}

struct StatesCheck {
  Hid dset;
  DatasetInfo info;
};

StatusOr<StatesCheck> OpenStates(hid_t file, const std::string& file_label,
                                 const std::string& demo) {
  const std::string hpath = DemoPath(demo) + "/states";
  GP_ASSIGN_OR_RETURN(Hid dset, OpenObject(file, file_label, hpath, /*want_group=*/false));
  GP_ASSIGN_OR_RETURN(DatasetInfo info, GetInfo(dset.get(), file_label, hpath));
  if (info.dims.size() != 2 || info.cls != H5T_FLOAT || info.type_size != 8) {
    return Bad(file_label, hpath,
               "expected a 2-D float64 dataset [frames, 1 + nq + nv], found " + info.Describe());
  }
  return StatesCheck{std::move(dset), std::move(info)};
}

StatusOr<StatesCheck> OpenActions(hid_t file, const std::string& file_label,
                                  const std::string& demo, size_t state_rows) {
  const std::string hpath = DemoPath(demo) + "/actions";
  GP_ASSIGN_OR_RETURN(Hid dset, OpenObject(file, file_label, hpath, /*want_group=*/false));
  GP_ASSIGN_OR_RETURN(DatasetInfo info, GetInfo(dset.get(), file_label, hpath));
  if (info.dims.size() != 2 || !IsNumeric(info)) {
    return Bad(file_label, hpath,
               "expected a 2-D numeric dataset [frames, action_dim], found " + info.Describe());
  }
  if (info.dims[0] != state_rows) {
    return Bad(file_label, hpath,
               "has " + std::to_string(info.dims[0]) + " rows but " + DemoPath(demo) +
                   "/states has " + std::to_string(state_rows));
  }
  return StatesCheck{std::move(dset), std::move(info)};
}

StatusOr<Matrix> ReadMatrix(const StatesCheck& c, const std::string& file_label,
                            const std::string& hpath) {
  GP_ASSIGN_OR_RETURN(const size_t elements,
                      ElementsWithinLimit(c.info, sizeof(double), file_label, hpath));
  Matrix m;
  m.rows = c.info.dims[0];
  m.cols = c.info.dims[1];
  m.data.resize(elements);
  if (!m.data.empty()) {
    GP_RETURN_IF_ERROR(ReadAll(c.dset.get(), H5T_NATIVE_DOUBLE, m.data.data(), file_label, hpath));
  }
  return m;
}

StatusOr<SourceDemo> CheckDemo(hid_t file, const std::string& file_label, const std::string& demo) {
  GP_ASSIGN_OR_RETURN(Hid group, OpenObject(file, file_label, DemoPath(demo), true));
  SourceDemo d;
  d.name = demo;
  GP_ASSIGN_OR_RETURN(StatesCheck states, OpenStates(file, file_label, demo));
  d.frames = states.info.dims[0];
  d.state_width = states.info.dims[1];
  GP_ASSIGN_OR_RETURN(StatesCheck actions, OpenActions(file, file_label, demo, d.frames));
  d.action_width = actions.info.dims[1];
  d.has_dones = HasChild(group.get(), "dones");
  d.has_rewards = HasChild(group.get(), "rewards");
  d.has_model_file = HasAttr(group.get(), "model_file");
  return d;
}

bool LooksLikeXml(const std::string& s) {
  size_t i = 0;
  while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
  return i < s.size() && s[i] == '<';
}

StatusOr<nlohmann::json> ParseJsonAttr(const std::map<std::string, std::string>& attrs,
                                       const std::string& name, const std::string& file_label) {
  auto it = attrs.find(name);
  if (it == attrs.end()) return nlohmann::json();
  nlohmann::json j = nlohmann::json::parse(it->second, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return Bad(file_label, "/data attribute " + name, "not valid JSON");
  return j;
}

std::string Get(const std::map<std::string, std::string>& m, const std::string& key) {
  auto it = m.find(key);
  return it == m.end() ? std::string() : it->second;
}

StatusOr<std::vector<double>> ReadVectorIn(const Hid& file, const std::string& path,
                                           const std::string& demo, const std::string& name) {
  const std::string hpath = DemoPath(demo) + "/" + name;
  GP_ASSIGN_OR_RETURN(Hid group, OpenObject(file.get(), path, DemoPath(demo), true));
  if (!HasChild(group.get(), name)) {
    return Status(StatusCode::kNotFound, path + ": " + hpath + ": missing dataset");
  }
  GP_ASSIGN_OR_RETURN(Hid dset, OpenObject(file.get(), path, hpath, false));
  GP_ASSIGN_OR_RETURN(DatasetInfo info, GetInfo(dset.get(), path, hpath));
  if (!IsNumeric(info) || info.dims.empty() || info.dims.size() > 2 ||
      (info.dims.size() == 2 && info.dims[1] != 1)) {
    return Bad(path, hpath,
               "expected a numeric [frames] or [frames, 1] dataset, found " + info.Describe());
  }
  GP_ASSIGN_OR_RETURN(const size_t elements,
                      ElementsWithinLimit(info, sizeof(double), path, hpath));
  std::vector<double> out(elements);
  if (!out.empty())
    GP_RETURN_IF_ERROR(ReadAll(dset.get(), H5T_NATIVE_DOUBLE, out.data(), path, hpath));
  return out;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() > suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Which MuJoCo recorded the file, from what the file says: a mujoco_version attribute or
// env_args / env_info key; else the robosuite version (repository_version, env_args.env_version)
// gives the major version: robosuite 0.x ran mujoco-py 1.50 (MuJoCo 1.5), 1.0-1.3 mujoco-py 2.x
// (MuJoCo 2.0 / 2.1), 1.4 MuJoCo 2.3, 1.5 and later MuJoCo 3.
RecordedMujoco RecordedMujocoOf(const std::map<std::string, std::string>& attrs,
                                const nlohmann::json& env_args) {
  RecordedMujoco out;
  auto json_string = [](const nlohmann::json& j, const char* key) -> std::string {
    if (!j.is_object() || !j.contains(key)) return "";
    return j[key].is_string() ? j[key].get<std::string>() : "";
  };
  nlohmann::json env_info = nlohmann::json::parse(Get(attrs, "env_info"), nullptr, false);
  if (const std::string v = Get(attrs, "mujoco_version"); !v.empty()) {
    return {v, "/data attribute mujoco_version"};
  }
  if (const std::string v = json_string(env_args, "mujoco_version"); !v.empty()) {
    return {v, "/data attribute env_args mujoco_version"};
  }
  if (const std::string v = json_string(env_info, "mujoco_version"); !v.empty()) {
    return {v, "/data attribute env_info mujoco_version"};
  }
  std::string robosuite = Get(attrs, "repository_version");
  std::string from = "/data attribute repository_version";
  if (robosuite.empty()) {
    robosuite = json_string(env_args, "env_version");
    from = "/data attribute env_args env_version";
  }
  if (robosuite.empty()) return out;
  int major = 0, minor = 0;
  if (std::sscanf(robosuite.c_str(), "%d.%d", &major, &minor) != 2) return out;
  if (major == 0) {
    out = {"1.5", "MuJoCo 1.5 through mujoco-py 1.50"};
  } else if (major == 1 && minor <= 3) {
    out = {"2", "MuJoCo 2.0 / 2.1 through mujoco-py"};
  } else if (major == 1 && minor == 4) {
    out = {"2.3", "MuJoCo 2.3"};
  } else {
    out = {"3", "MuJoCo 3"};
  }
  out.from = from + " (robosuite " + robosuite + " runs " + out.from + ")";
  return out;
}

}  // namespace

bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    bool da = std::isdigit(static_cast<unsigned char>(a[i])) != 0;
    bool db = std::isdigit(static_cast<unsigned char>(b[j])) != 0;
    if (da && db) {
      size_t i0 = i, j0 = j;
      while (i0 < a.size() && a[i0] == '0') ++i0;
      while (j0 < b.size() && b[j0] == '0') ++j0;
      size_t i1 = i0, j1 = j0;
      while (i1 < a.size() && std::isdigit(static_cast<unsigned char>(a[i1]))) ++i1;
      while (j1 < b.size() && std::isdigit(static_cast<unsigned char>(b[j1]))) ++j1;
      if (i1 - i0 != j1 - j0) return i1 - i0 < j1 - j0;
      int c = a.compare(i0, i1 - i0, b, j0, j1 - j0);
      if (c != 0) return c < 0;
      if (i1 - i != j1 - j) return i1 - i < j1 - j;  // fewer leading zeros first
      i = i1;
      j = j1;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

namespace {

// OpenVLA's regenerate_libero_dataset.py writes /data without attributes and demos holding
// obs/agentview_rgb, robot_states and actions but no model_file or init_state.
bool LooksRegeneratedByOpenVla(hid_t file, const std::vector<SourceDemo>& demos,
                               const std::string& first_demo) {
  const bool any_model =
      std::any_of(demos.begin(), demos.end(), [](const SourceDemo& d) { return d.has_model_file; });
  const std::string demo = DemoPath(first_demo);
  return !any_model && H5Lexists(file, (demo + "/robot_states").c_str(), H5P_DEFAULT) > 0 &&
         H5Lexists(file, (demo + "/obs").c_str(), H5P_DEFAULT) > 0 &&
         H5Lexists(file, (demo + "/obs/agentview_rgb").c_str(), H5P_DEFAULT) > 0;
}

StatusOr<SourceFile> OpenSourceIn(const Hid& file, const std::string& path) {
  SourceFile src;
  src.path = path;
  if (!HasChild(file.get(), "data")) {
    return Bad(path, "/data", "missing group (not a LIBERO, robomimic or robosuite demo file)");
  }
  GP_ASSIGN_OR_RETURN(Hid data, OpenObject(file.get(), path, "/data", true));
  src.attributes = ReadAttributes(data.get(), path, "/data");
  const auto& attrs = src.attributes;

  std::vector<std::string> demos;
  for (const std::string& name : ChildNames(data.get())) {
    if (name.rfind("demo", 0) != 0) continue;
    Hid child(H5Oopen(data.get(), name.c_str(), H5P_DEFAULT), H5Oclose);
    if (!child.valid() || H5Iget_type(child.get()) != H5I_GROUP) continue;
    demos.push_back(name);
  }
  std::sort(demos.begin(), demos.end(), NaturalLess);
  if (demos.empty()) return Bad(path, "/data", "no demo groups (expected /data/demo_N)");

  for (const std::string& demo : demos) {
    GP_ASSIGN_OR_RETURN(SourceDemo d, CheckDemo(file.get(), path, demo));
    src.demos.push_back(std::move(d));
  }

  // Layout.
  if (attrs.count("problem_info") || attrs.count("bddl_file_content")) {
    src.layout = "libero";
  } else if (attrs.count("env_args")) {
    src.layout = "robomimic";
    GP_ASSIGN_OR_RETURN(Hid first, OpenObject(file.get(), path, DemoPath(demos[0]), true));
    if (HasAttr(first.get(), "ep_meta")) {
      src.layout = "robocasa";
      GP_ASSIGN_OR_RETURN(src.ep_meta,
                          ReadStringAttr(first.get(), "ep_meta", path, DemoPath(demos[0])));
    }
  } else if (attrs.count("env") || attrs.count("repository_version")) {
    src.layout = "robosuite_raw";
    GP_ASSIGN_OR_RETURN(Hid first, OpenObject(file.get(), path, DemoPath(demos[0]), true));
    if (HasAttr(first.get(), "model_file")) {
      GP_ASSIGN_OR_RETURN(std::string model,
                          ReadStringAttr(first.get(), "model_file", path, DemoPath(demos[0])));
      if (!LooksLikeXml(model)) src.layout = "robosuite_legacy";
    }
  } else if (LooksRegeneratedByOpenVla(file.get(), src.demos, demos[0])) {
    return Bad(path, "/data",
               "a LIBERO file regenerated by OpenVLA's regenerate_libero_dataset.py (no /data "
               "attributes; demos without model_file and init_state): it cannot be replayed. "
               "Replay needs each demo's model_file, the MJCF of the scene as recorded (which "
               "objects, meshes and fixtures it holds and where the fixtures stand: none of that "
               "is in `states`), and the BDDL (problem_info, bddl_file_content) for the "
               "instruction and the objects of interest. Use the original LIBERO release file of "
               "the task (<suite>/<task>_demo.hdf5), which OpenVLA's file was made from");
  } else {
    return Bad(path, "/data",
               "unrecognised layout: none of the attributes problem_info, bddl_file_content "
               "(LIBERO), env_args (robomimic), env or repository_version (robosuite)");
  }

  // Environment, instruction, BDDL.
  GP_ASSIGN_OR_RETURN(nlohmann::json env_args, ParseJsonAttr(attrs, "env_args", path));
  GP_ASSIGN_OR_RETURN(nlohmann::json problem_info, ParseJsonAttr(attrs, "problem_info", path));
  src.env_name = Get(attrs, "env_name");
  if (src.env_name.empty() && env_args.is_object() && env_args.contains("env_name") &&
      env_args["env_name"].is_string()) {
    src.env_name = env_args["env_name"].get<std::string>();
  }
  if (src.env_name.empty()) src.env_name = Get(attrs, "env");
  src.bddl_file_name = Get(attrs, "bddl_file_name");
  src.bddl_content = Get(attrs, "bddl_file_content");
  if (problem_info.is_object() && problem_info.contains("language_instruction") &&
      problem_info["language_instruction"].is_string()) {
    src.instruction = problem_info["language_instruction"].get<std::string>();
  }
  if (src.instruction.empty() && !src.ep_meta.empty()) {
    // A malformed ep_meta is reported when the demo is replayed; the listing goes on.
    auto meta = ParseRoboCasaEpMeta(src.ep_meta, path + ": " + DemoPath(demos[0]) + " ep_meta");
    if (meta.ok()) src.instruction = meta->instruction;
  }
  if (src.instruction.empty() && !src.bddl_content.empty()) {
    auto task = ParseBddl(src.bddl_content, path + ": /data attribute bddl_file_content");
    if (task.ok()) src.instruction = task->language;
  }

  src.recorded_mujoco = RecordedMujocoOf(attrs, env_args);

  // Image convention.
  src.image_convention = Get(attrs, "macros_image_convention");
  if (src.image_convention.empty()) {
    const bool upright = src.layout == "robomimic" || src.layout == "robocasa";
    src.image_convention = upright ? "upright" : "opengl";
  }

  // Cameras from the first demo's stored observations.
  const std::string obs_path = DemoPath(demos[0]) + "/obs";
  if (H5Lexists(file.get(), obs_path.c_str(), H5P_DEFAULT) > 0) {
    GP_ASSIGN_OR_RETURN(Hid obs, OpenObject(file.get(), path, obs_path, true));
    for (const std::string& key : ChildNames(obs.get())) {
      for (const char* suffix : {"_rgb", "_image"}) {
        if (EndsWith(key, suffix)) {
          src.cameras.push_back(key.substr(0, key.size() - std::string(suffix).size()));
          src.camera_obs_keys.push_back(key);
          break;
        }
      }
    }
  }
  return src;
}

StatusOr<Matrix> ReadStatesIn(const Hid& file, const std::string& path, const std::string& demo) {
  GP_ASSIGN_OR_RETURN(StatesCheck states, OpenStates(file.get(), path, demo));
  return ReadMatrix(states, path, DemoPath(demo) + "/states");
}

StatusOr<Matrix> ReadActionsIn(const Hid& file, const std::string& path, const std::string& demo) {
  GP_ASSIGN_OR_RETURN(StatesCheck states, OpenStates(file.get(), path, demo));
  GP_ASSIGN_OR_RETURN(StatesCheck actions,
                      OpenActions(file.get(), path, demo, states.info.dims[0]));
  return ReadMatrix(actions, path, DemoPath(demo) + "/actions");
}

StatusOr<std::string> ReadModelAttrIn(const Hid& file, const std::string& path,
                                      const std::string& demo) {
  GP_ASSIGN_OR_RETURN(Hid group, OpenObject(file.get(), path, DemoPath(demo), true));
  return ReadStringAttr(group.get(), "model_file", path, DemoPath(demo));
}

// The model_file attribute's XML, or (legacy robosuite) the file it names in models/ beside the
// HDF5. Reads no HDF5.
StatusOr<ModelXml> ModelFromAttr(const std::string& path, const std::string& demo,
                                 const std::string& model) {
  if (LooksLikeXml(model)) return ModelXml{model, path + ": " + DemoPath(demo) + " model_file"};
  // Legacy robosuite: the attribute names a file in models/ beside the HDF5.
  const std::string where = DemoPath(demo) + " attribute model_file";
  if (model.empty()) return Bad(path, where, "is empty");
  if (model.find('/') != std::string::npos || model.find('\\') != std::string::npos ||
      model == "." || model == "..") {
    return Bad(path, where, "names '" + model + "', which is not a plain file name");
  }
  std::filesystem::path file =
      std::filesystem::path(path).parent_path() / "models" / std::filesystem::path(model);
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    return Status(StatusCode::kNotFound, path + ": " + where + ": names '" + model + "', but " +
                                             file.string() + " does not exist");
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  return ModelXml{ss.str(), file.string()};
}

StatusOr<ImageStack> ReadObsImagesIn(const Hid& file, const std::string& path,
                                     const std::string& demo, const std::string& camera);

}  // namespace

namespace {

// Reads already checked in a child process by this process: (path, size, mtime, read) keys.
// Guarded by the HDF5 lock.
std::set<std::string>& CheckedReads() {
  static std::set<std::string> checked;
  return checked;
}

std::string CheckKey(const std::string& path, const std::string& read) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  const auto mtime = std::filesystem::last_write_time(path, ec).time_since_epoch().count();
  return path + '\0' + std::to_string(size) + '\0' + std::to_string(mtime) + '\0' + read;
}

// How long a checking process may read before the file counts as hanging libhdf5 (some corrupt
// headers send it into an endless loop): 30 s plus 1 s per 20 MB of file, which a healthy read of
// one demo never comes near; GIFTPREP_HDF5_CHECK_TIMEOUT_S (seconds, > 0) replaces it.
double CheckTimeoutSeconds(const std::string& path) {
  if (const char* env = std::getenv("GIFTPREP_HDF5_CHECK_TIMEOUT_S")) {
    char* end = nullptr;
    const double v = std::strtod(env, &end);
    if (end != env && *end == '\0' && std::isfinite(v) && v > 0) return v;
  }
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  return 30.0 + (ec ? 0.0 : static_cast<double>(size) / 20e6);
}

// Runs `read` (which opens the file itself) under the HDF5 lock, after running it once in a
// checking process: libhdf5 can crash on a corrupt file (a damaged variable-length string
// attribute makes H5Aread copy from a garbage address), and a crash there must cost the file,
// not the process reading a whole dataset. The child holds no lock (the parent holds the HDF5
// lock across the fork, so no other thread is inside libhdf5). `what` names the read.
template <typename Read>
auto Guarded(const std::string& path, const std::string& what, Read read) -> decltype(read()) {
  std::lock_guard<std::mutex> lock(Hdf5Mutex());
  const std::string key = CheckKey(path, what);
  if (!CheckedReads().contains(key)) {
    GP_RETURN_IF_ERROR(RunIsolated([&read] { (void)read(); }, path + ": reading " + what,
                                   {.timeout_s = CheckTimeoutSeconds(path)}));
    CheckedReads().insert(key);
  }
  return read();
}

StatusOr<DemoRecord> ReadDemoRecordIn(const Hid& file, const std::string& path,
                                      const std::string& demo,
                                      const StoredImageRequest& stored_images, std::string& model,
                                      std::string& ep_meta) {
  DemoRecord r;
  GP_ASSIGN_OR_RETURN(r.source, OpenSourceIn(file, path));
  const SourceDemo* found = nullptr;
  for (const SourceDemo& d : r.source.demos) {
    if (d.name == demo) found = &d;
  }
  if (found == nullptr) return NotFound(path + ": " + DemoPath(demo) + ": no such demo");
  r.demo = *found;
  GP_ASSIGN_OR_RETURN(r.states, ReadStatesIn(file, path, demo));
  GP_ASSIGN_OR_RETURN(r.actions, ReadActionsIn(file, path, demo));
  r.states_origin = path + ": " + DemoPath(demo) + "/states";
  r.actions_origin = path + ": " + DemoPath(demo) + "/actions";
  if (r.source.layout == "robocasa") {
    GP_ASSIGN_OR_RETURN(Hid group, OpenObject(file.get(), path, DemoPath(demo), true));
    GP_ASSIGN_OR_RETURN(ep_meta, ReadStringAttr(group.get(), "ep_meta", path, DemoPath(demo)));
    r.ep_meta_origin = path + ": " + DemoPath(demo) + " attribute ep_meta";
  }
  GP_ASSIGN_OR_RETURN(model, ReadModelAttrIn(file, path, demo));
  if (r.demo.has_rewards) {
    GP_ASSIGN_OR_RETURN(r.rewards, ReadVectorIn(file, path, demo, "rewards"));
  }
  if (r.demo.has_dones) {
    GP_ASSIGN_OR_RETURN(r.dones, ReadVectorIn(file, path, demo, "dones"));
  }
  for (size_t c = 0; c < r.source.camera_obs_keys.size(); ++c) {
    if (!stored_images.Wants(r.source.cameras[c])) continue;
    const std::string& key = r.source.camera_obs_keys[c];
    GP_ASSIGN_OR_RETURN(r.stored_images[key], ReadObsImagesIn(file, path, demo, key));
  }
  return r;
}

}  // namespace

StatusOr<SourceFile> OpenSource(const std::string& path) {
  return Guarded(path, "the demo list", [&]() -> StatusOr<SourceFile> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return OpenSourceIn(file, path);
  });
}

StatusOr<Matrix> ReadDemoStates(const std::string& path, const std::string& demo) {
  return Guarded(path, DemoPath(demo) + "/states", [&]() -> StatusOr<Matrix> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return ReadStatesIn(file, path, demo);
  });
}

StatusOr<Matrix> ReadDemoActions(const std::string& path, const std::string& demo) {
  return Guarded(path, DemoPath(demo) + "/actions", [&]() -> StatusOr<Matrix> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return ReadActionsIn(file, path, demo);
  });
}

StatusOr<ModelXml> ReadDemoModel(const std::string& path, const std::string& demo) {
  GP_ASSIGN_OR_RETURN(std::string model,
                      Guarded(path, DemoPath(demo) + " model_file", [&]() -> StatusOr<std::string> {
                        GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
                        return ReadModelAttrIn(file, path, demo);
                      }));
  return ModelFromAttr(path, demo, model);
}

bool StoredImageRequest::Wants(const std::string& stored) const {
  if (!read) return false;
  if (rendered.empty()) return true;
  return std::find(rendered.begin(), rendered.end(), stored) != rendered.end() ||
         std::find(rendered.begin(), rendered.end(), "robot0_" + stored) != rendered.end();
}

StatusOr<DemoRecord> ReadDemoRecord(const std::string& path, const std::string& demo,
                                    const StoredImageRequest& stored_images) {
  std::string model;
  std::string ep_meta;
  // The checking process's read is keyed by what it reads.
  std::string what = DemoPath(demo);
  if (stored_images.read) {
    what += stored_images.rendered.empty() ? " with images" : " with the images of";
    for (size_t i = 0; i < stored_images.rendered.size(); ++i) {
      what += (i == 0 ? " " : ", ") + stored_images.rendered[i];
    }
  }
  GP_ASSIGN_OR_RETURN(DemoRecord r, Guarded(path, what, [&]() -> StatusOr<DemoRecord> {
                        GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
                        return ReadDemoRecordIn(file, path, demo, stored_images, model, ep_meta);
                      }));
  GP_ASSIGN_OR_RETURN(r.model, ModelFromAttr(path, demo, model));
  // Parsed here, not in the checking process: it is plain JSON, read after the HDF5 read. An
  // empty one is no metadata, as in the file's listing.
  if (r.source.layout == "robocasa" && !ep_meta.empty()) {
    GP_ASSIGN_OR_RETURN(r.ep_meta, ParseRoboCasaEpMeta(ep_meta, r.ep_meta_origin));
  }
  return r;
}

StatusOr<std::string> ReadModelXml(const std::string& path, const std::string& demo) {
  GP_ASSIGN_OR_RETURN(ModelXml model, ReadDemoModel(path, demo));
  return std::move(model.xml);
}

StatusOr<std::vector<double>> ReadDones(const std::string& path, const std::string& demo) {
  return Guarded(path, DemoPath(demo) + "/dones", [&]() -> StatusOr<std::vector<double>> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return ReadVectorIn(file, path, demo, "dones");
  });
}

StatusOr<std::vector<double>> ReadRewards(const std::string& path, const std::string& demo) {
  return Guarded(path, DemoPath(demo) + "/rewards", [&]() -> StatusOr<std::vector<double>> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return ReadVectorIn(file, path, demo, "rewards");
  });
}

StatusOr<ImageStack> ReadObsImages(const std::string& path, const std::string& demo,
                                   const std::string& camera) {
  return Guarded(path, DemoPath(demo) + "/obs " + camera, [&]() -> StatusOr<ImageStack> {
    GP_ASSIGN_OR_RETURN(Hid file, OpenFile(path));
    return ReadObsImagesIn(file, path, demo, camera);
  });
}

namespace {

StatusOr<ImageStack> ReadObsImagesIn(const Hid& file, const std::string& path,
                                     const std::string& demo, const std::string& camera) {
  const std::string obs_path = DemoPath(demo) + "/obs";
  GP_ASSIGN_OR_RETURN(Hid obs, OpenObject(file.get(), path, obs_path, true));
  std::string key;
  for (const std::string& candidate : {camera + "_rgb", camera + "_image", camera}) {
    if (HasChild(obs.get(), candidate)) {
      key = candidate;
      break;
    }
  }
  if (key.empty()) {
    std::string have;
    for (const std::string& k : ChildNames(obs.get())) {
      if (EndsWith(k, "_rgb") || EndsWith(k, "_image")) have += (have.empty() ? "" : ", ") + k;
    }
    return Status(StatusCode::kNotFound, path + ": " + obs_path + ": no images for camera '" +
                                             camera +
                                             "' (stored: " + (have.empty() ? "none" : have) + ")");
  }
  const std::string hpath = obs_path + "/" + key;
  GP_ASSIGN_OR_RETURN(Hid dset, OpenObject(file.get(), path, hpath, false));
  GP_ASSIGN_OR_RETURN(DatasetInfo info, GetInfo(dset.get(), path, hpath));
  if (info.dims.size() != 4 || info.cls != H5T_INTEGER || info.type_size != 1) {
    return Bad(path, hpath,
               "expected uint8 images [frames, height, width, channels], found " + info.Describe());
  }
  ImageStack img;
  img.frames = info.dims[0];
  img.height = info.dims[1];
  img.width = info.dims[2];
  img.channels = info.dims[3];
  GP_ASSIGN_OR_RETURN(const size_t bytes, ElementsWithinLimit(info, 1, path, hpath));
  img.data.resize(bytes);
  if (!img.data.empty()) {
    GP_RETURN_IF_ERROR(ReadAll(dset.get(), H5T_NATIVE_UINT8, img.data.data(), path, hpath));
  }
  return img;
}

}  // namespace

nlohmann::json DescribeSource(const SourceFile& source) {
  nlohmann::json j;
  j["path"] = source.path;
  j["layout"] = source.layout;
  j["env"] = source.env_name;
  j["instruction"] = source.instruction;
  j["image_convention"] = source.image_convention;
  j["demos"] = nlohmann::json::array();
  size_t total = 0;
  for (const SourceDemo& d : source.demos) {
    j["demos"].push_back({{"name", d.name},
                          {"frames", d.frames},
                          {"state_width", d.state_width},
                          {"action_width", d.action_width}});
    total += d.frames;
  }
  j["total_frames"] = total;
  j["cameras"] = source.cameras;
  if (!source.bddl_file_name.empty()) j["bddl_file_name"] = source.bddl_file_name;
  if (!source.ep_meta.empty()) {
    // RoboCasa: the first demo's objects, fixtures and camera configs.
    auto meta = ParseRoboCasaEpMeta(source.ep_meta, source.path + ": ep_meta");
    if (meta.ok()) {
      const nlohmann::json described = DescribeRoboCasaEpMeta(*meta);
      for (const auto& [key, value] : described.items()) {
        if (key != "instruction") j[key] = value;
      }
    } else {
      j["ep_meta_error"] = meta.status().message();
    }
  }
  if (!source.bddl_content.empty()) {
    auto task = ParseBddl(source.bddl_content, source.path + ": /data attribute bddl_file_content");
    if (!task.ok()) {
      j["bddl_error"] = task.status().message();
    } else {
      auto names = [](const std::vector<BddlDeclaration>& decls) {
        nlohmann::json a = nlohmann::json::array();
        for (const auto& d : decls) a.push_back({{"name", d.name}, {"type", d.type}});
        return a;
      };
      j["objects"] = names(task->objects);
      j["fixtures"] = names(task->fixtures);
      nlohmann::json ooi = nlohmann::json::array();
      for (const BddlInterest& i : task->objects_of_interest) {
        ooi.push_back({{"name", i.name}, {"kind", i.kind}, {"entity", i.entity}});
      }
      j["objects_of_interest"] = ooi;
      if (source.instruction.empty()) j["instruction"] = task->language;
    }
  }
  return j;
}

}  // namespace giftprep::replay

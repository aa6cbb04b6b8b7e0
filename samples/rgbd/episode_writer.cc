#include "samples/rgbd/episode_writer.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <system_error>

#include "pipeline/format.h"
#include "pipeline/fs.h"
#include "samples/rgbd/indexed_png.h"

namespace giftprep::samples {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

std::string FrameName(int i) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%06d", i);
  return buf;
}

std::string Num(double v) { return FormatNumber(v, 6); }

Status CheckTransform(const RigidTransform& t, const std::string& field) {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(t.translation_m[i]))
      return InvalidInput(field + ".translation_m[" + std::to_string(i) + "] is not finite (" +
                          Num(t.translation_m[i]) + ")");
  }
  double n2 = 0;
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(t.rotation_wxyz[i]))
      return InvalidInput(field + ".rotation_wxyz[" + std::to_string(i) + "] is not finite (" +
                          Num(t.rotation_wxyz[i]) + ")");
    n2 += t.rotation_wxyz[i] * t.rotation_wxyz[i];
  }
  if (std::abs(std::sqrt(n2) - 1.0) > 1e-3)
    return InvalidInput(field + ".rotation_wxyz has norm " + Num(std::sqrt(n2)) +
                        ", must be a unit quaternion (|norm - 1| <= 1e-3)");
  return Status::Ok();
}

json TransformJson(const RigidTransform& t) {
  double n = 0;
  for (double q : t.rotation_wxyz) n += q * q;
  n = std::sqrt(n);
  std::array<double, 4> q = t.rotation_wxyz;
  for (double& c : q) c /= n;
  if (q[0] < 0)
    for (double& c : q) c = -c;  // canonical sign: w >= 0
  return json{{"translation_m", t.translation_m}, {"rotation_wxyz", q}};
}

bool ValidName(const std::string& s) {
  static const std::regex re("[A-Za-z0-9_.-]+");
  return !s.empty() && s != "." && s != ".." && std::regex_match(s, re);
}

Status WriteBytes(const fs::path& path, const std::string& bytes) {
  return WriteFileAtomic(path, bytes);
}

Status EncodePng(const cv::Mat& m, const fs::path& path, std::string& out) {
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(".png", m, buf, {cv::IMWRITE_PNG_COMPRESSION, 3}))
      return IoError(path.string() + ": PNG encoding failed");
  } catch (const cv::Exception& e) {
    return IoError(path.string() + ": PNG encoding failed: " + e.what());
  }
  out.assign(buf.begin(), buf.end());
  return Status::Ok();
}

json Conventions() {
  return json{
      {"frames",
       "X_from_Y maps points in frame Y to frame X (COLMAP style): world_from_cam, "
       "world_from_ee, world_from_object"},
      {"camera_axes", "opencv: +x right, +y down, +z forward"},
      {"quaternion", "wxyz (w first), unit, w >= 0"},
      {"units", {{"length", "m"}, {"angle", "rad"}, {"time", "s"}}},
      {"image_orientation", "upright (row 0 = top)"},
      {"depth",
       "z along the camera +z axis (not ray length); metres = value * depth_scale; "
       "0 = no depth"},
  };
}

// Keeps an object pixel only when every pixel within `radius_px` (Euclidean, inside the image)
// has the same id; the rest become background (0).
std::vector<uint8_t> ErodeMasks(const std::vector<uint8_t>& ids, int width, int height,
                                int radius_px) {
  std::vector<std::pair<int, int>> disc;
  for (int dv = -radius_px; dv <= radius_px; ++dv) {
    for (int du = -radius_px; du <= radius_px; ++du) {
      if (du * du + dv * dv <= radius_px * radius_px) disc.push_back({du, dv});
    }
  }
  std::vector<uint8_t> out(ids.size(), 0);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t i = static_cast<size_t>(v) * width + u;
      if (ids[i] == 0) continue;
      bool inside = true;
      for (auto [du, dv] : disc) {
        const int uu = u + du, vv = v + dv;
        if (uu < 0 || vv < 0 || uu >= width || vv >= height) continue;
        if (ids[static_cast<size_t>(vv) * width + uu] != ids[i]) {
          inside = false;
          break;
        }
      }
      if (inside) out[i] = ids[i];
    }
  }
  return out;
}

}  // namespace

Status ValidateEpisodeSpec(const EpisodeSpec& s) {
  const CameraSpec& c = s.camera;
  if (!ValidName(c.name))
    return InvalidInput("camera.json name '" + c.name + "': must match [A-Za-z0-9_.-]+");
  if (c.width <= 0 || c.height <= 0 || c.width > 16384 || c.height > 16384)
    return InvalidInput("camera.json width/height = " + std::to_string(c.width) + "x" +
                        std::to_string(c.height) + ": must be in 1..16384");
  for (auto [name, v] : {std::pair{"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx}, {"cy", c.cy}}) {
    if (!std::isfinite(v))
      return InvalidInput(std::string("camera.json intrinsics.") + name + " is not finite");
  }
  if (c.fx <= 0 || c.fy <= 0)
    return InvalidInput("camera.json intrinsics.fx/fy = " + Num(c.fx) + "/" + Num(c.fy) +
                        ": must be > 0");
  if (c.distortion_model != "opencv")
    return InvalidInput("camera.json distortion.model '" + c.distortion_model +
                        "': only 'opencv' is supported");
  const size_t nd = c.distortion_coeffs.size();
  if (nd != 4 && nd != 5 && nd != 8 && nd != 12 && nd != 14)
    return InvalidInput("camera.json distortion.coeffs has " + std::to_string(nd) +
                        " values: OpenCV takes 4, 5, 8, 12 or 14");
  for (double d : c.distortion_coeffs) {
    if (!std::isfinite(d))
      return InvalidInput("camera.json distortion.coeffs has a non-finite value");
  }
  if (c.world_from_cam)
    GP_RETURN_IF_ERROR(CheckTransform(*c.world_from_cam, "camera.json world_from_cam"));

  if (!std::isfinite(s.fps) || s.fps <= 0)
    return InvalidInput("episode.json fps = " + Num(s.fps) + ": must be > 0");
  if (!std::isfinite(s.depth_scale_m) || s.depth_scale_m <= 0)
    return InvalidInput("episode.json depth.depth_scale = " + Num(s.depth_scale_m) +
                        ": must be > 0 (metres per uint16 unit, e.g. 0.001 for a D435)");
  if (s.noise.depth_scale_m != s.depth_scale_m)
    return InvalidInput("episode.json depth.depth_scale = " + Num(s.depth_scale_m) +
                        " differs from depth_noise.depth_scale_m = " + Num(s.noise.depth_scale_m));
  GP_RETURN_IF_ERROR(s.noise.Validate());
  if (s.mask_erosion_px < 0 || s.mask_erosion_px > 32)
    return InvalidInput("episode.json masks.erosion_px = " + std::to_string(s.mask_erosion_px) +
                        ": must be in 0..32 (0 = masks as given)");

  if (s.objects.empty()) return InvalidInput("episode.json objects: must list at least one object");
  std::set<int> ids;
  std::set<std::string> names;
  for (size_t i = 0; i < s.objects.size(); ++i) {
    const ObjectSpec& o = s.objects[i];
    const std::string f = "episode.json objects[" + std::to_string(i) + "]";
    if (!ValidName(o.name))
      return InvalidInput(f + ".name '" + o.name + "': must match [A-Za-z0-9_.-]+");
    if (o.id < 1 || o.id > 255)
      return InvalidInput(f + ".id = " + std::to_string(o.id) +
                          ": must be in 1..255 (8-bit mask value)");
    if (!ids.insert(o.id).second)
      return InvalidInput(f + ".id = " + std::to_string(o.id) + ": duplicate");
    if (!names.insert(o.name).second) return InvalidInput(f + ".name '" + o.name + "': duplicate");
    if (o.kind != "object" && o.kind != "fixture")
      return InvalidInput(f + ".kind '" + o.kind + "': must be object or fixture");
    if (o.arm != "" && o.arm != "left" && o.arm != "right")
      return InvalidInput(f + ".arm '" + o.arm + "': must be left, right or empty");
    const Symmetry& sy = o.symmetry;
    if (sy.type != "none" && sy.type != "continuous" && sy.type != "discrete")
      return InvalidInput(f + ".symmetry.type '" + sy.type +
                          "': must be none, continuous or discrete");
    const double an =
        std::sqrt(sy.axis[0] * sy.axis[0] + sy.axis[1] * sy.axis[1] + sy.axis[2] * sy.axis[2]);
    if (!std::isfinite(an) || an < 1e-9)
      return InvalidInput(f + ".symmetry.axis must be a finite non-zero vector");
    if (sy.type == "discrete" && sy.order < 2)
      return InvalidInput(f + ".symmetry.order = " + std::to_string(sy.order) +
                          ": discrete needs >= 2");
    if (o.mesh) GP_RETURN_IF_ERROR(ValidateMesh(*o.mesh, f + ".mesh"));
  }
  if (s.end_effectors.empty())
    return InvalidInput("episode.json end_effectors: must list at least one end effector");
  std::set<std::string> ee_names;
  for (size_t i = 0; i < s.end_effectors.size(); ++i) {
    const EndEffectorSpec& e = s.end_effectors[i];
    const std::string f = "episode.json end_effectors[" + std::to_string(i) + "]";
    if (!ValidName(e.name))
      return InvalidInput(f + ".name '" + e.name + "': must match [A-Za-z0-9_.-]+");
    if (!ee_names.insert(e.name).second)
      return InvalidInput(f + ".name '" + e.name + "': duplicate");
    if (e.arm != "left" && e.arm != "right")
      return InvalidInput(f + ".arm '" + e.arm + "': must be left or right");
    if (e.gripper != "parallel" && e.gripper != "dexterous")
      return InvalidInput(f + ".gripper '" + e.gripper + "': must be parallel or dexterous");
  }
  return Status::Ok();
}

EpisodeWriter::EpisodeWriter(fs::path out_dir, fs::path tmp_dir, EpisodeSpec spec)
    : out_dir_(std::move(out_dir)), tmp_dir_(std::move(tmp_dir)), spec_(std::move(spec)) {}

EpisodeWriter::~EpisodeWriter() {
  if (!finished_) Abort();
}

void EpisodeWriter::Abort() {
  dead_ = true;
  std::error_code ec;
  fs::remove_all(tmp_dir_, ec);
}

StatusOr<std::unique_ptr<EpisodeWriter>> EpisodeWriter::Begin(const fs::path& out_dir,
                                                              const EpisodeSpec& spec) {
  const std::string where = "rgbd episode " + out_dir.string() + ": ";
  Status st = ValidateEpisodeSpec(spec);
  if (!st.ok()) return st.WithContext("rgbd episode " + out_dir.string());
  std::error_code ec;
  if (fs::exists(out_dir, ec) && !spec.overwrite)
    return InvalidInput(where + "output folder exists (set overwrite to replace it)");
  const fs::path tmp = TempSibling(out_dir);
  std::unique_ptr<EpisodeWriter> w(new EpisodeWriter(out_dir, tmp, spec));
  for (const char* sub : {"rgb", "depth", "masks"}) {
    st = MakeDirs(tmp / sub);
    if (!st.ok()) return st.WithContext("rgbd episode " + out_dir.string());
  }
  return w;
}

Status EpisodeWriter::AddFrame(const RgbdFrame& frame) {
  if (dead_ || finished_)
    return Internal("rgbd episode " + out_dir_.string() + ": writer is closed");
  Status st = AddFrameImpl(frame);
  if (!st.ok()) {
    Abort();
    return st.WithContext("rgbd episode " + out_dir_.string());
  }
  return st;
}

Status EpisodeWriter::AddFrameImpl(const RgbdFrame& fr) {
  const int f = frame_count_;
  const std::string where = "frame " + std::to_string(f);
  const CameraSpec& cam = spec_.camera;
  const size_t n = static_cast<size_t>(cam.width) * cam.height;
  const std::string size = std::to_string(cam.width) + "x" + std::to_string(cam.height);
  if (fr.rgb.size() != 3 * n)
    return InvalidInput(where + " rgb: has " + std::to_string(fr.rgb.size()) +
                        " bytes, camera.json width x height x 3 = " + size + "x3 needs " +
                        std::to_string(3 * n));
  if (fr.depth_m.size() != n)
    return InvalidInput(where + " depth_m: has " + std::to_string(fr.depth_m.size()) +
                        " values, camera.json size " + size + " needs " + std::to_string(n));
  if (fr.instance_ids.size() != n)
    return InvalidInput(where + " instance_ids: has " + std::to_string(fr.instance_ids.size()) +
                        " values, camera.json size " + size + " needs " + std::to_string(n));
  double t = f / spec_.fps;
  if (fr.timestamp_s) {
    if (!std::isfinite(*fr.timestamp_s)) return InvalidInput(where + " timestamp_s is not finite");
    t = *fr.timestamp_s;
  }
  // Extrinsics.
  if (cam.world_from_cam && fr.world_from_cam)
    return InvalidInput(where +
                        " world_from_cam: given per frame but camera.json has a static one");
  if (!cam.world_from_cam && !fr.world_from_cam)
    return InvalidInput(where + " world_from_cam: missing (camera has no static extrinsics)");
  if (fr.world_from_cam)
    GP_RETURN_IF_ERROR(CheckTransform(*fr.world_from_cam, where + " world_from_cam"));
  // End effectors: exactly the declared set.
  if (fr.end_effectors.size() != spec_.end_effectors.size())
    return InvalidInput(where + " end_effectors: has " + std::to_string(fr.end_effectors.size()) +
                        " entries, episode declares " + std::to_string(spec_.end_effectors.size()));
  json ees = json::object();
  for (const EndEffectorFrame& e : fr.end_effectors) {
    const std::string ef = where + " end_effectors['" + e.name + "']";
    bool declared = false;
    for (const auto& d : spec_.end_effectors) declared |= d.name == e.name;
    if (!declared) return InvalidInput(ef + ": not declared in episode end_effectors");
    if (ees.contains(e.name)) return InvalidInput(ef + ": listed twice");
    GP_RETURN_IF_ERROR(CheckTransform(e.world_from_ee, ef + ".world_from_ee"));
    if (!std::isfinite(e.gripper_closure) || e.gripper_closure < 0 || e.gripper_closure > 1)
      return InvalidInput(ef + ".gripper_closure = " + Num(e.gripper_closure) +
                          ": must be in [0, 1]");
    json j{{"world_from_ee", TransformJson(e.world_from_ee)},
           {"gripper_closure", e.gripper_closure}};
    if (e.gripper_width_m) {
      if (!std::isfinite(*e.gripper_width_m) || *e.gripper_width_m < 0)
        return InvalidInput(ef + ".gripper_width_m = " + Num(*e.gripper_width_m) +
                            ": must be >= 0");
      j["gripper_width_m"] = *e.gripper_width_m;
    }
    ees[e.name] = j;
  }
  json truth = json::object();
  for (const ObjectPoseTruth& o : fr.object_poses_truth) {
    GP_RETURN_IF_ERROR(
        CheckTransform(o.world_from_object, where + " object_poses_truth['" + o.name + "']"));
    truth[o.name] = TransformJson(o.world_from_object);
  }
  // Masks: object ids only.
  std::vector<bool> listed(256, false);
  for (const auto& o : spec_.objects) listed[o.id] = true;
  IndexedImage mask;
  mask.width = cam.width;
  mask.height = cam.height;
  mask.palette = DavisPalette();
  mask.indices.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const int32_t id = fr.instance_ids[i];
    if (id == 0 || (id > 0 && id < 256 && listed[id])) {
      mask.indices[i] = static_cast<uint8_t>(id);
    } else if (spec_.unlisted_ids_to_background) {
      mask.indices[i] = 0;
    } else {
      return InvalidInput(where + " instance_ids: pixel (" + std::to_string(i % cam.width) + ", " +
                          std::to_string(i / cam.width) + ") = " + std::to_string(id) +
                          " is not an object id in episode.json objects");
    }
  }
  if (spec_.mask_erosion_px > 0)
    mask.indices = ErodeMasks(mask.indices, cam.width, cam.height, spec_.mask_erosion_px);
  // Depth.
  PinholeIntrinsics k{cam.fx, cam.fy, cam.cx, cam.cy};
  auto noisy = ApplyDepthNoise(fr.depth_m, cam.width, cam.height, k, spec_.noise,
                               MixSeed(spec_.seed, static_cast<uint64_t>(f)));
  if (!noisy.ok()) return noisy.status().WithContext(where + " depth_m");

  const std::string name = FrameName(f) + ".png";
  std::string bytes;
  {
    cv::Mat rgb(cam.height, cam.width, CV_8UC3, const_cast<uint8_t*>(fr.rgb.data()));
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    GP_RETURN_IF_ERROR(EncodePng(bgr, "rgb/" + name, bytes));
    GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "rgb" / name, bytes));
  }
  {
    cv::Mat d(cam.height, cam.width, CV_16UC1, noisy->depth.data());
    GP_RETURN_IF_ERROR(EncodePng(d, "depth/" + name, bytes));
    GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "depth" / name, bytes));
  }
  {
    GP_ASSIGN_OR_RETURN(bytes, EncodeIndexedPng(mask));
    GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "masks" / name, bytes));
  }
  robot_jsonl_ += json{{"frame", f}, {"timestamp_s", t}, {"end_effectors", ees}}.dump() + "\n";
  if (fr.world_from_cam)
    extrinsics_jsonl_ +=
        json{{"frame", f}, {"world_from_cam", TransformJson(*fr.world_from_cam)}}.dump() + "\n";
  if (!fr.object_poses_truth.empty())
    truth_jsonl_ += json{{"frame", f}, {"world_from_object", truth}}.dump() + "\n";
  ++frame_count_;
  return Status::Ok();
}

Status EpisodeWriter::Finish() {
  if (dead_ || finished_)
    return Internal("rgbd episode " + out_dir_.string() + ": writer is closed");
  Status st = FinishImpl();
  if (!st.ok()) {
    Abort();
    return st.WithContext("rgbd episode " + out_dir_.string());
  }
  finished_ = true;
  return st;
}

Status EpisodeWriter::FinishImpl() {
  if (frame_count_ == 0) return InvalidInput("episode has no frames");
  const EpisodeSpec& s = spec_;
  const CameraSpec& c = s.camera;

  json camera{
      {"schema", "giftprep.rgbd_episode.camera"},
      {"schema_version", kRgbdEpisodeSchemaVersion},
      {"name", c.name},
      {"width", c.width},
      {"height", c.height},
      {"intrinsics",
       {{"model", "pinhole"},
        {"fx", c.fx},
        {"fy", c.fy},
        {"cx", c.cx},
        {"cy", c.cy},
        {"K", {{c.fx, 0.0, c.cx}, {0.0, c.fy, c.cy}, {0.0, 0.0, 1.0}}}}},
      {"distortion", {{"model", c.distortion_model}, {"coeffs", c.distortion_coeffs}}},
      {"camera_axes", "opencv"},
  };
  if (c.world_from_cam) {
    camera["extrinsics"] = {{"mode", "static"},
                            {"world_from_cam", TransformJson(*c.world_from_cam)}};
  } else {
    camera["extrinsics"] = {{"mode", "per_frame"}, {"file", "extrinsics.jsonl"}};
    GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "extrinsics.jsonl", extrinsics_jsonl_));
  }
  GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "camera.json", camera.dump(2) + "\n"));

  json labels{{"schema", "giftprep.rgbd_episode.labels"},
              {"schema_version", kRgbdEpisodeSchemaVersion},
              {"background_id", 0},
              {"labels", json::object()}};
  json objects = json::array();
  for (const ObjectSpec& o : s.objects) {
    labels["labels"][std::to_string(o.id)] = o.name;
    json j{{"name", o.name},
           {"id", o.id},
           {"kind", o.kind},
           {"role_hints", o.role_hints},
           {"arm", o.arm.empty() ? json(nullptr) : json(o.arm)},
           {"mesh", nullptr},
           {"symmetry", {{"type", o.symmetry.type}}}};
    if (o.symmetry.type != "none") j["symmetry"]["axis"] = o.symmetry.axis;
    if (o.symmetry.type == "discrete") j["symmetry"]["order"] = o.symmetry.order;
    if (o.mesh) {
      const std::string rel = "meshes/" + o.name + ".obj";
      GP_RETURN_IF_ERROR(MakeDirs(tmp_dir_ / "meshes"));
      GP_RETURN_IF_ERROR(WriteObjMesh(tmp_dir_ / rel, *o.mesh, "object " + o.name));
      j["mesh"] = {{"path", rel}, {"format", "obj"}, {"units", "m"}, {"frame", "object"}};
    }
    objects.push_back(j);
  }
  GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "masks" / "labels.json", labels.dump(2) + "\n"));
  GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "robot.jsonl", robot_jsonl_));
  if (!truth_jsonl_.empty()) {
    GP_RETURN_IF_ERROR(MakeDirs(tmp_dir_ / "ground_truth"));
    GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "ground_truth" / "object_poses.jsonl", truth_jsonl_));
  }

  json ees = json::array();
  for (const auto& e : s.end_effectors)
    ees.push_back({{"name", e.name}, {"arm", e.arm}, {"gripper", e.gripper}});
  const DepthNoiseOptions& nz = s.noise;
  json episode{
      {"schema", "giftprep.rgbd_episode"},
      {"schema_version", kRgbdEpisodeSchemaVersion},
      {"episode_name", s.episode_name},
      {"instruction", s.instruction},
      {"fps", s.fps},
      {"num_frames", frame_count_},
      {"frame_name_format", "%06d.png"},
      {"camera", "camera.json"},
      {"rgb", {{"dir", "rgb"}, {"format", "png"}, {"dtype", "uint8"}, {"channels", "RGB"}}},
      {"depth",
       {{"dir", "depth"},
        {"format", "png"},
        {"dtype", "uint16"},
        {"depth_scale", s.depth_scale_m},
        {"units", "m"},
        {"invalid_value", 0},
        {"kind", "z"},
        {"noise",
         {{"model", "d435_like"},
          {"seed", std::to_string(s.seed)},
          {"baseline_m", nz.baseline_m},
          {"subpixel_px", nz.subpixel_px},
          {"axial_noise", nz.axial_noise},
          {"min_depth_m", nz.min_depth_m},
          {"max_depth_m", nz.max_depth_m},
          {"grazing_max_angle_deg", nz.grazing_max_angle_deg},
          {"occlusion_shadow", nz.occlusion_shadow},
          {"edge_threshold_m", nz.edge_threshold_m},
          {"flying_pixel_probability", nz.flying_pixel_probability},
          {"hole_blobs_per_megapixel", nz.hole_blobs_per_megapixel},
          {"hole_blob_radius_px", {nz.hole_blob_min_radius_px, nz.hole_blob_max_radius_px}}}}}},
      {"masks",
       {{"format", "palette_png"},
        {"dir", "masks"},
        {"labels", "masks/labels.json"},
        {"palette", "davis"},
        {"background_id", 0}}},
      {"robot", "robot.jsonl"},
      {"objects", objects},
      {"end_effectors", ees},
      {"conventions", Conventions()},
  };
  // Written only when on, so the episode.json of output made without them stays byte-identical.
  if (nz.occluder_band_px > 0) {
    episode["depth"]["noise"]["occluder_band_px"] = nz.occluder_band_px;
    episode["depth"]["noise"]["occluder_band_probability"] = nz.occluder_band_probability;
  }
  if (s.mask_erosion_px > 0) episode["masks"]["erosion_px"] = s.mask_erosion_px;
  if (!truth_jsonl_.empty())
    episode["ground_truth"] = {{"object_poses", "ground_truth/object_poses.jsonl"},
                               {"note", "sample world only; not an ingest input"}};
  // episode.json last: a folder with episode.json is complete (the rename makes that moot for
  // this writer, but other producers may rely on it).
  GP_RETURN_IF_ERROR(WriteBytes(tmp_dir_ / "episode.json", episode.dump(2) + "\n"));

  // Commit: rename the temp folder into place (moving an old episode aside first when
  // overwriting; it is removed after the new one is in place).
  std::error_code ec;
  fs::path old;
  if (fs::exists(out_dir_, ec)) {
    if (!s.overwrite) return InvalidInput("output folder exists (set overwrite to replace it)");
    old = TempSibling(out_dir_);
    fs::rename(out_dir_, old, ec);
    if (ec) return IoError("cannot move old episode aside: " + ec.message());
  }
  fs::rename(tmp_dir_, out_dir_, ec);
  if (ec) {
    std::error_code ec2;
    if (!old.empty()) fs::rename(old, out_dir_, ec2);
    return IoError("cannot rename " + tmp_dir_.string() + " into place: " + ec.message());
  }
  GP_RETURN_IF_ERROR(
      FsyncPath(out_dir_.parent_path().empty() ? fs::path(".") : out_dir_.parent_path()));
  if (!old.empty()) fs::remove_all(old, ec);
  return Status::Ok();
}

Status WriteRgbdEpisode(const fs::path& out_dir, const EpisodeSpec& spec,
                        const std::vector<RgbdFrame>& frames) {
  GP_ASSIGN_OR_RETURN(std::unique_ptr<EpisodeWriter> w, EpisodeWriter::Begin(out_dir, spec));
  for (const RgbdFrame& f : frames) GP_RETURN_IF_ERROR(w->AddFrame(f));
  return w->Finish();
}

}  // namespace giftprep::samples

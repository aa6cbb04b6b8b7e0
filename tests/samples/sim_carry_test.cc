// The carry_occlude sample task on real robosuite meshes (../shared/datasets/robosuite-lift/
// assets): the scripted demo grasps, turns and sets the Panda hand down without knocking anything
// over; the static objects are occluded for a stretch and the small box ends hidden; the exported
// OBJ meshes overlay the rendered depth; the harder observation options (eroded masks, holes
// beside occluders) do what they say; a missing mesh folder is bad input naming the file.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "samples/rgbd/depth_noise.h"
#include "samples/rgbd/indexed_png.h"
#include "samples/rgbd/mesh.h"
#include "samples/sim/generator.h"
#include "samples/sim/mjcf_load.h"
#include "tests/support/process.h"
#include "tests/support/shared_data.h"

namespace giftprep::samples {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr uint64_t kSeed = 3;
const char* const kTask = "carry_occlude";

fs::path MeshAssets() { return test_data::RobosuiteMeshAssets(); }

SceneOptions Assets() {
  SceneOptions o;
  o.mesh_assets_dir = MeshAssets().string();
  return o;
}

json ReadJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string FrameName(int t) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d.png", t);
  return buf;
}

std::vector<uint8_t> ReadMask(const fs::path& episode, int t) {
  auto mask = DecodeIndexedPng(ReadBytes(episode / "masks" / FrameName(t)), "mask");
  EXPECT_TRUE(mask.ok()) << mask.status().message();
  return mask.ok() ? mask->indices : std::vector<uint8_t>();
}

// Mask pixel count per object id (index = id) for every frame of an episode.
std::vector<std::vector<int>> MaskCounts(const fs::path& episode, int frames) {
  std::vector<std::vector<int>> out;
  for (int t = 0; t < frames; ++t) {
    std::vector<int> c(256, 0);
    for (uint8_t id : ReadMask(episode, t)) ++c[id];
    out.push_back(c);
  }
  return out;
}

int IdOf(const json& episode, const std::string& name) {
  for (const json& o : episode["objects"]) {
    if (o["name"] == name) return o["id"];
  }
  ADD_FAILURE() << "no object " << name;
  return -1;
}

// R (row-major) of a unit quaternion wxyz.
std::array<double, 9> QuatToMat(const double* q) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

std::array<double, 9> QuatToMat(const json& q) {
  const double v[4] = {q[0], q[1], q[2], q[3]};
  return QuatToMat(v);
}

// Generates carry_occlude (2 demos: demo_0 succeeds, demo_1 is the scripted failure) once.
class SimCarry : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    out_ = new fs::path(fs::path(::testing::TempDir()) /
                        ("sim_carry_test_" + std::to_string(getpid())));
    fs::remove_all(*out_);
    ASSERT_TRUE(fs::is_directory(MeshAssets()))
        << MeshAssets() << " (../shared/datasets) is missing";
    GeneratorOptions options;
    options.out_dir = out_->string();
    options.seed = kSeed;
    options.tasks = {kTask};
    options.demos_per_task = 2;
    options.render = false;  // the HDF5 images are not under test
    options.scene = Assets();
    auto result = Generate(options);
    ASSERT_TRUE(result.ok()) << result.status().message();
    outputs_ = new std::vector<TaskOutput>(std::move(result).value());
  }
  static void TearDownTestSuite() {
    if (out_ != nullptr) fs::remove_all(*out_);
    delete out_;
    delete outputs_;
  }
  static fs::path Episode(int i) { return *out_ / "rgbd" / kTask / ("demo_" + std::to_string(i)); }
  static const DemoRecord& Demo(int i) { return outputs_->at(0).demos.at(i); }
  static Scene SceneOf(int i) {
    auto s = BuildScene(kTask, DemoSeed(kSeed, i), Assets());
    EXPECT_TRUE(s.ok()) << s.status().message();
    return *s;
  }
  static int Entity(const Scene& s, const std::string& name) {
    for (size_t e = 0; e < s.entities.size(); ++e) {
      if (s.entities[e].name == name) return static_cast<int>(e);
    }
    ADD_FAILURE() << "no entity " << name;
    return 0;
  }
  // Entity e's pose at frame t: position (3) + quaternion wxyz (4).
  static const double* Pose(const DemoRecord& d, const Scene& s, int t, int e) {
    return d.world_from_entity.data() + (static_cast<size_t>(t) * s.entities.size() + e) * 7;
  }

  static fs::path* out_;
  static std::vector<TaskOutput>* outputs_;
};
fs::path* SimCarry::out_ = nullptr;
std::vector<TaskOutput>* SimCarry::outputs_ = nullptr;

TEST(SimCarryTask, NotInTheDefaultWorldButKnown) {
  const auto& all = AllTasks();
  EXPECT_EQ(std::find(all.begin(), all.end(), kTask), all.end());
  const auto& known = KnownTasks();
  EXPECT_NE(std::find(known.begin(), known.end(), kTask), known.end());
}

TEST_F(SimCarry, DemoGraspsTurnsAndSetsDownWithoutDisturbingTheScene) {
  ASSERT_NE(outputs_, nullptr);
  for (int i : {0, 1}) {
    SCOPED_TRACE("demo_" + std::to_string(i));
    const DemoRecord& d = Demo(i);
    const Scene s = SceneOf(i);
    EXPECT_EQ(d.success, i == 0);
    EXPECT_EQ(d.scripted_failure, i == 1);
    EXPECT_EQ(d.first_contact, "panda_hand_1");
    EXPECT_LT(d.num_frames, 260) << "the script did not finish";
    const int T = d.num_frames;
    const int hand = Entity(s, "panda_hand_1");
    const double rest_z = s.values.at("panda_hand_1_rest_z");
    // The latch held it: lifted 10 cm and more, then back on the table, upright.
    double top = 0;
    for (int t = 0; t < T; ++t) top = std::max(top, Pose(d, s, t, hand)[2] - rest_z);
    EXPECT_GT(top, 0.1);
    const double* end = Pose(d, s, T - 1, hand);
    EXPECT_NEAR(end[2], rest_z, 0.005);
    EXPECT_LT(QuatToMat(end + 3)[8], -0.99);  // still upside down
    // Turned about the vertical by the drawn angle (the failure does not turn).
    const auto r0 = QuatToMat(Pose(d, s, 0, hand) + 3);
    const auto r1 = QuatToMat(end + 3);
    const double yaw0 = std::atan2(r0[4], r0[1]), yaw1 = std::atan2(r1[4], r1[1]);
    const double turn = std::remainder(yaw1 - yaw0, 2 * M_PI);
    const double want = i == 0 ? s.values.at("carry_turn_rad") : 0.0;
    EXPECT_NEAR(turn, want, 3 * M_PI / 180) << "turned " << turn * 180 / M_PI << " deg";
    if (i == 0) {
      EXPECT_GE(want, 65 * M_PI / 180);
      EXPECT_LE(want, 85 * M_PI / 180);
    }
    // Nothing else moved: convex-hull contacts neither make objects jump nor slide.
    for (const char* name : {"pedestal_1", "panda_link0_1", "small_box_1"}) {
      const int e = Entity(s, name);
      const double* p0 = Pose(d, s, 0, e);
      double moved = 0, turned = 0;
      for (int t = 0; t < T; ++t) {
        const double* p = Pose(d, s, t, e);
        moved = std::max(moved, std::hypot(p[0] - p0[0], p[1] - p0[1], p[2] - p0[2]));
        double dot = 0;
        for (int k = 0; k < 4; ++k) dot += p[3 + k] * p0[3 + k];
        turned = std::max(turned, 2 * std::acos(std::min(1.0, std::abs(dot))));
      }
      EXPECT_LT(moved, 0.003) << name;
      EXPECT_LT(turned, 1.0 * M_PI / 180) << name;
    }
  }
}

TEST_F(SimCarry, StaticObjectsOccludedForAStretchAndTheBoxEndsHidden) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& d = Demo(0);
  const json e = ReadJson(Episode(0) / "episode.json");
  const auto counts = MaskCounts(Episode(0), d.num_frames);
  const int T = d.num_frames;
  for (const char* name : {"panda_hand_1", "small_box_1", "pedestal_1", "panda_link0_1"}) {
    const int id = IdOf(e, name);
    int lo = 1 << 30, hi = 0;
    for (const auto& c : counts) lo = std::min(lo, c[id]), hi = std::max(hi, c[id]);
    std::printf("%-14s id %d: frame 0 %4d px, min %4d, max %4d, last %4d\n", name, id,
                counts[0][id], lo, hi, counts[T - 1][id]);
  }
  // Both static objects lose at least 40% of their pixels for 5 consecutive frames or more.
  for (const char* name : {"pedestal_1", "panda_link0_1"}) {
    const int id = IdOf(e, name);
    const int full = counts[0][id];
    ASSERT_GT(full, 500) << name;
    int run = 0, best = 0, first = -1, least = full;
    for (int t = 0; t < T; ++t) {
      least = std::min(least, counts[t][id]);
      run = counts[t][id] < 0.6 * full ? run + 1 : 0;
      if (run > best) best = run, first = t - run + 1;
    }
    std::printf("%s: below 60%% of %d px for %d frames from frame %d (least %d px)\n", name, full,
                best, first, least);
    EXPECT_GE(best, 5) << name;
  }
  // The box: visible at the start, hidden behind the set-down hand in the last frames.
  const int box = IdOf(e, "small_box_1");
  EXPECT_GT(counts[0][box], 60);
  for (int t = T - 5; t < T; ++t) EXPECT_LE(counts[t][box], 2) << "frame " << t;
  // In the failure (hand set down beside its goal) the box stays in view.
  const json e1 = ReadJson(Episode(1) / "episode.json");
  const auto c1 = MaskCounts(Episode(1), Demo(1).num_frames);
  EXPECT_GT(c1.back()[IdOf(e1, "small_box_1")], 20);
}

// Depth of `mesh` placed by world_from_object, seen by the pinhole camera: a z-buffer with
// perspective-correct depth at integer pixel centres (OpenCV), +inf where nothing projects.
std::vector<double> RasterDepth(const TriangleMesh& mesh, const std::array<double, 9>& R_wo,
                                const std::array<double, 3>& t_wo, const json& camera) {
  const int W = camera["width"], H = camera["height"];
  const json& k = camera["intrinsics"];
  const double fx = k["fx"], fy = k["fy"], cx = k["cx"], cy = k["cy"];
  const json& wc = camera["extrinsics"]["world_from_cam"];
  const auto R_wc = QuatToMat(wc["rotation_wxyz"]);
  const double t_wc[3] = {wc["translation_m"][0], wc["translation_m"][1], wc["translation_m"][2]};
  std::vector<std::array<double, 3>> px;  // u, v, z per vertex
  for (const auto& v : mesh.vertices) {
    double w[3], c[3] = {0, 0, 0};
    for (int i = 0; i < 3; ++i) {
      w[i] = t_wo[i] + R_wo[3 * i] * v[0] + R_wo[3 * i + 1] * v[1] + R_wo[3 * i + 2] * v[2];
    }
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) c[i] += R_wc[3 * j + i] * (w[j] - t_wc[j]);  // R^T (w - t)
    }
    px.push_back({fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy, c[2]});
  }
  std::vector<double> z(static_cast<size_t>(W) * H, INFINITY);
  for (const auto& tri : mesh.triangles) {
    const auto& a = px[tri[0]];
    const auto& b = px[tri[1]];
    const auto& c = px[tri[2]];
    const double area = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    if (std::abs(area) < 1e-12 || a[2] <= 0 || b[2] <= 0 || c[2] <= 0) continue;
    const int u0 = std::max(0, static_cast<int>(std::ceil(std::min({a[0], b[0], c[0]}))));
    const int u1 = std::min(W - 1, static_cast<int>(std::floor(std::max({a[0], b[0], c[0]}))));
    const int v0 = std::max(0, static_cast<int>(std::ceil(std::min({a[1], b[1], c[1]}))));
    const int v1 = std::min(H - 1, static_cast<int>(std::floor(std::max({a[1], b[1], c[1]}))));
    for (int v = v0; v <= v1; ++v) {
      for (int u = u0; u <= u1; ++u) {
        const double l1 = ((c[0] - b[0]) * (v - b[1]) - (u - b[0]) * (c[1] - b[1])) / area;
        const double l2 = ((a[0] - c[0]) * (v - c[1]) - (u - c[0]) * (a[1] - c[1])) / area;
        const double l3 = 1 - l1 - l2;
        if (l1 < 0 || l2 < 0 || l3 < 0) continue;
        const double depth = 1 / (l1 / a[2] + l2 / b[2] + l3 / c[2]);
        double& zz = z[static_cast<size_t>(v) * W + u];
        zz = std::min(zz, depth);
      }
    }
  }
  return z;
}

TEST_F(SimCarry, MeshObjOverlaysTheRenderedDepth) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& d = Demo(0);
  const fs::path ep = *out_ / "clean_demo_0";
  RgbdExportOptions clean;
  clean.noise = false;  // depth = the render, quantised to 1 mm
  ASSERT_TRUE(WriteRgbdDemoEpisode(ep.string(), SceneOf(0), d, 1, clean).ok());
  const json e = ReadJson(ep / "episode.json");
  const json cam = ReadJson(ep / "camera.json");
  const double scale = e["depth"]["depth_scale"];
  std::vector<json> truth;
  {
    std::ifstream in(ep / "ground_truth" / "object_poses.jsonl");
    for (std::string line; std::getline(in, line);) truth.push_back(json::parse(line));
  }
  ASSERT_EQ(static_cast<int>(truth.size()), d.num_frames);
  for (const json& o : e["objects"]) {
    const std::string name = o["name"];
    SCOPED_TRACE(name);
    ASSERT_FALSE(o["mesh"].is_null());
    auto mesh = ReadObjMesh(ep / o["mesh"]["path"].get<std::string>());
    ASSERT_TRUE(mesh.ok()) << mesh.status().message();
    EXPECT_GT(SignedVolume(*mesh), 0) << "triangles wind inward";
    // Real meshes are not symmetric: only detected symmetries are recorded.
    if (name != "small_box_1") {
      EXPECT_EQ(o["symmetry"]["type"], "none");
    }
    const int id = o["id"];
    int mask_px = 0, hit = 0, close = 0;
    double worst = 0;
    for (int t : {0, d.num_frames / 3, d.num_frames / 2, d.num_frames - 1}) {
      const json& p = truth[t]["world_from_object"][name];
      const std::array<double, 3> t_wo = {p["translation_m"][0], p["translation_m"][1],
                                          p["translation_m"][2]};
      const auto z = RasterDepth(*mesh, QuatToMat(p["rotation_wxyz"]), t_wo, cam);
      const auto mask = ReadMask(ep, t);
      const cv::Mat depth =
          cv::imread((ep / "depth" / FrameName(t)).string(), cv::IMREAD_UNCHANGED);
      ASSERT_EQ(depth.type(), CV_16UC1);
      for (size_t i = 0; i < mask.size(); ++i) {
        if (mask[i] != id) continue;
        ++mask_px;
        if (!std::isfinite(z[i])) continue;
        ++hit;
        const double err = std::abs(z[i] - depth.at<uint16_t>(static_cast<int>(i)) * scale);
        close += err < 0.002;
        worst = std::max(worst, err);
      }
    }
    std::printf("%-14s %5d mask px: %5.1f%% covered by the OBJ, %5.1f%% within 2 mm\n",
                name.c_str(), mask_px, 100.0 * hit / mask_px, 100.0 * close / mask_px);
    ASSERT_GT(mask_px, 50);
    // Pixel centres on a silhouette may fall just outside the rasterised triangles.
    EXPECT_GE(hit, 0.97 * mask_px);
    EXPECT_GE(close, 0.97 * mask_px);
  }
}

// An independent erosion: clear every pixel within `r` (Euclidean) of a pixel of another id.
std::vector<uint8_t> ErodeReference(const std::vector<uint8_t>& ids, int W, int H, int r) {
  std::vector<uint8_t> out = ids;
  for (int v = 0; v < H; ++v) {
    for (int u = 0; u < W; ++u) {
      const uint8_t here = ids[static_cast<size_t>(v) * W + u];
      for (int dv = -r; dv <= r; ++dv) {
        for (int du = -r; du <= r; ++du) {
          const int uu = u + du, vv = v + dv;
          if (du * du + dv * dv > r * r || uu < 0 || vv < 0 || uu >= W || vv >= H) continue;
          uint8_t& o = out[static_cast<size_t>(vv) * W + uu];
          if (ids[static_cast<size_t>(vv) * W + uu] != here) o = 0;
        }
      }
    }
  }
  return out;
}

TEST_F(SimCarry, ErodedMasksAreSmallerByTheErosion) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& d = Demo(1);
  const json eroded_doc = ReadJson(Episode(1) / "episode.json");
  EXPECT_EQ(eroded_doc["masks"]["erosion_px"], 2);
  EXPECT_FALSE(ReadJson(Episode(0) / "episode.json")["masks"].contains("erosion_px"));
  // The same demo exported with plain masks, everything else as the generator chose.
  RgbdExportOptions plain = RgbdOptionsForDemo(RgbdExportOptions(), kTask, 1);
  ASSERT_EQ(plain.mask_erosion_px, 2);
  plain.mask_erosion_px = 0;
  const fs::path ep = *out_ / "plain_demo_1";
  ASSERT_TRUE(
      WriteRgbdDemoEpisode(ep.string(), SceneOf(1), d, RgbdEpisodeSeed(kSeed, kTask, 1), plain)
          .ok());
  const json cam = ReadJson(ep / "camera.json");
  const int W = cam["width"], H = cam["height"];
  long plain_px = 0, eroded_px = 0, boundary_px = 0;
  for (int t = 0; t < d.num_frames; t += 7) {
    const auto a = ReadMask(ep, t);
    const auto b = ReadMask(Episode(1), t);
    ASSERT_EQ(a.size(), static_cast<size_t>(W) * H);
    ASSERT_EQ(b, ErodeReference(a, W, H, 2)) << "frame " << t;
    EXPECT_EQ(ReadBytes(ep / "depth" / FrameName(t)),
              ReadBytes(Episode(1) / "depth" / FrameName(t)))
        << "erosion changed the depth of frame " << t;
    for (int v = 0; v < H; ++v) {
      for (int u = 0; u < W; ++u) {
        const size_t i = static_cast<size_t>(v) * W + u;
        if (a[i] == 0) continue;
        ++plain_px;
        eroded_px += b[i] != 0;
        bool edge = false;  // a 4-neighbour inside the image has another id
        for (auto [du, dv] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
          const int uu = u + du, vv = v + dv;
          if (uu >= 0 && vv >= 0 && uu < W && vv < H && a[static_cast<size_t>(vv) * W + uu] != a[i])
            edge = true;
        }
        boundary_px += edge;
      }
    }
  }
  // A 2 px erosion removes about two pixels per boundary pixel (less at convex corners).
  const double per_boundary = static_cast<double>(plain_px - eroded_px) / boundary_px;
  std::printf(
      "plain %ld px, eroded %ld px (%.1f%%), boundary %ld px: %.2f px removed per "
      "boundary px\n",
      plain_px, eroded_px, 100.0 * eroded_px / plain_px, boundary_px, per_boundary);
  EXPECT_LT(eroded_px, plain_px);
  EXPECT_GT(per_boundary, 1.5);
  EXPECT_LT(per_boundary, 2.5);
}

// Renders frame t of `demo` from agentview at 320 x 240: clean depth and geom ids.
struct CleanView {
  std::vector<float> depth;
  std::vector<int32_t> geom;
  PinholeIntrinsics k;
  std::vector<int> geom_entity;  // entity index per geom, -1 = none
};

CleanView RenderFrame(const Scene& s, const DemoRecord& d, int t) {
  CleanView out;
  auto model = LoadMjcfText(d.model_file, "model_file");
  EXPECT_TRUE(model.ok()) << model.status().message();
  if (!model.ok()) return out;
  mjModel* m = model->get();
  m->vis.global.offwidth = 320;
  m->vis.global.offheight = 240;
  DataPtr data(mj_makeData(m));
  const double* st = d.states.data() + static_cast<size_t>(t) * d.state_dim;
  mju_copy(data->qpos, st + 1, m->nq);
  mj_forward(m, data.get());
  auto renderer = Renderer::Create(m);
  EXPECT_TRUE(renderer.ok()) << renderer.status().message();
  RenderRequest req;
  req.camera = "agentview";
  req.rgb = false;
  req.depth = true;
  req.segmentation = true;
  auto view = (*renderer)->Render(m, data.get(), req);
  EXPECT_TRUE(view.ok());
  auto cam = GetCameraModel(m, data.get(), "agentview");
  out.depth = view->depth;
  out.geom = view->geom_id;
  out.k = {cam->fx, cam->fy, cam->cx - 0.5, cam->cy - 0.5};
  out.geom_entity.assign(m->ngeom, -1);
  for (size_t e = 0; e < s.entities.size(); ++e) {
    const int body = mj_name2id(m, mjOBJ_BODY, (s.entities[e].name + "_main").c_str());
    for (int g = 0; g < m->ngeom; ++g) {
      if (m->body_rootid[m->geom_bodyid[g]] == body) out.geom_entity[g] = static_cast<int>(e);
    }
  }
  return out;
}

TEST_F(SimCarry, OccluderBandAndGrazingHolesFireOnTheMeshes) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& d = Demo(0);
  const Scene s = SceneOf(0);
  const int hand = Entity(s, "panda_hand_1"), pedestal = Entity(s, "pedestal_1");
  // The first frame of the carry in front of the pedestal.
  int t = -1;
  for (int f = 0; f < d.num_frames && t < 0; ++f) {
    const double* h = Pose(d, s, f, hand);
    const double* p = Pose(d, s, f, pedestal);
    if (h[2] > s.values.at("panda_hand_1_rest_z") + 0.08 && std::abs(h[1] - p[1]) < 0.03) t = f;
  }
  ASSERT_GE(t, 0);
  const CleanView view = RenderFrame(s, d, t);
  ASSERT_EQ(view.depth.size(), 320u * 240u);
  const RgbdExportOptions gen = RgbdOptionsForDemo(RgbdExportOptions(), kTask, 0);
  DepthNoiseOptions o;
  o.occluder_band_px = gen.occluder_band_px;
  o.occluder_band_probability = gen.occluder_band_probability;
  ASSERT_EQ(o.occluder_band_px, 3);
  auto noisy = ApplyDepthNoise(view.depth, 320, 240, view.k, o, 77);
  ASSERT_TRUE(noisy.ok()) << noisy.status().message();
  const auto label = [&](size_t i) { return static_cast<DepthPixelLabel>(noisy->label[i]); };
  const auto entity = [&](size_t i) {
    return view.geom[i] >= 0 ? view.geom_entity[view.geom[i]] : -1;
  };
  std::map<int, int> band_on, grazing_on;  // entity -> pixels
  int band = 0, candidates = 0, band_beside_hand = 0;
  for (int v = 0; v < 240; ++v) {
    for (int u = 0; u < 320; ++u) {
      const size_t i = static_cast<size_t>(v) * 320 + u;
      double nearest = INFINITY;
      bool hand_near = false;
      for (int dv = -3; dv <= 3; ++dv) {
        for (int du = -3; du <= 3; ++du) {
          const int uu = u + du, vv = v + dv;
          if (uu < 0 || vv < 0 || uu >= 320 || vv >= 240) continue;
          const size_t j = static_cast<size_t>(vv) * 320 + uu;
          nearest = std::min(nearest, static_cast<double>(view.depth[j]));
          hand_near |= entity(j) == hand && view.depth[j] < view.depth[i] - o.edge_threshold_m;
        }
      }
      const bool beside = view.depth[i] - nearest > o.edge_threshold_m;
      const DepthPixelLabel l = label(i);
      if (l == DepthPixelLabel::kHoleGrazing) ++grazing_on[entity(i)];
      if (l == DepthPixelLabel::kHoleOccluderBand) {
        ++band;
        ++band_on[entity(i)];
        EXPECT_TRUE(beside) << "band hole at " << u << "," << v << " with no occluder within 3 px";
        EXPECT_EQ(noisy->depth[i], 0);
        band_beside_hand += hand_near;
      }
      // Candidates the band could take: beside an occluder and not a hole before effect 5.
      if (beside && l != DepthPixelLabel::kHoleShadow && l != DepthPixelLabel::kHoleGrazing &&
          l != DepthPixelLabel::kHoleInvalidInput && l != DepthPixelLabel::kHoleRange)
        ++candidates;
    }
  }
  std::printf(
      "frame %d: %d band holes of %d candidates; %d beside the carried hand; on pedestal "
      "%d; grazing holes: hand %d, pedestal %d, link0 %d\n",
      t, band, candidates, band_beside_hand, band_on[pedestal], grazing_on[hand],
      grazing_on[pedestal], grazing_on[Entity(s, "panda_link0_1")]);
  EXPECT_GT(band, 50);
  EXPECT_NEAR(static_cast<double>(band) / candidates, o.occluder_band_probability, 0.1);
  EXPECT_GT(band_on[pedestal], 10) << "no band holes on the pedestal behind the hand";
  EXPECT_GT(band_beside_hand, 10);
  // The steep sides of the meshes seen edge-on return no depth (grazing angle > 80 deg): a thin
  // rim at the rounded silhouettes of the pedestal's column and of link0.
  EXPECT_GT(grazing_on[pedestal], 0);
  EXPECT_GT(grazing_on[Entity(s, "panda_link0_1")], 0);

  // Off (the default) draws nothing and labels nothing.
  DepthNoiseOptions off;
  auto none = ApplyDepthNoise(view.depth, 320, 240, view.k, off, 77);
  ASSERT_TRUE(none.ok());
  for (uint8_t l : none->label)
    ASSERT_NE(l, static_cast<uint8_t>(DepthPixelLabel::kHoleOccluderBand));
}

TEST(SimCarryBadInput, MissingMeshFolderNamesTheFile) {
  namespace support = giftprep::testing;
  support::TempDir tmp;
  const fs::path world = tmp.path() / "world";
  support::CommandResult r =
      support::RunCommand({support::BinaryPath("giftprep-samples").string(), world.string(),
                           "--tasks", kTask, "--mesh-assets", (tmp.path() / "nowhere").string()});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("nowhere"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("grippers/meshes/panda_gripper/hand.stl"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(world)) << "partial output";

  // A folder with two of the three files (links to the shared ones): the message names the third.
  const fs::path partial = tmp.path() / "assets";
  for (const std::string& f : CarryOccludeMeshFiles()) {
    if (f.find("pedestal") != std::string::npos) continue;
    fs::create_directories((partial / f).parent_path());
    fs::create_symlink(fs::absolute(MeshAssets() / f), partial / f);
  }
  r = support::RunCommand({support::BinaryPath("giftprep-samples").string(), world.string(),
                           "--tasks", std::string("pick_place,") + kTask, "--mesh-assets",
                           partial.string()});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("mesh file not found: " +
                       (fs::absolute(partial) / "mounts/meshes/rethink_mount/pedestal.stl")
                           .lexically_normal()
                           .string()),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(world)) << "partial output (pick_place was written first)";

  auto scene = BuildScene(kTask, 0, SceneOptions{(tmp.path() / "nowhere").string()});
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), StatusCode::kInvalidInput);
}

}  // namespace
}  // namespace giftprep::samples

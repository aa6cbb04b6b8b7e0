// RGB-D episode writer: the documented files exist and read back (OpenCV, nlohmann) to what was
// written; bad input names the field and leaves no folder behind.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>

#include "pipeline/fs.h"
#include "samples/rgbd/episode_writer.h"
#include "samples/rgbd/indexed_png.h"

namespace giftprep::samples {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kW = 160, kH = 120, kFrames = 3;

fs::path TempParent(const std::string& name) {
  fs::path p =
      fs::temp_directory_path() / ("giftprep_rgbd_writer_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

EpisodeSpec Spec() {
  EpisodeSpec s;
  s.episode_name = "sample/pick_0";
  s.instruction = "put the red cube in the basket";
  s.fps = 20;
  s.camera.name = "agentview";
  s.camera.width = kW;
  s.camera.height = kH;
  s.camera.fx = 150;
  s.camera.fy = 151;
  s.camera.cx = 79.5;
  s.camera.cy = 59.5;
  s.camera.world_from_cam = RigidTransform{{0.5, 0, 1.2}, {0, 1, 0, 0}};
  ObjectSpec cube;
  cube.name = "red_cube_1";
  cube.id = 1;
  cube.role_hints = {"instruction_relevant", "anchor"};
  cube.mesh = BoxMesh(0.02, 0.02, 0.02);
  ObjectSpec basket;
  basket.name = "basket_1";
  basket.id = 7;
  basket.role_hints = {"instruction_relevant", "target"};
  basket.mesh = CylinderMesh(0.08, 0.04, 32);
  basket.symmetry = Symmetry{"continuous", {0, 0, 1}, 1};
  s.objects = {cube, basket};
  s.end_effectors = {EndEffectorSpec{"right", "right", "parallel"}};
  s.seed = 77;
  return s;
}

// Background plane at 0.9 m; a "cube" rectangle at 0.7 m (id 1); a "basket" at 0.8 m (id 7).
RgbdFrame Frame(int f) {
  RgbdFrame fr;
  fr.rgb.resize(kW * kH * 3);
  fr.depth_m.assign(kW * kH, 0.9f);
  fr.instance_ids.assign(kW * kH, 0);
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const int i = v * kW + u;
      fr.rgb[3 * i + 0] = static_cast<uint8_t>(u + f);
      fr.rgb[3 * i + 1] = static_cast<uint8_t>(v * 2);
      fr.rgb[3 * i + 2] = static_cast<uint8_t>((u * v) & 255);
      if (u >= 20 + f && u < 60 + f && v >= 30 && v < 70) {
        fr.depth_m[i] = 0.7f;
        fr.instance_ids[i] = 1;
      } else if (u >= 90 && u < 150 && v >= 50 && v < 110) {
        fr.depth_m[i] = 0.8f;
        fr.instance_ids[i] = 7;
      }
    }
  }
  const double a = 0.1 * f;  // rotation about z by a
  fr.end_effectors = {EndEffectorFrame{
      "right",
      RigidTransform{{0.4 + 0.01 * f, -0.1, 0.3}, {std::cos(a / 2), 0, 0, std::sin(a / 2)}},
      f == 2 ? 1.0 : 0.0, 0.08 - 0.02 * f}};
  fr.object_poses_truth = {
      ObjectPoseTruth{"red_cube_1", RigidTransform{{0.1 * f, 0, 0.02}, {1, 0, 0, 0}}}};
  return fr;
}

json ReadJson(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

TEST(RgbdWriter, WritesTheDocumentedFilesAndTheyReadBack) {
  const fs::path parent = TempParent("roundtrip");
  const fs::path out = parent / "episode_0";
  std::vector<RgbdFrame> frames;
  for (int f = 0; f < kFrames; ++f) frames.push_back(Frame(f));
  const EpisodeSpec spec = Spec();
  Status st = WriteRgbdEpisode(out, spec, frames);
  ASSERT_TRUE(st.ok()) << st.message();

  // Exactly the documented files (and no temp leftovers beside the folder).
  std::set<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(out))
    if (e.is_regular_file()) files.insert(fs::relative(e.path(), out).string());
  std::set<std::string> expected = {"episode.json",
                                    "camera.json",
                                    "robot.jsonl",
                                    "masks/labels.json",
                                    "meshes/red_cube_1.obj",
                                    "meshes/basket_1.obj",
                                    "ground_truth/object_poses.jsonl"};
  for (int f = 0; f < kFrames; ++f)
    for (const char* d : {"rgb", "depth", "masks"})
      expected.insert(std::string(d) + "/00000" + std::to_string(f) + ".png");
  EXPECT_EQ(files, expected);
  EXPECT_EQ(std::distance(fs::directory_iterator(parent), fs::directory_iterator()), 1);

  // episode.json
  const json ep = ReadJson(out / "episode.json");
  EXPECT_EQ(ep["schema"], "giftprep.rgbd_episode");
  EXPECT_EQ(ep["schema_version"], 1);
  EXPECT_EQ(ep["instruction"], spec.instruction);
  EXPECT_EQ(ep["fps"], 20.0);
  EXPECT_EQ(ep["num_frames"], kFrames);
  EXPECT_EQ(ep["depth"]["depth_scale"], 0.001);
  EXPECT_EQ(ep["depth"]["units"], "m");
  EXPECT_EQ(ep["depth"]["dtype"], "uint16");
  EXPECT_EQ(ep["depth"]["invalid_value"], 0);
  EXPECT_EQ(ep["masks"]["format"], "palette_png");
  EXPECT_EQ(ep["conventions"]["quaternion"], "wxyz (w first), unit, w >= 0");
  EXPECT_EQ(ep["conventions"]["image_orientation"], "upright (row 0 = top)");
  ASSERT_EQ(ep["objects"].size(), 2u);
  EXPECT_EQ(ep["objects"][0]["name"], "red_cube_1");
  EXPECT_EQ(ep["objects"][0]["id"], 1);
  EXPECT_EQ(ep["objects"][0]["role_hints"], json({"instruction_relevant", "anchor"}));
  EXPECT_EQ(ep["objects"][0]["mesh"]["path"], "meshes/red_cube_1.obj");
  EXPECT_EQ(ep["objects"][0]["symmetry"]["type"], "none");
  EXPECT_EQ(ep["objects"][1]["symmetry"]["type"], "continuous");
  EXPECT_EQ(ep["objects"][1]["symmetry"]["axis"], json({0.0, 0.0, 1.0}));
  EXPECT_TRUE(ep["objects"][0]["arm"].is_null());
  EXPECT_EQ(ep["end_effectors"][0]["name"], "right");

  // camera.json
  const json cam = ReadJson(out / "camera.json");
  EXPECT_EQ(cam["width"], kW);
  EXPECT_EQ(cam["height"], kH);
  EXPECT_EQ(cam["intrinsics"]["fx"], 150.0);
  EXPECT_EQ(cam["intrinsics"]["fy"], 151.0);
  EXPECT_EQ(cam["intrinsics"]["cx"], 79.5);
  EXPECT_EQ(cam["intrinsics"]["cy"], 59.5);
  EXPECT_EQ(cam["intrinsics"]["K"],
            json({{150.0, 0.0, 79.5}, {0.0, 151.0, 59.5}, {0.0, 0.0, 1.0}}));
  EXPECT_EQ(cam["distortion"]["model"], "opencv");
  EXPECT_EQ(cam["distortion"]["coeffs"], json({0.0, 0.0, 0.0, 0.0, 0.0}));
  EXPECT_EQ(cam["extrinsics"]["mode"], "static");
  EXPECT_EQ(cam["extrinsics"]["world_from_cam"]["translation_m"], json({0.5, 0.0, 1.2}));
  EXPECT_EQ(cam["extrinsics"]["world_from_cam"]["rotation_wxyz"], json({0.0, 1.0, 0.0, 0.0}));

  // labels.json
  const json labels = ReadJson(out / "masks" / "labels.json");
  EXPECT_EQ(labels["background_id"], 0);
  EXPECT_EQ(labels["labels"], json({{"1", "red_cube_1"}, {"7", "basket_1"}}));

  // robot.jsonl: one line per frame with the poses given.
  std::ifstream robot(out / "robot.jsonl");
  int f = 0;
  for (std::string line; std::getline(robot, line); ++f) {
    const json r = json::parse(line);
    ASSERT_LT(f, kFrames);
    EXPECT_EQ(r["frame"], f);
    EXPECT_DOUBLE_EQ(r["timestamp_s"].get<double>(), f / 20.0);
    const json& ee = r["end_effectors"]["right"];
    const RigidTransform& t = frames[f].end_effectors[0].world_from_ee;
    for (int k = 0; k < 3; ++k)
      EXPECT_DOUBLE_EQ(ee["world_from_ee"]["translation_m"][k].get<double>(), t.translation_m[k]);
    for (int k = 0; k < 4; ++k)
      EXPECT_NEAR(ee["world_from_ee"]["rotation_wxyz"][k].get<double>(), t.rotation_wxyz[k], 1e-15);
    EXPECT_EQ(ee["gripper_closure"], frames[f].end_effectors[0].gripper_closure);
    EXPECT_DOUBLE_EQ(ee["gripper_width_m"].get<double>(),
                     *frames[f].end_effectors[0].gripper_width_m);
  }
  EXPECT_EQ(f, kFrames);

  const Palette davis = DavisPalette();
  for (int f = 0; f < kFrames; ++f) {
    const std::string name = "00000" + std::to_string(f) + ".png";
    // RGB: lossless, stored as an ordinary colour PNG.
    cv::Mat bgr = cv::imread((out / "rgb" / name).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(bgr.type(), CV_8UC3);
    ASSERT_EQ(bgr.cols, kW);
    ASSERT_EQ(bgr.rows, kH);
    for (int v = 0; v < kH; ++v)
      for (int u = 0; u < kW; ++u) {
        const cv::Vec3b p = bgr.at<cv::Vec3b>(v, u);
        const int i = v * kW + u;
        ASSERT_EQ(p[2], frames[f].rgb[3 * i + 0]);
        ASSERT_EQ(p[1], frames[f].rgb[3 * i + 1]);
        ASSERT_EQ(p[0], frames[f].rgb[3 * i + 2]);
      }
    // Masks: palette PNG whose indices are the ids; OpenCV sees the DAVIS colours.
    auto bytes = ReadFile(out / "masks" / name);
    ASSERT_TRUE(bytes.ok());
    auto mask = DecodeIndexedPng(*bytes, name);
    ASSERT_TRUE(mask.ok()) << mask.status().message();
    EXPECT_EQ(mask->palette, davis);
    ASSERT_EQ(mask->indices.size(), frames[f].instance_ids.size());
    for (size_t i = 0; i < mask->indices.size(); ++i)
      ASSERT_EQ(mask->indices[i], frames[f].instance_ids[i]);
    cv::Mat mcol = cv::imread((out / "masks" / name).string(), cv::IMREAD_COLOR);
    ASSERT_EQ(mcol.type(), CV_8UC3);
    const cv::Vec3b c = mcol.at<cv::Vec3b>(40, 30);  // inside the cube
    EXPECT_EQ(c[2], davis[1][0]);
    EXPECT_EQ(c[1], davis[1][1]);
    EXPECT_EQ(c[0], davis[1][2]);
    // Depth: 16-bit PNG, value * depth_scale = metres within noise + quantisation away from
    // depth edges (flying pixels live there), holes = 0.
    cv::Mat d = cv::imread((out / "depth" / name).string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(d.type(), CV_16UC1);
    int valid = 0, checked = 0;
    for (int v = 1; v < kH - 1; ++v)
      for (int u = 1; u < kW - 1; ++u) {
        const float z = frames[f].depth_m[v * kW + u];
        bool edge = false;
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du)
            edge |= std::abs(frames[f].depth_m[(v + dv) * kW + u + du] - z) > 0.02;
        if (edge) continue;
        ++checked;
        const uint16_t q = d.at<uint16_t>(v, u);
        if (q == 0) continue;
        ++valid;
        const double sigma = z * z * 0.08 / (150 * 0.05);
        ASSERT_LT(std::abs(q * 0.001 - z), 7 * sigma + 0.0005) << u << "," << v;
      }
    EXPECT_GT(valid, checked * 8 / 10);
  }
  // Meshes.
  auto cube = ReadObjMesh(out / "meshes" / "red_cube_1.obj");
  ASSERT_TRUE(cube.ok());
  EXPECT_EQ(cube->vertices.size(), 8u);
  EXPECT_EQ(cube->triangles.size(), 12u);
  fs::remove_all(parent);
}

TEST(RgbdWriter, PerFrameExtrinsicsAndDeterminism) {
  const fs::path parent = TempParent("perframe");
  EpisodeSpec spec = Spec();
  spec.camera.world_from_cam.reset();
  std::vector<RgbdFrame> frames;
  for (int f = 0; f < 2; ++f) {
    frames.push_back(Frame(f));
    frames.back().world_from_cam = RigidTransform{{0.0, 0.1 * f, 0.5}, {1, 0, 0, 0}};
  }
  ASSERT_TRUE(WriteRgbdEpisode(parent / "a", spec, frames).ok());
  ASSERT_TRUE(WriteRgbdEpisode(parent / "b", spec, frames).ok());
  const json cam = ReadJson(parent / "a" / "camera.json");
  EXPECT_EQ(cam["extrinsics"]["mode"], "per_frame");
  EXPECT_EQ(cam["extrinsics"]["file"], "extrinsics.jsonl");
  std::ifstream ex(parent / "a" / "extrinsics.jsonl");
  int n = 0;
  for (std::string line; std::getline(ex, line); ++n) {
    const json j = json::parse(line);
    EXPECT_EQ(j["frame"], n);
    EXPECT_DOUBLE_EQ(j["world_from_cam"]["translation_m"][1].get<double>(), 0.1 * n);
  }
  EXPECT_EQ(n, 2);
  // Same seed, same bytes.
  for (int f = 0; f < 2; ++f) {
    const std::string name = "depth/00000" + std::to_string(f) + ".png";
    EXPECT_EQ(*ReadFile(parent / "a" / name), *ReadFile(parent / "b" / name));
  }
  // Frames get different noise.
  EXPECT_NE(*ReadFile(parent / "a" / "depth/000000.png"),
            *ReadFile(parent / "a" / "depth/000001.png"));
  fs::remove_all(parent);
}

struct BadCase {
  std::string name;
  std::function<void(EpisodeSpec&, std::vector<RgbdFrame>&)> mutate;
  std::string message;  // substring the error must contain
};

class RgbdWriterBadInput : public ::testing::TestWithParam<BadCase> {};

TEST_P(RgbdWriterBadInput, ClearErrorAndNoOutputFolder) {
  const BadCase& c = GetParam();
  const fs::path parent = TempParent("bad_" + c.name);
  EpisodeSpec spec = Spec();
  std::vector<RgbdFrame> frames;
  for (int f = 0; f < kFrames; ++f) frames.push_back(Frame(f));
  c.mutate(spec, frames);
  Status st = WriteRgbdEpisode(parent / "episode", spec, frames);
  EXPECT_EQ(st.code(), StatusCode::kInvalidInput);
  EXPECT_NE(st.message().find(c.message), std::string::npos) << st.message();
  EXPECT_NE(st.message().find((parent / "episode").string()), std::string::npos) << st.message();
  EXPECT_TRUE(fs::is_empty(parent)) << "left something behind in " << parent;
  fs::remove_all(parent);
}

INSTANTIATE_TEST_SUITE_P(
    Cases, RgbdWriterBadInput,
    ::testing::Values(
        BadCase{"depth_size",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) { f[1].depth_m.resize(kW * (kH - 1)); },
                "frame 1 depth_m: has 19040 values, camera.json size 160x120 needs 19200"},
        BadCase{"rgb_size",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) { f[2].rgb.resize(kW * kH); },
                "frame 2 rgb: has 19200 bytes"},
        BadCase{"mask_size",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) { f[0].instance_ids.clear(); },
                "frame 0 instance_ids: has 0 values"},
        BadCase{"no_objects", [](EpisodeSpec& s, std::vector<RgbdFrame>&) { s.objects.clear(); },
                "episode.json objects: must list at least one object"},
        BadCase{"depth_scale", [](EpisodeSpec& s, std::vector<RgbdFrame>&) { s.depth_scale_m = 0; },
                "episode.json depth.depth_scale = 0: must be > 0"},
        BadCase{"nan_pose",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) {
                  f[2].end_effectors[0].world_from_ee.translation_m[0] =
                      std::numeric_limits<double>::quiet_NaN();
                },
                "frame 2 end_effectors['right'].world_from_ee.translation_m[0] is not finite"},
        BadCase{"nan_quaternion",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) {
                  f[1].end_effectors[0].world_from_ee.rotation_wxyz[3] =
                      std::numeric_limits<double>::quiet_NaN();
                },
                "frame 1 end_effectors['right'].world_from_ee.rotation_wxyz[3] is not finite"},
        BadCase{"unknown_id",
                [](EpisodeSpec&, std::vector<RgbdFrame>& f) { f[1].instance_ids[5] = 3; },
                "frame 1 instance_ids: pixel (5, 0) = 3 is not an object id"},
        BadCase{"missing_extrinsics",
                [](EpisodeSpec& s, std::vector<RgbdFrame>&) { s.camera.world_from_cam.reset(); },
                "frame 0 world_from_cam: missing"},
        BadCase{"bad_fx", [](EpisodeSpec& s, std::vector<RgbdFrame>&) { s.camera.fx = -1; },
                "camera.json intrinsics.fx/fy = -1/151: must be > 0"},
        BadCase{"no_frames", [](EpisodeSpec&, std::vector<RgbdFrame>& f) { f.clear(); },
                "episode has no frames"}),
    [](const ::testing::TestParamInfo<BadCase>& i) { return i.param.name; });

TEST(RgbdWriter, ExistingFolderIsKeptUnlessOverwrite) {
  const fs::path parent = TempParent("exists");
  const fs::path out = parent / "episode";
  fs::create_directories(out);
  ASSERT_TRUE(WriteFileAtomic(out / "marker", "old").ok());
  std::vector<RgbdFrame> frames = {Frame(0)};
  EpisodeSpec spec = Spec();
  Status st = WriteRgbdEpisode(out, spec, frames);
  EXPECT_EQ(st.code(), StatusCode::kInvalidInput);
  EXPECT_NE(st.message().find("output folder exists"), std::string::npos);
  EXPECT_TRUE(fs::exists(out / "marker"));
  spec.overwrite = true;
  ASSERT_TRUE(WriteRgbdEpisode(out, spec, frames).ok());
  EXPECT_FALSE(fs::exists(out / "marker"));
  EXPECT_TRUE(fs::exists(out / "episode.json"));
  EXPECT_EQ(std::distance(fs::directory_iterator(parent), fs::directory_iterator()), 1);
  fs::remove_all(parent);
}

TEST(RgbdWriter, MaskErosionShrinksEachObjectAndIsRecorded) {
  const fs::path parent = TempParent("erosion");
  std::vector<RgbdFrame> frames = {Frame(0)};
  EpisodeSpec spec = Spec();
  spec.mask_erosion_px = 2;
  ASSERT_TRUE(WriteRgbdEpisode(parent / "eroded", spec, frames).ok());
  std::ifstream in(parent / "eroded" / "masks" / "000000.png", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto mask = DecodeIndexedPng(bytes, "mask");
  ASSERT_TRUE(mask.ok()) << mask.status().message();
  // Frame 0: cube 40 x 40 at u 20..59, v 30..69; basket 60 x 60 at u 90..149, v 50..109. A disc
  // of radius 2 takes two pixels off every side.
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      int want = 0;
      if (u >= 22 && u < 58 && v >= 32 && v < 68) want = 1;
      if (u >= 92 && u < 148 && v >= 52 && v < 108) want = 7;
      ASSERT_EQ(mask->indices[v * kW + u], want) << u << "," << v;
    }
  }
  EXPECT_EQ(ReadJson(parent / "eroded" / "episode.json")["masks"]["erosion_px"], 2);
  // Off (the default): no key, so older episode.json files are unchanged.
  ASSERT_TRUE(WriteRgbdEpisode(parent / "plain", Spec(), frames).ok());
  const json plain = ReadJson(parent / "plain" / "episode.json");
  EXPECT_FALSE(plain["masks"].contains("erosion_px"));
  EXPECT_FALSE(plain["depth"]["noise"].contains("occluder_band_px"));
  spec.mask_erosion_px = 33;
  const Status st = WriteRgbdEpisode(parent / "bad", spec, frames);
  EXPECT_EQ(st.code(), StatusCode::kInvalidInput);
  EXPECT_NE(st.message().find("masks.erosion_px = 33: must be in 0..32"), std::string::npos)
      << st.message();
  EXPECT_FALSE(fs::exists(parent / "bad"));
  fs::remove_all(parent);
}

}  // namespace
}  // namespace giftprep::samples

// RGB-D episodes rendered from the sample world: the folder has the documented
// files, and masks, depth, intrinsics and extrinsics agree with the ground truth.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "samples/rgbd/indexed_png.h"
#include "samples/sim/generator.h"

namespace giftprep::samples {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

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

// R (row-major) of a unit quaternion wxyz.
std::array<double, 9> QuatToMat(const json& q) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

class SimRgbd : public testing::Test {
 protected:
  static void SetUpTestSuite() {
    out_ =
        new fs::path(fs::path(testing::TempDir()) / ("sim_rgbd_test_" + std::to_string(getpid())));
    fs::remove_all(*out_);
    GeneratorOptions options;
    options.out_dir = out_->string();
    options.seed = 5;
    options.tasks = {"pick_place"};
    options.demos_per_task = 1;
    options.render = false;  // the HDF5 images are not under test
    auto result = Generate(options);
    ASSERT_TRUE(result.ok()) << result.status().message();
    outputs_ = new std::vector<TaskOutput>(std::move(result).value());
  }
  static void TearDownTestSuite() {
    if (out_ != nullptr) fs::remove_all(*out_);
    delete out_;
    delete outputs_;
  }
  static fs::path Episode() { return *out_ / "rgbd" / "pick_place" / "demo_0"; }

  static fs::path* out_;
  static std::vector<TaskOutput>* outputs_;
};
fs::path* SimRgbd::out_ = nullptr;
std::vector<TaskOutput>* SimRgbd::outputs_ = nullptr;

TEST_F(SimRgbd, FolderHasTheDocumentedFiles) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& demo = outputs_->at(0).demos.at(0);
  const fs::path ep = Episode();
  for (const char* f : {"episode.json", "camera.json", "robot.jsonl", "masks/labels.json",
                        "ground_truth/object_poses.jsonl", "meshes/red_cube_1.obj",
                        "meshes/basket_1.obj", "meshes/green_cylinder_1.obj"}) {
    EXPECT_TRUE(fs::is_regular_file(ep / f)) << f;
  }
  EXPECT_FALSE(fs::exists(ep / "meshes/main_table.obj"));
  char name[32];
  for (int t : {0, demo.num_frames - 1}) {
    std::snprintf(name, sizeof(name), "%06d.png", t);
    for (const char* dir : {"rgb", "depth", "masks"}) {
      EXPECT_TRUE(fs::is_regular_file(ep / dir / name)) << dir << "/" << name;
    }
  }
  std::snprintf(name, sizeof(name), "%06d.png", demo.num_frames);
  EXPECT_FALSE(fs::exists(ep / "rgb" / name));

  const json e = ReadJson(ep / "episode.json");
  EXPECT_EQ(e["num_frames"], demo.num_frames);
  EXPECT_EQ(e["instruction"], "put the red cube in the basket");
  ASSERT_EQ(e["objects"].size(), 4u);  // the table is background
  const json& cube = e["objects"][0];
  EXPECT_EQ(cube["name"], "red_cube_1");
  EXPECT_EQ(cube["id"], 1);
  EXPECT_EQ(cube["role_hints"][0], "instruction_relevant");
  EXPECT_EQ(cube["symmetry"]["type"], "discrete");
  EXPECT_EQ(e["objects"][1]["name"], "basket_1");
  EXPECT_EQ(e["objects"][2]["role_hints"][0], "distractor");
  EXPECT_EQ(e["objects"][3]["symmetry"]["type"], "continuous");
  const json cam = ReadJson(ep / "camera.json");
  EXPECT_EQ(cam["width"], 320);
  EXPECT_EQ(cam["height"], 240);
  EXPECT_EQ(cam["extrinsics"]["mode"], "static");
}

TEST_F(SimRgbd, MaskDepthAndCameraAgreeWithGroundTruth) {
  ASSERT_NE(outputs_, nullptr);
  const TaskOutput& task = outputs_->at(0);
  const DemoRecord& demo = task.demos.at(0);
  const fs::path ep = Episode();
  const json e = ReadJson(ep / "episode.json");
  const json labels = ReadJson(ep / "masks" / "labels.json")["labels"];
  for (const json& o : e["objects"]) {
    EXPECT_EQ(labels[std::to_string(o["id"].get<int>())], o["name"]);
  }
  const int cube_id = e["objects"][0]["id"];
  ASSERT_EQ(labels[std::to_string(cube_id)], "red_cube_1");

  auto mask = DecodeIndexedPng(ReadBytes(ep / "masks" / "000000.png"), "mask 0");
  ASSERT_TRUE(mask.ok()) << mask.status().message();
  const cv::Mat depth = cv::imread((ep / "depth" / "000000.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(depth.type(), CV_16UC1);
  ASSERT_EQ(depth.cols, mask->width);
  ASSERT_EQ(depth.rows, mask->height);
  const double scale = e["depth"]["depth_scale"];

  // Pixel centroid of the cube's mask.
  double su = 0, sv = 0;
  int count = 0;
  for (int v = 0; v < mask->height; ++v) {
    for (int u = 0; u < mask->width; ++u) {
      if (mask->indices[static_cast<size_t>(v) * mask->width + u] == cube_id) {
        su += u, sv += v, ++count;
      }
    }
  }
  ASSERT_GT(count, 20) << "the red cube is not visible at frame 0";
  const double uc = su / count, vc = sv / count;
  // Median depth of the valid cube pixels nearest the centroid.
  std::vector<std::pair<double, double>> near;  // (distance^2, z)
  for (int v = 0; v < mask->height; ++v) {
    for (int u = 0; u < mask->width; ++u) {
      const uint16_t z = depth.at<uint16_t>(v, u);
      if (mask->indices[static_cast<size_t>(v) * mask->width + u] != cube_id || z == 0) continue;
      near.push_back({(u - uc) * (u - uc) + (v - vc) * (v - vc), z * scale});
    }
  }
  ASSERT_GE(near.size(), 9u);
  std::sort(near.begin(), near.end());
  std::vector<double> zs;
  for (size_t i = 0; i < 9; ++i) zs.push_back(near[i].second);
  std::nth_element(zs.begin(), zs.begin() + 4, zs.end());
  const double z = zs[4];

  const json cam = ReadJson(ep / "camera.json");
  const json& k = cam["intrinsics"];
  const double pc[3] = {(uc - k["cx"].get<double>()) / k["fx"].get<double>() * z,
                        (vc - k["cy"].get<double>()) / k["fy"].get<double>() * z, z};
  const json& wc = cam["extrinsics"]["world_from_cam"];
  const auto R = QuatToMat(wc["rotation_wxyz"]);
  double pw[3], ray[3];
  for (int i = 0; i < 3; ++i) {
    pw[i] = wc["translation_m"][i].get<double>();
    ray[i] = 0;
    for (int j = 0; j < 3; ++j) {
      pw[i] += R[3 * i + j] * pc[j];
      ray[i] += R[3 * i + j] * pc[j] / std::sqrt(pc[0] * pc[0] + pc[1] * pc[1] + z * z);
    }
  }
  // The back-projected point is on the cube's visible surface; the centre lies about half an
  // edge (0.02 m) further along the ray.
  const double* truth = demo.world_from_entity.data();  // frame 0, entity 0 = red_cube_1
  ASSERT_EQ(task.scene.entities[0].name, "red_cube_1");
  double surface_err = 0, centre_err = 0;
  for (int i = 0; i < 3; ++i) {
    surface_err += (pw[i] - truth[i]) * (pw[i] - truth[i]);
    const double c = pw[i] + 0.02 * ray[i];
    centre_err += (c - truth[i]) * (c - truth[i]);
  }
  surface_err = std::sqrt(surface_err);
  centre_err = std::sqrt(centre_err);
  EXPECT_LT(surface_err, 0.02 * std::sqrt(3.0) + 0.005);  // on the cube
  EXPECT_LT(centre_err, 0.015) << "back-projected " << pw[0] << " " << pw[1] << " " << pw[2]
                               << " truth " << truth[0] << " " << truth[1] << " " << truth[2];
  std::printf("cube centroid (%.1f, %.1f) px, %d px, z %.3f m: surface %.4f m, centre %.4f m\n", uc,
              vc, count, z, surface_err, centre_err);

  // Ground-truth object poses file agrees with the demo record.
  std::ifstream poses(ep / "ground_truth" / "object_poses.jsonl");
  std::string line;
  ASSERT_TRUE(std::getline(poses, line));
  const json p0 = json::parse(line)["world_from_object"]["red_cube_1"]["translation_m"];
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(p0[i].get<double>(), truth[i], 1e-6);
}

TEST_F(SimRgbd, RobotJsonlMatchesGroundTruth) {
  ASSERT_NE(outputs_, nullptr);
  const DemoRecord& demo = outputs_->at(0).demos.at(0);
  std::ifstream in(Episode() / "robot.jsonl");
  std::string line;
  int t = 0;
  while (std::getline(in, line)) {
    ASSERT_LT(t, demo.num_frames);
    const json r = json::parse(line);
    EXPECT_EQ(r["frame"], t);
    const json& ee = r["end_effectors"]["right"];
    const double* truth = demo.world_from_ee.data() + 7 * t;
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(ee["world_from_ee"]["translation_m"][i].get<double>(), truth[i], 1e-6);
    }
    const double sign = truth[3] < 0 ? -1 : 1;  // the writer makes w >= 0
    for (int i = 0; i < 4; ++i) {
      EXPECT_NEAR(ee["world_from_ee"]["rotation_wxyz"][i].get<double>(), sign * truth[3 + i], 1e-6);
    }
    EXPECT_NEAR(ee["gripper_closure"].get<double>(), demo.closure[t], 1e-6);
    ++t;
  }
  EXPECT_EQ(t, demo.num_frames);
}

}  // namespace
}  // namespace giftprep::samples

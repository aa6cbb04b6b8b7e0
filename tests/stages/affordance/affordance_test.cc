// affordance: 6-D rotation layouts, tokens of hand-built frames against values
// computed here by hand, invariance to a rigid transform of the world, and the anchor on the
// generated samples (the Lift checks are in tests/stages/replay/replay_stage_test.cc, which
// replays Lift once for both stages).
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <string>

#include "pipeline/tensor_file.h"
#include "stages/affordance/tokens.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using affordance::Rot6dLayout;
using nlohmann::json;

TEST(Rot6d, DesignTestVectorAndDecode) {
  Eigen::Matrix3d r;
  r << 0, 0, 1, 1, 0, 0, 0, 1, 0;
  using A = std::array<double, 6>;
  EXPECT_EQ(affordance::EncodeRot6d(r, Rot6dLayout::kColumns), (A{0, 1, 0, 0, 0, 1}));
  EXPECT_EQ(affordance::EncodeRot6d(r, Rot6dLayout::kColumnsInterleaved), (A{0, 0, 1, 0, 0, 1}));
  EXPECT_EQ(affordance::EncodeRot6d(r, Rot6dLayout::kRows), (A{0, 0, 1, 1, 0, 0}));
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  for (Rot6dLayout layout :
       {Rot6dLayout::kColumns, Rot6dLayout::kColumnsInterleaved, Rot6dLayout::kRows}) {
    EXPECT_TRUE(
        affordance::DecodeRot6d(affordance::EncodeRot6d(r, layout), layout).isApprox(r, 1e-12));
    for (int i = 0; i < 20; ++i) {
      const Eigen::Matrix3d q =
          Eigen::Quaterniond(n(rng), n(rng), n(rng), n(rng)).normalized().toRotationMatrix();
      const Eigen::Matrix3d back =
          affordance::DecodeRot6d(affordance::EncodeRot6d(q, layout), layout);
      EXPECT_LT((back - q).norm(), 1e-12);
    }
  }
  // Gram-Schmidt turns any two independent vectors into a rotation.
  const Eigen::Matrix3d g = affordance::DecodeRot6d({2, 0, 0, 1, 3, 0}, Rot6dLayout::kColumns);
  EXPECT_TRUE((g.transpose() * g).isIdentity(1e-12));
  EXPECT_NEAR(g.determinant(), 1.0, 1e-12);
  EXPECT_FALSE(affordance::ParseRot6dLayout("quaternion").ok());
}

Eigen::Isometry3d Pose(double x, double y, double z, double yaw) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  p.translation() = Eigen::Vector3d(x, y, z);
  return p;
}

TEST(Tokens, HandBuiltFrame) {
  // Anchor at (1, 2, 3) turned 90° about z; object 0.5 m along world x from it, unrotated; the
  // end effector 0.1 m above the object.
  const auto anchor = Pose(1, 2, 3, M_PI / 2);
  const auto object = Pose(1.5, 2, 3, 0);
  const auto ee = Pose(1.5, 2, 3.1, 0);
  const auto tok =
      affordance::ObjectToken(affordance::kObject, anchor, object, ee, Rot6dLayout::kColumns);
  // In the anchor frame (x_a = world y, y_a = -world x): the object is at (0, -0.5, 0), turned
  // -90° about z: R = [[0,1,0],[-1,0,0],[0,0,1]], columns (0,-1,0) and (1,0,0).
  const float want[20] = {4, 0, -0.5f, 0, 0, -1, 0, 1, 0, 0,  // role, p(k|a), r6(k|a)
                          0, 0, 0.1f,  1, 0, 0,  0, 1, 0,     // p(e|k), r6(e|k) = identity
                          -1};
  for (int i = 0; i < 20; ++i) EXPECT_NEAR(tok[i], want[i], 1e-6) << "channel " << i;
  const auto etok = affordance::EndEffectorToken(affordance::kRightEndEffector, anchor, ee, 1.0,
                                                 Rot6dLayout::kRows);
  // rows of R = [[0,1,0],[-1,0,0],[0,0,1]]: (0,1,0) and (-1,0,0).
  const float ewant[20] = {2, 0, -0.5f, 0.1f, 0, 1, 0, -1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 1};
  for (int i = 0; i < 20; ++i) EXPECT_NEAR(etok[i], ewant[i], 1e-6) << "channel " << i;
}

TEST(Tokens, InvariantToARigidTransformOfTheWorld) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  auto random_pose = [&] {
    Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
    p.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    p.translation() = Eigen::Vector3d(u(rng), u(rng), u(rng));
    return p;
  };
  for (int trial = 0; trial < 20; ++trial) {
    const auto a = random_pose(), o = random_pose(), e = random_pose(), g = random_pose();
    for (Rot6dLayout layout :
         {Rot6dLayout::kColumns, Rot6dLayout::kColumnsInterleaved, Rot6dLayout::kRows}) {
      const auto t1 = affordance::ObjectToken(affordance::kAnchor, a, o, e, layout);
      const auto t2 = affordance::ObjectToken(affordance::kAnchor, g * a, g * o, g * e, layout);
      const auto e1 = affordance::EndEffectorToken(affordance::kLeftEndEffector, a, e, 0, layout);
      const auto e2 =
          affordance::EndEffectorToken(affordance::kLeftEndEffector, g * a, g * e, 0, layout);
      for (int i = 0; i < 20; ++i) {
        EXPECT_NEAR(t1[i], t2[i], 1e-5);
        EXPECT_NEAR(e1[i], e2[i], 1e-5);
      }
    }
  }
}

TEST(AffordanceStage, SampleAnchorsAreTheGroundTruthFirstInteractedObject) {
  TempDir dir;
  const fs::path world = dir.path() / "world";
  CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), world.string(),
                                  "--tasks", "pick_place,open_drawer,bimanual_insert", "--demos",
                                  "2", "--no-images", "--no-rgbd"});
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  WriteText(world / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: libero, kind: sim_hdf5, path: libero}\n"
            "replay: {cameras: [agentview], width: 32, height: 32}\n"
            "affordance: {slots: 5}\n");
  CommandResult r = RunCommand({BinaryPath("giftprep").string(), "-w", world.string(), "make",
                                "affordance", "affordance_stats"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  int demos = 0;
  for (const std::string task : {"pick_place", "open_drawer", "bimanual_insert"}) {
    const json gt = json::parse(ReadText(world / "ground_truth" / (task + ".json")));
    for (const json& gd : gt["demos"]) {
      SCOPED_TRACE(task + " " + gd["name"].get<std::string>());
      const fs::path ep =
          world / "out" / "affordance" / "libero" / task / gd["name"].get<std::string>();
      const json doc = json::parse(ReadText(ep / "affordance.json"));
      ASSERT_FALSE(gd["first_contact"]["entity"].get<std::string>().empty());
      EXPECT_EQ(doc["anchor"]["entity"], gd["first_contact"]["entity"]);
      EXPECT_EQ(doc["anchor"]["from"], "first_contact");
      auto file = SafetensorsFile::Open(ep / "affordance.safetensors");
      ASSERT_TRUE(file.ok()) << file.status().message();
      const int T = gd["num_frames"];
      auto tokens = file->Read<float>("tokens", {T, 5, 20});
      auto valid = file->Read<uint8_t>("valid", {T, 5});
      ASSERT_TRUE(tokens.ok() && valid.ok());
      // Slot 0 is the anchor, in its own frame: p = 0, R = I.
      const float* a = tokens->data();
      EXPECT_EQ(a[0], 3);
      for (int i = 1; i <= 3; ++i) EXPECT_NEAR(a[i], 0, 1e-6);
      const size_t used = doc["slot_assignment"].size();
      for (size_t k = 0; k < 5; ++k) {
        EXPECT_EQ((*valid)[k], k < used ? 1 : 0) << k;
        if (k >= used) {
          for (int i = 0; i < 20; ++i) EXPECT_EQ(a[k * 20 + i], 0.0f);
        }
      }
      // Each gripper slot's f is the recorded command's state: closed while it is positive
      // (the drawer is released with a partly open command, -0.25).
      auto frames = SafetensorsFile::Open(world / "out" / "replay" / "libero" / task /
                                          gd["name"].get<std::string>() / "frames.safetensors");
      ASSERT_TRUE(frames.ok()) << frames.status().message();
      auto command = frames->Read<float>("gripper_command");
      ASSERT_TRUE(command.ok());
      const size_t arms = command->size() / static_cast<size_t>(T);
      for (const json& slot : doc["slot_assignment"]) {
        if (slot["name"] != slot["end_effector"]) continue;  // an object slot
        const size_t k = slot["index"];
        const size_t arm = slot["end_effector"] == "gripper1" ? 1 : 0;
        for (int t = 0; t < T; ++t) {
          const float f = (*tokens)[(static_cast<size_t>(t) * 5 + k) * 20 + 19];
          EXPECT_EQ(f, (*command)[static_cast<size_t>(t) * arms + arm] > 0 ? 1.0f : 0.0f)
              << "slot " << k << " frame " << t;
        }
      }
      if (task == "bimanual_insert") {
        EXPECT_EQ(used, 5u);  // two tubes, the rack, two grippers
        // The anchor's end effector is the arm that grasped it.
        const std::string arm = gd["first_contact"]["arm"];
        EXPECT_EQ(doc["slot_assignment"][0]["end_effector"],
                  arm == "left" ? "gripper1" : "gripper0");
      }
      ++demos;
    }
  }
  EXPECT_EQ(demos, 6);
  const json stats =
      json::parse(ReadText(world / "out" / "affordance_stats" / "affordance_stats.json"));
  EXPECT_EQ(stats["episodes"], 6);
  EXPECT_EQ(stats["mean"].size(), 6u);
  for (const auto& s : stats["std"]) EXPECT_GT(s.get<double>(), 0.0);
}

}  // namespace
}  // namespace giftprep::testing

// The replay stage through the shipped CLI: the generated samples against
// their ground truth, the real robosuite Lift demo, the frame filters, and bad inputs.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "stages/replay/entities.h"
#include "stages/replay/frame_filter.h"
#include "stages/replay/model_loader.h"
#include "tests/stages/replay/lift_reference.h"
#include "tests/support/h5_writer.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path SharedData() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return (fs::path(src ? src : ".") / ".." / "shared" / "datasets").lexically_normal();
}

CommandResult Giftprep(const fs::path& ws, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {BinaryPath("giftprep").string(), "-w", ws.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  return RunCommand(argv);
}

json ReadJson(const fs::path& p) { return json::parse(ReadText(p)); }

// numpy .npy (format 1.0, |u1, C order) payload.
std::vector<uint8_t> ReadNpyU8(const fs::path& p) {
  const std::string bytes = ReadText(p);
  const size_t header = static_cast<uint8_t>(bytes[8]) | (static_cast<uint8_t>(bytes[9]) << 8);
  return std::vector<uint8_t>(bytes.begin() + 10 + header, bytes.end());
}

using lift_reference::Tensor;

// ---- the generated sample world ------------------------------------------------------------

class SampleReplay : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    world_ = dir_->path() / "world";
    CommandResult gen =
        RunCommand({BinaryPath("giftprep-samples").string(), world_.string(), "--tasks",
                    "pick_place,bimanual_insert", "--demos", "2", "--no-rgbd"});
    ASSERT_EQ(gen.exit_code, 0) << gen.out << gen.err;
    WriteText(world_ / "giftprep.yaml",
              "version: 1\n"
              "sources:\n"
              "  - {name: libero, kind: sim_hdf5, path: libero}\n"
              "replay:\n"
              "  cameras: [agentview, robot0_eye_in_hand]\n");
    make_ = new CommandResult(Giftprep(world_, {"make", "replay"}));
  }
  static void TearDownTestSuite() {
    delete make_;
    delete dir_;
  }
  static TempDir* dir_;
  static fs::path world_;
  static CommandResult* make_;
};
TempDir* SampleReplay::dir_ = nullptr;
fs::path SampleReplay::world_;
CommandResult* SampleReplay::make_ = nullptr;

TEST_F(SampleReplay, InstanceMasksPosesAndCamerasMatchTheGroundTruth) {
  ASSERT_EQ(make_->exit_code, 0) << make_->out << make_->err;
  int episodes = 0;
  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    const json gt = ReadJson(world_ / "ground_truth" / (task + ".json"));
    for (const json& gd : gt["demos"]) {
      SCOPED_TRACE(task + " " + gd["name"].get<std::string>());
      const fs::path ep =
          world_ / "out" / "replay" / "libero" / task / gd["name"].get<std::string>();
      const json doc = ReadJson(ep / "episode.json");
      ++episodes;
      EXPECT_EQ(doc["instruction"], gt["instruction"]);
      EXPECT_EQ(doc["success"], gd["success"]);
      const int T = gd["num_frames"];
      ASSERT_EQ(doc["filters"]["kept_frames"], T);
      // Entities by name; the replayed instance ids index doc["entities"].
      std::vector<int> relevant_ids;
      std::map<std::string, size_t> replay_index;
      for (size_t e = 0; e < doc["entities"].size(); ++e) {
        const json& ent = doc["entities"][e];
        EXPECT_EQ(ent["instance_id"], e + 1);
        replay_index[ent["name"]] = e;
        if (ent["relevant"]) relevant_ids.push_back(static_cast<int>(e) + 1);
      }
      for (const json& ge : gt["entities"]) {
        ASSERT_TRUE(replay_index.contains(ge["name"])) << ge["name"];
        EXPECT_EQ(doc["entities"][replay_index[ge["name"]]]["relevant"], ge["relevant"]);
      }
      // First contact = the ground truth's anchor.
      if (gd["first_contact"]["frame"] == -1) {
        EXPECT_TRUE(doc["first_contact"].is_null());
      } else {
        ASSERT_FALSE(doc["first_contact"].is_null());
        EXPECT_EQ(doc["first_contact"]["entity"], gd["first_contact"]["entity"]);
        EXPECT_EQ(doc["first_contact"]["frame"], gd["first_contact"]["frame"]);
      }

      auto frames = SafetensorsFile::Open(ep / "frames.safetensors");
      ASSERT_TRUE(frames.ok()) << frames.status().message();
      const auto wfe = Tensor<double>(*frames, "world_from_entity");
      const size_t E = doc["entities"].size() - doc["end_effectors"].size();
      for (size_t ge = 0; ge < gt["entities"].size(); ++ge) {
        const size_t e = replay_index[gt["entities"][ge]["name"]];
        for (int t = 0; t < T; t += 7) {
          for (int k = 0; k < 7; ++k) {
            EXPECT_NEAR(wfe[(t * E + e) * 7 + k],
                        gd["frames"]["world_from_entity"][t][ge][k].get<double>(), 1e-9);
          }
        }
      }
      const auto wee = Tensor<double>(*frames, "world_from_ee");
      const auto closure = Tensor<float>(*frames, "closure");
      const size_t A = doc["end_effectors"].size();
      ASSERT_EQ(A, gt["end_effectors"].size());
      for (int t = 0; t < T; ++t) {
        for (size_t a = 0; a < A; ++a) {
          for (int k = 0; k < 7; ++k) {
            EXPECT_NEAR(wee[(t * A + a) * 7 + k],
                        gd["frames"]["world_from_ee"][t][a][k].get<double>(), 1e-9);
          }
          EXPECT_NEAR(closure[t * A + a], gd["frames"]["closure"][t][a][0].get<double>(), 1e-6);
        }
      }

      auto views = SafetensorsFile::Open(ep / "views.safetensors");
      ASSERT_TRUE(views.ok()) << views.status().message();
      const auto cfw = Tensor<double>(*frames, "cam_from_world");
      const auto K = Tensor<double>(*frames, "intrinsics");
      for (size_t v = 0; v < 2; ++v) {
        const json& gcam = gd["cameras"][v];
        const std::string cam = gcam["name"];
        ASSERT_EQ(doc["cameras"][v]["name"], cam);
        EXPECT_NEAR(K[v * 9 + 0], gcam["fx"].get<double>(), 1e-9);
        EXPECT_NEAR(K[v * 9 + 2], gcam["cx"].get<double>(), 1e-9);
        EXPECT_NEAR(K[v * 9 + 5], gcam["cy"].get<double>(), 1e-9);
        for (int t = 0; t < T; ++t) {
          for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) {
              EXPECT_NEAR(cfw[(t * 2 + v) * 12 + r * 4 + c],
                          gd["frames"]["cam_from_world"][t][v][r * 3 + c].get<double>(), 1e-9);
            }
            EXPECT_NEAR(cfw[(t * 2 + v) * 12 + r * 4 + 3],
                        gd["frames"]["cam_from_world"][t][v][9 + r].get<double>(), 1e-9);
          }
        }
        // Goal masks from the instance image vs the generator's: IoU >= 0.99 per view and frame.
        const auto instance = Tensor<uint16_t>(*views, cam + "/instance");
        const auto truth =
            ReadNpyU8(world_ / "ground_truth" / gcam["goal_mask_file"].get<std::string>());
        const int H = gcam["height"], W = gcam["width"];
        ASSERT_EQ(instance.size(), static_cast<size_t>(T) * H * W);
        ASSERT_EQ(truth.size(), instance.size());
        double worst = 1;
        for (int t = 0; t < T; ++t) {
          size_t inter = 0, uni = 0;
          for (size_t p = static_cast<size_t>(t) * H * W; p < static_cast<size_t>(t + 1) * H * W;
               ++p) {
            const bool mine = std::find(relevant_ids.begin(), relevant_ids.end(), instance[p]) !=
                              relevant_ids.end();
            const bool theirs = truth[p] != 0;
            inter += mine && theirs;
            uni += mine || theirs;
          }
          worst = std::min(worst, uni == 0 ? 1.0 : static_cast<double>(inter) / uni);
        }
        EXPECT_GE(worst, 0.99) << cam;
        // The stored LIBERO images (bottom-up) equal the re-render once flipped.
        const json& check = doc["cameras"][v]["image_check"];
        EXPECT_EQ(check["frame_offset"], 0) << check.dump();
        EXPECT_GE(check["mean_psnr_db"].get<double>(), 40.0) << check.dump();
        const auto depth = Tensor<float>(*views, cam + "/depth");
        ASSERT_EQ(depth.size(), instance.size());
        for (size_t p = 0; p < depth.size(); p += 97) EXPECT_GT(depth[p], 0.0f);
      }
    }
  }
  EXPECT_EQ(episodes, 4);
}

TEST_F(SampleReplay, RerunIsANoopAndASourceEntryChangeRebuildsThatSource) {
  ASSERT_EQ(make_->exit_code, 0);
  const auto before = TreeDigests(world_ / "out");
  CommandResult again = Giftprep(world_, {"make", "replay"});
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_EQ(TreeDigests(world_ / "out"), before);
  CommandResult st = Giftprep(world_, {"status", "--explain"});
  EXPECT_EQ(st.out.find("stale"), std::string::npos) << st.out;
  // A replay option or a source entry is part of the fingerprint, named by its leaf key.
  const std::string config = ReadText(world_ / "giftprep.yaml");
  WriteText(world_ / "giftprep.yaml", config + "  width: 96\n");
  st = Giftprep(world_, {"status", "--explain"});
  EXPECT_NE(st.out.find("config replay.width 128→96"), std::string::npos) << st.out;
  std::string changed = config;
  changed.replace(changed.find("path: libero}"), 13, "path: libero, instruction: do it}");
  WriteText(world_ / "giftprep.yaml", changed);
  st = Giftprep(world_, {"status", "--explain"});
  EXPECT_NE(st.out.find("config sources.libero.instruction \"\"→\"do it\""), std::string::npos)
      << st.out;
  WriteText(world_ / "giftprep.yaml", config);
  st = Giftprep(world_, {"status", "--explain"});
  EXPECT_EQ(st.out.find("stale"), std::string::npos) << st.out;
}

TEST_F(SampleReplay, FiltersKeepTheSuccessfulNonNoopFrames) {
  const fs::path ws = dir_->path() / "filtered";
  fs::create_directories(ws);
  WriteText(ws / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: libero, kind: sim_hdf5, path: " +
                (world_ / "libero").string() +
                "}\n"
                "replay:\n"
                "  cameras: [agentview]\n"
                "  width: 32\n"
                "  height: 32\n"
                "  drop_unsuccessful: true\n"
                "  drop_noops: true\n");
  CommandResult r = Giftprep(ws, {"make", "replay", "-e", "libero/pick_place/*"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const json gt = ReadJson(world_ / "ground_truth" / "pick_place.json");
  int excluded = 0;
  for (const json& gd : gt["demos"]) {
    const fs::path ep =
        ws / "out" / "replay" / "libero" / "pick_place" / gd["name"].get<std::string>();
    const json doc = ReadJson(ep / "episode.json");
    auto frames = SafetensorsFile::Open(ep / "frames.safetensors");
    ASSERT_TRUE(frames.ok());
    const auto index = Tensor<int64_t>(*frames, "frame_index");
    if (!gd["success"].get<bool>()) {
      ++excluded;
      EXPECT_FALSE(doc["excluded"].is_null());
      EXPECT_TRUE(index.empty());
      continue;
    }
    EXPECT_TRUE(doc["excluded"].is_null());
    // Kept rows are those the ground truth does not mark as no-ops (the sample's no-ops repeat the
    // gripper command, so OpenVLA's rule and the generator's agree).
    std::vector<int64_t> expected;
    for (size_t t = 0; t < gd["noop"].size(); ++t) {
      if (gd["noop"][t] == 0) expected.push_back(static_cast<int64_t>(t));
    }
    EXPECT_LT(expected.size(), gd["noop"].size()) << "the sample demo should have no-ops";
    EXPECT_EQ(index, expected);
    // Each kept frame carries the state of its source row.
    const auto wfe = Tensor<double>(*frames, "world_from_entity");
    const size_t E = doc["entities"].size() - doc["end_effectors"].size();
    for (size_t t = 0; t < index.size(); ++t) {
      EXPECT_NEAR(wfe[t * E * 7], gd["frames"]["world_from_entity"][index[t]][0][0].get<double>(),
                  1e-9);
    }
  }
  EXPECT_EQ(excluded, 1);  // the scripted failure
}

// ---- frame filters (unit) -------------------------------------------------------------------

TEST(FrameFilter, OpenVlaNoopRuleComparesWithTheLastKeptGripper) {
  // rows: move, still (same gripper), still (gripper changes), still (same), move
  const std::vector<double> a = {0.1, 0, 0, 0, 0,   0,    -1,  //
                                 0,   0, 0, 0, 0,   0,    -1,  //
                                 0,   0, 0, 0, 0,   0,    1,   //
                                 0,   0, 0, 0, 0,   5e-5, 1,   //
                                 0,   0, 0, 0, 0.2, 0,    1};
  auto kept = replay::KeepNonNoopFrames(a, 5, 7, 7, 1e-4);
  ASSERT_TRUE(kept.ok());
  EXPECT_EQ(*kept, (std::vector<int64_t>{0, 2, 4}));
  // The first frame is judged on motion alone.
  auto first = replay::KeepNonNoopFrames({0, 0, 0, 0, 0, 0, 1}, 1, 7, 7, 1e-4);
  ASSERT_TRUE(first.ok());
  EXPECT_TRUE(first->empty());
  // Bimanual: a frame is a no-op only when both arms are.
  auto two = replay::KeepNonNoopFrames({0.5, 0, 0, 0, 0, 0, 1, 0,   0, 0, 0, 0, 0, 1,  //
                                        0,   0, 0, 0, 0, 0, 1, 0.3, 0, 0, 0, 0, 0, 1},
                                       2, 14, 7, 1e-4);
  ASSERT_TRUE(two.ok());
  EXPECT_EQ(*two, (std::vector<int64_t>{0, 1}));
  EXPECT_FALSE(replay::KeepNonNoopFrames({0, 0, 0, 0, 0}, 1, 5, 7, 1e-4).ok());
}

TEST(FrameFilter, SuccessEvidence) {
  replay::SuccessEvidence ev;
  ev.rewards = {0, 0, 1};
  ev.dones = {0, 0, 0};
  EXPECT_EQ(replay::DecideSuccess(ev, "auto")->success, true);
  EXPECT_EQ(replay::DecideSuccess(ev, "dones")->success, false);
  ev.rewards = {0, 1, 0};
  EXPECT_EQ(replay::DecideSuccess(ev, "rewards")->success, false);
  EXPECT_FALSE(replay::DecideSuccess(ev, "none")->success.has_value());
  replay::SuccessEvidence empty;
  EXPECT_FALSE(replay::DecideSuccess(empty, "auto")->success.has_value());
  EXPECT_FALSE(replay::DecideSuccess(empty, "rewards").ok());
}

// ---- entities (unit) --------------------------------------------------------------------------

// The name of the entity a geom belongs to ("-": none).
std::string GeomEntity(const replay::EntityIndex& index, const mjModel* m, const char* geom) {
  const int e = index.geom_entity[mj_name2id(m, mjOBJ_GEOM, geom)];
  return e < 0 ? std::string("-") : index.entities[e].name;
}

TEST(Entities, BodiesAndGeomsMapByRootAndLongestPrefix) {
  const char* xml = R"(<mujoco>
  <worldbody>
    <body name="plate_1_main"><freejoint/><geom name="plate_1_g0" size="0.05"/></body>
    <body name="plate_10_main"><freejoint/><geom name="plate_10_g0" size="0.05"/></body>
    <body name="wooden_cabinet_1_main" pos="1 0 0">
      <geom name="wooden_cabinet_1_g0" type="box" size="0.1 0.1 0.1"/>
      <body name="wooden_cabinet_1_top_level"><joint name="drawer" type="slide"/>
        <geom name="top_handle" type="box" size="0.01 0.01 0.01"/></body>
    </body>
    <body name="table"><geom name="table_visual" type="box" size="1 1 0.01"/></body>
    <body name="gripper0_base" pos="0 0 1"><joint type="slide" axis="0 0 1"/>
      <geom name="palm" type="box" size="0.01 0.01 0.01"/>
      <site name="gripper0_grip_site"/>
      <body name="gripper0_finger1"><joint name="gripper0_finger_joint1" type="slide" range="0 0.04"/>
        <geom name="pad1" type="box" size="0.01 0.01 0.01"/></body>
      <body name="gripper0_finger2"><joint name="gripper0_finger_joint2" type="slide" range="-0.04 0"/>
        <geom name="pad2" type="box" size="0.01 0.01 0.01"/></body>
    </body>
  </worldbody>
</mujoco>)";
  auto model = replay::LoadModel(xml, {{"."}, "error"}, "tiny");
  ASSERT_TRUE(model.ok()) << model.status().message();
  const mjModel* m = model->model();
  std::vector<replay::EntitySpec> specs = {{"plate_1", "object", "plate", true, ""},
                                           {"plate_10", "object", "plate", false, ""},
                                           {"wooden_cabinet_1", "fixture", "cabinet", false, ""},
                                           {"ghost_1", "object", "", false, ""}};
  auto index = replay::IndexEntities(m, specs, replay::DefaultEndEffectors(m), "tiny");
  ASSERT_TRUE(index.ok()) << index.status().message();
  ASSERT_EQ(index->entities.size(), 4u);  // ghost_1 dropped, gripper0 appended
  ASSERT_EQ(index->warnings.size(), 1u);
  EXPECT_NE(index->warnings[0].find("ghost_1"), std::string::npos);
  auto entity_of = [&](const char* geom) { return GeomEntity(*index, m, geom); };
  EXPECT_EQ(entity_of("plate_1_g0"), "plate_1");
  EXPECT_EQ(entity_of("plate_10_g0"), "plate_10");
  EXPECT_EQ(entity_of("top_handle"), "wooden_cabinet_1");  // child body of the fixture's root
  EXPECT_EQ(entity_of("table_visual"), "-");
  EXPECT_EQ(entity_of("pad1"), "gripper0");
  EXPECT_EQ(entity_of("palm"), "gripper0");
  EXPECT_EQ(index->end_effectors[0].arm, "right");
  ASSERT_EQ(index->ee_fingers[0].size(), 2u);
  std::vector<double> qpos(m->nq, 0.0);
  qpos[index->ee_fingers[0][0].qpos_address] = 0.04;
  qpos[index->ee_fingers[0][1].qpos_address] = -0.04;
  EXPECT_DOUBLE_EQ(replay::Closure(index->ee_fingers[0], qpos.data()), 0.0);  // fully open
  qpos[index->ee_fingers[0][0].qpos_address] = 0.01;
  qpos[index->ee_fingers[0][1].qpos_address] = -0.01;
  EXPECT_DOUBLE_EQ(replay::Closure(index->ee_fingers[0], qpos.data()), 0.75);
  // Without finger joints the closure is unknown, not "open".
  EXPECT_TRUE(std::isnan(replay::Closure({}, qpos.data())));
  // A relevant entity the model lacks is an error naming it.
  specs[0].name = "plate_2";
  auto missing = replay::IndexEntities(m, specs, {}, "tiny");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("plate_2"), std::string::npos);
}

// LIBERO's fixtures as LIBERO composes them: the region sites sit on the drawer bodies
// (top_region), on the frame (top_side), on the stove's burner, whose plate is a fixed child body
// (cook_region), and on the arena's table body (table regions; the BDDL's `main_table` has no
// body).
TEST(Entities, AFixtureRegionIsThePartOfTheFixtureItsSiteIsOn) {
  const char* xml = R"(<mujoco>
  <worldbody>
    <site name="wooden_cabinet_1_front_region" pos="0 0 0.9"/>
    <body name="table">
      <geom name="table_top" type="box" size="1 1 0.01"/>
      <site name="main_table_stove_front_region" pos="0 0 0.02"/>
    </body>
    <body name="wooden_cabinet_1_main" pos="1 0 0">
      <body name="wooden_cabinet_1_base">
        <site name="wooden_cabinet_1_top_side" pos="0 0 0.22"/>
        <geom name="wooden_cabinet_1_g0" type="box" size="0.1 0.1 0.1"/>
        <body name="wooden_cabinet_1_cabinet_top">
          <joint name="wooden_cabinet_1_top_level" type="slide" range="-0.16 0.01"/>
          <site name="wooden_cabinet_1_top_region" pos="0 0 0.18"/>
          <geom name="wooden_cabinet_1_g1" type="box" size="0.01 0.01 0.01"/>
          <body><geom name="drawer_knob" type="box" size="0.01 0.01 0.01"/></body>
        </body>
      </body>
    </body>
    <body name="flat_stove_1_main" pos="-1 0 0">
      <geom name="flat_stove_1_box" type="box" size="0.1 0.1 0.01"/>
      <body name="flat_stove_1_burner">
        <site name="flat_stove_1_cook_region" pos="0 0 0.02"/>
        <geom name="flat_stove_1_collision_burner" type="box" size="0.05 0.05 0.001"/>
        <body name="flat_stove_1_burner_plate">
          <geom name="flat_stove_1_plate" type="box" size="0.04 0.04 0.001"/>
        </body>
        <body name="flat_stove_1_knob">
          <joint name="flat_stove_1_knob_turn" type="hinge" range="0 1"/>
          <geom name="flat_stove_1_knob_g" type="box" size="0.01 0.01 0.01"/>
        </body>
        <body><site name="flat_stove_1_back_region"/></body>
      </body>
    </body>
  </worldbody>
</mujoco>)";
  auto model = replay::LoadModel(xml, {{"."}, "error"}, "tiny");
  ASSERT_TRUE(model.ok()) << model.status().message();
  const mjModel* m = model->model();
  replay::BddlTask task;
  task.fixtures = {{"main_table", "table"},
                   {"wooden_cabinet_1", "wooden_cabinet"},
                   {"flat_stove_1", "flat_stove"}};
  task.objects_of_interest = {{"wooden_cabinet_1_top_region", "region", "wooden_cabinet_1"},
                              {"wooden_cabinet_1_top_side", "region", "wooden_cabinet_1"},
                              {"flat_stove_1_cook_region", "region", "flat_stove_1"}};
  auto specs = replay::EntitiesFromBddl(task);
  ASSERT_EQ(specs.size(), 6u);
  EXPECT_EQ(specs[0].name, "wooden_cabinet_1_top_region");
  EXPECT_EQ(specs[0].part_of, "wooden_cabinet_1");
  EXPECT_TRUE(specs[0].relevant);
  EXPECT_EQ(specs[0].kind, "fixture");
  EXPECT_EQ(specs[4].name, "wooden_cabinet_1");
  EXPECT_FALSE(specs[4].relevant);

  auto index = replay::IndexEntities(m, specs, {}, "tiny");
  ASSERT_TRUE(index.ok()) << index.status().message();
  ASSERT_EQ(index->entities.size(), 5u);  // main_table has no body: dropped
  auto entity_of = [&](const char* geom) { return GeomEntity(*index, m, geom); };
  // The drawer's geoms, with its fixed child's, are the region; the frame's are top_side's.
  EXPECT_EQ(entity_of("wooden_cabinet_1_g1"), "wooden_cabinet_1_top_region");
  EXPECT_EQ(entity_of("drawer_knob"), "wooden_cabinet_1_top_region");
  EXPECT_EQ(entity_of("wooden_cabinet_1_g0"), "wooden_cabinet_1_top_side");
  EXPECT_EQ(index->pose_body[0], mj_name2id(m, mjOBJ_BODY, "wooden_cabinet_1_cabinet_top"));
  EXPECT_EQ(index->entities[0].mask_rule.rfind("site_body: site 'wooden_cabinet_1_top_region' is "
                                               "on body 'wooden_cabinet_1_cabinet_top'",
                                               0),
            0u)
      << index->entities[0].mask_rule;
  EXPECT_EQ(index->entities[1].mask_rule.rfind("site_body:", 0), 0u);
  // The burner and its fixed plate are the cook region; the knob on its hinge and the stove's box
  // stay the stove's.
  EXPECT_EQ(entity_of("flat_stove_1_collision_burner"), "flat_stove_1_cook_region");
  EXPECT_EQ(entity_of("flat_stove_1_plate"), "flat_stove_1_cook_region");
  EXPECT_EQ(entity_of("flat_stove_1_knob_g"), "flat_stove_1");
  EXPECT_EQ(entity_of("flat_stove_1_box"), "flat_stove_1");

  // A table region: its site is on the arena's table, which is the mask.
  task.objects_of_interest = {{"main_table_stove_front_region", "region", "main_table"}};
  auto table = replay::IndexEntities(m, replay::EntitiesFromBddl(task), {}, "tiny");
  ASSERT_TRUE(table.ok()) << table.status().message();
  EXPECT_EQ(table->entities[0].name, "main_table_stove_front_region");
  EXPECT_EQ(table->entities[0].mask_rule.rfind("site_body: site 'main_table_stove_front_region' "
                                               "is on body 'table'",
                                               0),
            0u)
      << table->entities[0].mask_rule;
  EXPECT_EQ(GeomEntity(*table, m, "table_top"), "main_table_stove_front_region");

  // A site on the world body, or on an unnamed body, or none at all: the whole fixture stands
  // for the region, by the fixture's name, at the region's place; the fixture's own entry is
  // folded into it, whether it comes after the region or before.
  const std::vector<std::pair<replay::BddlInterest, std::string>> fallbacks = {
      {{"wooden_cabinet_1_front_region", "region", "wooden_cabinet_1"}, "is on the world body"},
      {{"wooden_cabinet_1_bottom_region", "region", "wooden_cabinet_1"},
       "the model has no site 'wooden_cabinet_1_bottom_region'"},
      {{"flat_stove_1_back_region", "region", "flat_stove_1"}, "is on a body without a name"}};
  for (const auto& [region, why] : fallbacks) {
    SCOPED_TRACE(region.name);
    for (const bool fixture_first : {false, true}) {
      task.objects_of_interest = {region};
      if (fixture_first) {
        task.objects_of_interest.insert(task.objects_of_interest.begin(),
                                        {region.entity, "fixture", region.entity});
      }
      auto whole = replay::IndexEntities(m, replay::EntitiesFromBddl(task), {}, "tiny");
      ASSERT_TRUE(whole.ok()) << whole.status().message();
      const replay::EntitySpec& e = whole->entities[0];
      EXPECT_EQ(e.name, region.entity);
      EXPECT_TRUE(e.part_of.empty());
      EXPECT_TRUE(e.relevant);
      EXPECT_EQ(e.mask_rule.rfind("fixture: ", 0), 0u) << e.mask_rule;
      EXPECT_NE(e.mask_rule.find(why), std::string::npos) << e.mask_rule;
      const char* geom = region.entity == "flat_stove_1" ? "flat_stove_1_plate" : "drawer_knob";
      EXPECT_EQ(GeomEntity(*whole, m, geom), region.entity);
      for (size_t k = 1; k < whole->entities.size(); ++k)
        EXPECT_NE(whole->entities[k].name, region.entity);
      EXPECT_EQ(std::count_if(whole->warnings.begin(), whole->warnings.end(),
                              [](const std::string& w) {
                                return w.find("folded into the region's") != std::string::npos;
                              }),
                1);
    }
  }

  // Two regions that take the same part: the second is folded into the first, with a warning.
  task.objects_of_interest = {{"wooden_cabinet_1_bottom_region", "region", "wooden_cabinet_1"},
                              {"wooden_cabinet_1_middle_region", "region", "wooden_cabinet_1"}};
  auto twice = replay::IndexEntities(m, replay::EntitiesFromBddl(task), {}, "tiny");
  ASSERT_TRUE(twice.ok()) << twice.status().message();
  EXPECT_EQ(twice->entities[0].name, "wooden_cabinet_1");
  EXPECT_NE(twice->entities[1].name, "wooden_cabinet_1_middle_region");
  EXPECT_EQ(GeomEntity(*twice, m, "wooden_cabinet_1_g1"), "wooden_cabinet_1");
  ASSERT_FALSE(twice->warnings.empty());
  EXPECT_NE(twice->warnings[0].find("region 'wooden_cabinet_1_middle_region' takes the same part "
                                    "of the model as region 'wooden_cabinet_1_bottom_region'"),
            std::string::npos);

  // A region that names no fixture is refused, naming it.
  task.objects_of_interest = {{"floating_region", "region", ""}};
  auto orphan = replay::IndexEntities(m, replay::EntitiesFromBddl(task), {}, "tiny");
  ASSERT_FALSE(orphan.ok());
  EXPECT_NE(orphan.status().message().find("region 'floating_region' names no fixture"),
            std::string::npos);
}

// ---- the real robosuite Lift demo -------------------------------------------------------------

std::string LiftConfig(const std::string& policy, const std::string& extra = "",
                       const std::string& cameras = "agentview") {
  const fs::path lift = SharedData() / "robosuite-lift";
  return "version: 1\n"
         "sources:\n"
         "  - name: lift\n"
         "    kind: sim_hdf5\n"
         "    path: " +
         (lift / "demo.hdf5").string() +
         "\n"
         "    asset_roots: [" +
         (lift / "assets").string() +
         "]\n"
         "    missing_assets: " +
         policy +
         "\n"
         "    entities: [cube]\n"
         "replay:\n"
         "  cameras: [" +
         cameras + "]\n" + extra;
}

// Also builds the affordance stage over the same replay, so Lift is replayed once; and compares
// it with what MuJoCo 2.2.2 gave (lift_reference.h): the same poses, the same instance ids but
// for rasterisation ties on silhouettes.
TEST(LiftReplay, AllDemosReplayWithTheMissingMeshesDroppedAndTheAnchorIsTheCube) {
  TempDir ws;
  WriteText(ws.path() / "giftprep.yaml",
            LiftConfig("drop_geoms", "  render: {backend: osmesa}\n", "agentview, frontview"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay", "affordance"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  for (const std::string demo : {"demo_1", "demo_2", "demo_3"}) {
    SCOPED_TRACE(demo);
    const fs::path ep = ws.path() / "out" / "replay" / "lift" / "robosuite-lift" / demo;
    const json doc = ReadJson(ep / "episode.json");
    EXPECT_EQ(doc["source"]["layout"], "robosuite_raw");
    EXPECT_EQ(doc["model"]["dropped_geoms"].size(), 2u) << doc["model"].dump();
    ASSERT_EQ(doc["entities"][0]["name"], "cube");
    EXPECT_EQ(doc["end_effectors"][0]["name"], "gripper0");
    auto frames = SafetensorsFile::Open(ep / "frames.safetensors");
    auto views = SafetensorsFile::Open(ep / "views.safetensors");
    ASSERT_TRUE(frames.ok() && views.ok());
    lift_reference::ExpectSameAsMujoco222(*frames, *views, demo, {"agentview", "frontview"});
    const json& sim = doc["simulator"];
    EXPECT_EQ(sim["mujoco_replayed"], mj_versionString());
    EXPECT_EQ(sim["mujoco_recorded"], "2.3") << sim.dump();
    EXPECT_NE(sim["mujoco_recorded_from"].get<std::string>().find("repository_version"),
              std::string::npos);
    EXPECT_EQ(sim["renderer"]["backend"], "osmesa");
    EXPECT_FALSE(sim["renderer"]["gl_renderer"].get<std::string>().empty());
    const auto instance = Tensor<uint16_t>(*views, "agentview/instance");
    const size_t T = doc["filters"]["kept_frames"], HW = 128 * 128;
    ASSERT_EQ(instance.size(), T * HW);
    size_t min_pixels = HW;
    for (size_t t = 0; t < T; ++t) {
      min_pixels = std::min<size_t>(
          min_pixels, std::count(instance.begin() + t * HW, instance.begin() + (t + 1) * HW, 1));
    }
    EXPECT_GT(min_pixels, 10u) << "the cube is visible in agentview in every frame";
    ASSERT_FALSE(doc["first_contact"].is_null());
    EXPECT_EQ(doc["first_contact"]["entity"], "cube");
    EXPECT_EQ(doc["first_contact"]["end_effector"], "gripper0");
    const auto wfe = Tensor<double>(*frames, "world_from_entity");
    const size_t E = doc["entities"].size() - doc["end_effectors"].size();
    EXPECT_GE(wfe[((T - 1) * E) * 7 + 2] - wfe[2], 0.04) << "the cube is lifted 4 cm";
    // The gripper is commanded open at the start and closed at the end (holding the cube).
    const auto command = Tensor<float>(*frames, "gripper_command");
    ASSERT_EQ(command.size(), T);
    EXPECT_LT(command[0], 0.0f);
    EXPECT_GT(command[T - 1], 0.0f);
    // Closure comes from finger travel: both fingers rest on the 4 cm cube at the end.
    const auto closure = Tensor<float>(*frames, "closure");
    EXPECT_GT(closure[T - 1], 0.3f);
    EXPECT_LT(closure[T - 1], 0.7f);

    // Affordance: the anchor is the cube; at the grasp (the first closed frame after the first
    // contact) the end effector is within 3 cm of the cube's origin.
    const fs::path aff = ws.path() / "out" / "affordance" / "lift" / "robosuite-lift" / demo;
    const json adoc = ReadJson(aff / "affordance.json");
    EXPECT_EQ(adoc["anchor"]["entity"], "cube");
    auto afile = SafetensorsFile::Open(aff / "affordance.safetensors");
    ASSERT_TRUE(afile.ok()) << afile.status().message();
    const auto tokens = Tensor<float>(*afile, "tokens");
    const auto closed = Tensor<uint8_t>(*afile, "closure_binary");
    const size_t K = adoc["slots"];
    ASSERT_EQ(tokens.size(), T * K * 20);
    size_t grasp = adoc["anchor"]["frame"].get<size_t>();
    while (grasp < T && closed[grasp] == 0) ++grasp;
    ASSERT_LT(grasp, T) << "the gripper never closes after the first contact";
    const float* ee_in_cube = &tokens[(grasp * K + 0) * 20 + 10];
    const double dist = std::sqrt(ee_in_cube[0] * ee_in_cube[0] + ee_in_cube[1] * ee_in_cube[1] +
                                  ee_in_cube[2] * ee_in_cube[2]);
    EXPECT_LT(dist, 0.03) << "frame " << grasp;
  }
}

TEST(LiftReplay, MissingAssetsUnderErrorNameBothMeshesAndWriteNothing) {
  TempDir ws;
  WriteText(ws.path() / "giftprep.yaml", LiftConfig("error"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay", "-e", "lift/robosuite-lift/demo_1"});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;  // a configuration mistake
  const std::string all = r.out + r.err;
  EXPECT_NE(all.find("link5_vis_2.obj"), std::string::npos) << all;
  EXPECT_NE(all.find("link6_vis_16.obj"), std::string::npos) << all;
  EXPECT_FALSE(fs::exists(ws.path() / "out" / "replay" / "lift" / "robosuite-lift" / "demo_1"));
  EXPECT_NE(all.find("fix: set sources.lift.asset_roots"), std::string::npos) << all;
}

TEST(LiftReplay, MissingAssetsAreListedOncePerFile) {
  // The file's three demos share a model: the list of missing meshes is told once, the other two
  // demos get a line naming that demo, with the fix.
  TempDir ws;
  WriteText(ws.path() / "giftprep.yaml", LiftConfig("error"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay", "-k", "-j", "1"});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;  // fixed in giftprep.yaml (asset_roots)
  const std::string all = r.out + r.err;
  size_t listed = 0;
  for (size_t at = all.find("link5_vis_2.obj"); at != std::string::npos;
       at = all.find("link5_vis_2.obj", at + 1)) {
    ++listed;
  }
  // Named in the one full list (as the mesh and as the path tried), in no other demo's error.
  EXPECT_EQ(listed, 2U) << all;
  size_t repeats = 0;
  for (size_t at = all.find("are missing here too"); at != std::string::npos;
       at = all.find("are missing here too", at + 1)) {
    ++repeats;
  }
  EXPECT_EQ(repeats, 2U) << all;
  EXPECT_NE(all.find("the 2 asset file(s) missing for "), std::string::npos) << all;
}

// ---- bad inputs ---------------------------------------------------------------------------------

const char* kTinyModel = R"(<mujoco model="tiny">
  <visual><global offwidth="64" offheight="64"/></visual>
  <worldbody>
    <camera name="agentview" pos="0 -1 0.5" xyaxes="1 0 0 0 0.4 1"/>
    <body name="cube_main"><freejoint name="cube_joint0"/><geom name="cube_g0" type="box" size="0.02 0.02 0.02"/></body>
  </worldbody>
</mujoco>)";

// A robosuite raw file with one demo: states [5, width], actions [5, 7].
void WriteRawFile(const fs::path& path, size_t width, const std::string& model_xml) {
  H5Writer w(path);
  w.StrAttr("data", "env", "Tiny");
  w.StrAttr("data", "repository_version", "1.4.0");
  w.Group("data/demo_1");
  if (!model_xml.empty()) w.StrAttr("data/demo_1", "model_file", model_xml);
  std::vector<double> states(5 * width, 0.0);
  for (size_t t = 0; t < 5; ++t) {
    if (width > 4) states[t * width + 3] = 0.1;  // cube z
    if (width > 4) states[t * width + 4] = 1.0;  // qw
  }
  w.F64("data/demo_1/states", {5, width}, states);
  w.F64("data/demo_1/actions", {5, 7}, std::vector<double>(35, 0.0));
}

struct BadCase {
  std::string name;
  std::string expect;  // in the failure message
};

TEST(ReplayBadInput, ClearErrorsAndNoPartialArtifact) {
  TempDir dir;
  const fs::path src = dir.path() / "src";
  fs::create_directories(src / "good");
  fs::create_directories(src / "width");
  fs::create_directories(src / "nomodel");
  fs::create_directories(src / "escape");
  fs::create_directories(src / "truncated");
  WriteRawFile(src / "good" / "demo.hdf5", 1 + 7 + 6, kTinyModel);
  WriteRawFile(src / "width" / "demo.hdf5", 1 + 7 + 5, kTinyModel);
  WriteRawFile(src / "nomodel" / "demo.hdf5", 1 + 7 + 6, "");
  std::string escaping = kTinyModel;
  escaping.replace(escaping.find("<worldbody>"), 0,
                   "<asset><mesh name=\"m\" file=\"/etc/giftprep_outside.stl\"/></asset>\n");
  WriteRawFile(src / "escape" / "demo.hdf5", 1 + 7 + 6, escaping);
  {
    const std::string good = ReadText(src / "good" / "demo.hdf5");
    std::ofstream(src / "truncated" / "demo.hdf5", std::ios::binary)
        .write(good.data(), static_cast<std::streamsize>(good.size() / 2));
  }
  // A file on which libhdf5 itself segfaults (one byte of the Lift demo changed).
  fs::create_directories(src / "crash");
  {
    std::string lift = ReadText(SharedData() / "robosuite-lift" / "demo.hdf5");
    lift[2995] = 4;
    WriteText(src / "crash" / "demo.hdf5", lift);
  }
  const fs::path ws = dir.path() / "ws";
  fs::create_directories(ws);
  WriteText(ws / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: s, kind: sim_hdf5, path: " +
                src.string() +
                ", entities: [cube]}\n"
                "replay: {cameras: [agentview], width: 32, height: 32}\n");
  CommandResult r = Giftprep(ws, {"make", "replay", "-k"});
  EXPECT_EQ(r.exit_code, 1) << r.out << r.err;
  // The good episode is built; each bad one fails with its reason and leaves no folder.
  EXPECT_TRUE(fs::exists(ws / "out" / "replay" / "s" / "good" / "demo_1" / "episode.json"))
      << r.err;
  CommandResult st = Giftprep(ws, {"status", "--json"});
  std::map<std::string, std::string> errors;
  std::istringstream lines(st.out);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty()) continue;
    const json j = json::parse(line);
    if (j.value("state", "") == "failed") errors[j["episode"]] = j.dump();
  }
  const std::vector<BadCase> cases = {
      {"s/width/demo_1", "width 13, the model needs 1 + nq 7 + nv 6 = 14"},
      {"s/nomodel/demo_1", "model_file"},
      {"s/escape/demo_1", "giftprep_outside.stl"},
      {"s/truncated", "truncated/demo.hdf5"},
      {"s/crash", "crash/demo.hdf5: reading the demo list: the library crashed (signal 11"}};
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.name);
    ASSERT_TRUE(errors.contains(c.name)) << st.out;
    EXPECT_NE(errors[c.name].find(c.expect), std::string::npos) << errors[c.name];
    EXPECT_FALSE(fs::exists(ws / "out" / "replay" / c.name));
  }
  // `inspect` of that file: the same error, exit 2; of the intact demo outside any workspace:
  // its demos and what its model needs.
  const CommandResult bad = RunCommand(
      {BinaryPath("giftprep").string(), "inspect", (src / "crash" / "demo.hdf5").string()});
  EXPECT_EQ(bad.exit_code, 2) << bad.out << bad.err;
  EXPECT_NE(bad.err.find("the library crashed"), std::string::npos) << bad.err;
  const CommandResult lift = RunCommand({BinaryPath("giftprep").string(), "inspect",
                                         (SharedData() / "robosuite-lift" / "demo.hdf5").string()});
  EXPECT_EQ(lift.exit_code, 0) << lift.out << lift.err;
  EXPECT_NE(lift.out.find("demos[2].name: demo_3"), std::string::npos) << lift.out;
  EXPECT_NE(lift.out.find("set sources.<name>.asset_roots"), std::string::npos) << lift.out;

  // An unknown camera names the config field and the cameras the model has; it is a mistake of
  // the configuration, so make exits 2 (fix giftprep.yaml), not 1 (an item failed).
  WriteText(ws / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: s, kind: sim_hdf5, path: " +
                (src / "good").string() +
                ", entities: [cube]}\n"
                "replay: {cameras: [frontview], width: 32, height: 32}\n");
  CommandResult cam = Giftprep(ws, {"make", "replay"});
  EXPECT_EQ(cam.exit_code, 2);
  EXPECT_NE(cam.err.find("fix the configuration and run make again"), std::string::npos) << cam.err;
  EXPECT_NE((cam.out + cam.err).find("replay.cameras: camera 'frontview' is not in the model"),
            std::string::npos)
      << cam.out << cam.err;
  EXPECT_NE((cam.out + cam.err).find("agentview"), std::string::npos);
}

// A dexterous hand: replay records the thumb-index fingertip distance and the
// affordance closure follows it with hysteresis (closed below 3 cm, open above 5 cm).
TEST(DexterousHand, ClosureFollowsTheFingertipDistanceWithHysteresis) {
  const char* model = R"(<mujoco model="hand">
  <visual><global offwidth="32" offheight="32"/></visual>
  <worldbody>
    <camera name="agentview" pos="0 -1 0.5" xyaxes="1 0 0 0 0.4 1"/>
    <body name="cube_main"><freejoint name="cube_joint0"/><geom name="cube_g0" type="box" size="0.02 0.02 0.02"/></body>
    <body name="hand0_palm" pos="0 0 0.3">
      <site name="hand0_grip_site"/>
      <body name="hand0_thumb"><joint name="thumb" type="slide" axis="1 0 0" range="-0.1 0.1"/>
        <geom size="0.005"/><site name="thumb_tip"/></body>
      <body name="hand0_index" pos="0.1 0 0"><joint name="index" type="slide" axis="1 0 0" range="-0.1 0.1"/>
        <geom size="0.005"/><site name="index_tip"/></body>
    </body>
  </worldbody>
</mujoco>)";
  TempDir dir;
  const fs::path src = dir.path() / "hand";
  fs::create_directories(src);
  const std::vector<double> distance = {0.10, 0.06, 0.04, 0.02, 0.04, 0.06, 0.02};
  const size_t T = distance.size(), width = 1 + 9 + 8;
  {
    H5Writer w(src / "demo.hdf5");
    w.StrAttr("data", "env", "Hand");
    w.StrAttr("data", "repository_version", "1.4.0");
    w.StrAttr("data/demo_1", "model_file", model);
    std::vector<double> states(T * width, 0.0);
    for (size_t t = 0; t < T; ++t) {
      states[t * width + 0] = 0.05 * static_cast<double>(t);
      states[t * width + 4] = 1.0;                // cube qw
      states[t * width + 9] = distance[t] - 0.1;  // index slide: tips 0.1 m apart at 0
    }
    w.F64("data/demo_1/states", {T, width}, states);
    w.F64("data/demo_1/actions", {T, 7}, std::vector<double>(T * 7, 0.0));
  }
  WriteText(
      dir.path() / "giftprep.yaml",
      "version: 1\n"
      "sources:\n"
      "  - {name: s, kind: sim_hdf5, path: hand, entities: [cube]}\n"
      "replay:\n"
      "  cameras: [agentview]\n"
      "  width: 32\n"
      "  height: 32\n"
      "  end_effectors:\n"
      "    - {name: hand0, site: hand0_grip_site, thumb_site: thumb_tip, index_site: index_tip}\n");
  CommandResult r = Giftprep(dir.path(), {"make", "affordance"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  auto frames = SafetensorsFile::Open(dir.path() / "out/replay/s/hand/demo_1/frames.safetensors");
  ASSERT_TRUE(frames.ok());
  const auto tips = Tensor<float>(*frames, "fingertip_distance");
  ASSERT_EQ(tips.size(), T);
  for (size_t t = 0; t < T; ++t) EXPECT_NEAR(tips[t], distance[t], 1e-6);
  const fs::path aff = dir.path() / "out/affordance/s/hand/demo_1";
  const json doc = ReadJson(aff / "affordance.json");
  EXPECT_EQ(doc["closure_from"][0], "fingertip_distance");
  auto file = SafetensorsFile::Open(aff / "affordance.safetensors");
  ASSERT_TRUE(file.ok());
  EXPECT_EQ(Tensor<uint8_t>(*file, "closure_binary"), (std::vector<uint8_t>{0, 0, 0, 1, 1, 0, 1}));
  // The end-effector slot carries the closure in f.
  const auto tokens = Tensor<float>(*file, "tokens");
  const size_t K = doc["slots"];
  EXPECT_EQ(tokens[(3 * K + 1) * 20 + 19], 1.0f);
  EXPECT_EQ(tokens[(5 * K + 1) * 20 + 19], 0.0f);
  // A fingertip site the model lacks is an error naming it.
  WriteText(
      dir.path() / "giftprep.yaml",
      "version: 1\n"
      "sources:\n"
      "  - {name: s, kind: sim_hdf5, path: hand, entities: [cube]}\n"
      "replay:\n"
      "  cameras: [agentview]\n"
      "  end_effectors:\n"
      "    - {name: hand0, site: hand0_grip_site, thumb_site: pinky_tip, index_site: index_tip}\n");
  CommandResult bad = Giftprep(dir.path(), {"make", "replay"});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE((bad.out + bad.err).find("thumb_site 'pinky_tip' is not in the model"),
            std::string::npos)
      << bad.out << bad.err;
}

// A robot that wipes a table: no BDDL, no entities listed, no free body. The episode holds the end
// effector alone; the tokens are in the world frame with slot 0 (the anchor's) padding, and the
// report calls the anchor and goal-mask checks not applicable instead of failing them.
TEST(SceneWithoutObjects, BuildsWithTheWorldAsAnchor) {
  const std::string robot = R"(
    <camera name="agentview" pos="0 -1 0.5" xyaxes="1 0 0 0 0.4 1"/>
    <geom name="table" type="box" pos="0 0 -0.05" size="0.4 0.4 0.05"/>
    <body name="gripper0_base" pos="0 0 0.3">
      <joint name="lift" type="slide" axis="0 0 1" range="-0.2 0.2"/>
      <geom size="0.02"/><site name="gripper0_grip_site"/>
      <body name="gripper0_finger"><joint name="gripper0_finger_joint1" type="slide" axis="1 0 0"
        range="0 0.04"/><geom size="0.005"/></body>
    </body>)";
  auto model = [](const std::string& body) {
    return R"(<mujoco model="wipe"><visual><global offwidth="64" offheight="64"/></visual>
      <worldbody>)" +
           body + "</worldbody></mujoco>";
  };
  TempDir dir;
  const size_t T = 6;
  // [time, qpos, qvel]: the lift and finger slides, and a free joint's 7 + 6 when there is one.
  auto write_demo = [&](const fs::path& path, const std::string& xml, size_t width) {
    fs::create_directories(path.parent_path());
    H5Writer w(path);
    w.StrAttr("data", "env", "Wipe");
    w.StrAttr("data", "repository_version", "1.4.0");
    w.StrAttr("data/demo_1", "model_file", xml);
    std::vector<double> states(T * width, 0.0);
    for (size_t t = 0; t < T; ++t) {
      states[t * width] = 0.05 * static_cast<double>(t);
      states[t * width + 1] = -0.02 * static_cast<double>(t);  // the gripper moves down
    }
    w.F64("data/demo_1/states", {T, width}, states);
    w.F64("data/demo_1/actions", {T, 7}, std::vector<double>(T * 7, 0.0));
  };
  // A workspace whose one source, named s and listing no entities, is the folder `folder`.
  auto write_config = [](const fs::path& ws, const std::string& folder) {
    WriteText(ws / "giftprep.yaml",
              "version: 1\nsources:\n  - {name: s, kind: sim_hdf5, path: " + folder +
                  "}\nreplay: {cameras: [agentview], width: 64, height: 64}\n");
  };
  write_demo(dir.path() / "wipe" / "demo.hdf5", model(robot), 1 + 2 + 2);
  write_config(dir.path(), "wipe");
  CommandResult r = Giftprep(dir.path(), {"make", "report"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const fs::path out = dir.path() / "out";
  const json episode = ReadJson(out / "replay/s/wipe/demo_1/episode.json");
  EXPECT_TRUE(episode["entities_from"].get<std::string>().starts_with("none:")) << episode.dump();
  const json aff = ReadJson(out / "affordance/s/wipe/demo_1/affordance.json");
  EXPECT_EQ(aff["anchor"]["entity"], "");
  EXPECT_TRUE(aff["anchor"]["from"].get<std::string>().starts_with("world:")) << aff.dump();
  auto file = SafetensorsFile::Open(out / "affordance/s/wipe/demo_1/affordance.safetensors");
  ASSERT_TRUE(file.ok());
  const auto valid = Tensor<uint8_t>(*file, "valid");
  const size_t K = aff["slots"];
  ASSERT_EQ(valid.size(), T * K);
  for (size_t t = 0; t < T; ++t) {
    EXPECT_EQ(valid[t * K], 0) << "frame " << t << ": slot 0 (the anchor's) is padding";
    EXPECT_EQ(valid[t * K + 1], 1) << "frame " << t << ": slot 1 is the end effector";
  }
  // The end effector's position in the world frame: it starts 0.3 m up and moves down.
  const auto tokens = Tensor<float>(*file, "tokens");
  EXPECT_NEAR(tokens[(0 * K + 1) * 20 + 3], 0.3f, 1e-5);
  EXPECT_NEAR(tokens[((T - 1) * K + 1) * 20 + 3], 0.3f - 0.02f * (T - 1), 1e-5);
  const json report = ReadJson(out / "report/report.json");
  EXPECT_TRUE(report["summary"]["passed"]) << report.dump(1);
  for (const json& c : report["checks"]) {
    if (c["name"] == "anchor_missing" || c["name"] == "goal_mask_empty") {
      EXPECT_EQ(c["status"], "not_applicable") << c.dump();
    }
  }

  // With a free body in the scene, entities must be listed: the error names the candidates.
  const std::string cube =
      R"(<body name="cube_main" pos="0 0 0.02"><freejoint/><geom type="box" size="0.02 0.02 0.02"/></body>)";
  TempDir lift;
  write_demo(lift.path() / "lift" / "demo.hdf5", model(robot + cube), 1 + 9 + 8);
  write_config(lift.path(), "lift");
  CommandResult bad = Giftprep(lift.path(), {"make", "replay"});
  EXPECT_EQ(bad.exit_code, 2) << bad.out << bad.err;
  EXPECT_NE((bad.out + bad.err)
                .find("list its entities in sources.s.entities (the model's free "
                      "bodies: cube)"),
            std::string::npos)
      << bad.out << bad.err;
}

}  // namespace
}  // namespace giftprep::testing

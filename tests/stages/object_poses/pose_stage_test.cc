// object_poses stage through the CLI on generated RGB-D episodes: recordings get
// estimated poses with per-frame quality, affordance anchors them by grasp proximity; a mesh that
// fails to load and an object hidden in most frames are named / flagged; on simulation episodes
// `mode: estimate` reports the estimator's error against the privileged poses.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "samples/rgbd/indexed_png.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json ReadJson(const fs::path& p) { return json::parse(ReadText(p)); }

CommandResult Giftprep(const fs::path& ws, std::vector<std::string> args) {
  args.insert(args.begin(), {BinaryPath("giftprep").string(), "-w", ws.string()});
  return RunCommand(args);
}

// Fewer hypotheses and points than the defaults keep the test quick on two cores.
const std::string kFast =
    "object_poses: {hypotheses: 16, cleanup: {max_points: 1500}}\naffordance: {slots: 5}\n";

TEST(ObjectPosesStage, RecordingsGetPosesQualityAndAnAnchor) {
  TempDir dir;
  const fs::path ws = dir.path() / "ws";
  CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), ws.string(), "--tasks",
                                  "pick_place", "--demos", "2"});
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  // demo_1: the red cube is hidden from the masks in most frames (a tracker that lost it).
  const fs::path demo1 = ws / "rgbd/pick_place/demo_1";
  const int T1 = ReadJson(demo1 / "episode.json")["num_frames"];
  for (int t = 5; t < T1; ++t) {
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.png", t);
    const fs::path p = demo1 / "masks" / name;
    auto m = samples::DecodeIndexedPng(ReadText(p), p.string());
    ASSERT_TRUE(m.ok());
    for (uint8_t& v : m->indices) v = v == 1 ? 0 : v;  // id 1 = red_cube_1
    WriteText(p, *samples::EncodeIndexedPng(*m));
  }
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd}\n" + kFast);
  CommandResult r = Giftprep(ws, {"make", "affordance"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  // The hidden cube: a warning, flagged frames, and still finite (smoothed) poses.
  EXPECT_NE(r.err.find("object_poses: red_cube_1 has no usable measurement in"), std::string::npos)
      << r.err;
  const fs::path out = ws / "out/object_poses/real/pick_place";
  const json hidden = ReadJson(out / "demo_1/poses.json");
  EXPECT_EQ(hidden["entities"][0]["name"], "red_cube_1");
  EXPECT_GE(hidden["entities"][0]["flags"].value("interpolated", 0), T1 - 5 - 1);
  auto poses = SafetensorsFile::Open(out / "demo_1/poses.safetensors");
  ASSERT_TRUE(poses.ok());
  auto flag = poses->Read<uint8_t>("flag");
  auto wfe = poses->Read<double>("world_from_entity");
  const size_t E = 4;
  for (int t = 6; t < T1; ++t)
    EXPECT_EQ((*flag)[static_cast<size_t>(t) * E], 4) << t;  // interpolated
  for (double v : *wfe) ASSERT_TRUE(std::isfinite(v));
  // demo_0: every object measured, quality recorded; the anchor comes from grasp proximity.
  const json good = ReadJson(out / "demo_0/poses.json");
  for (const json& e : good["entities"]) {
    EXPECT_EQ(e["method"], "model_based") << e.dump();
    EXPECT_GT(e["observed_frames"].get<int>(), 0) << e.dump();
  }
  auto quality = SafetensorsFile::Open(out / "demo_0/poses.safetensors");
  auto inliers = quality->Read<float>("inlier_ratio");
  auto visible = quality->Read<int32_t>("visible_points");
  EXPECT_GT((*inliers)[0], 0.5f);
  EXPECT_GT((*visible)[0], 30);
  const json aff = ReadJson(ws / "out/affordance/real/pick_place/demo_0/affordance.json");
  EXPECT_EQ(aff["anchor"]["entity"], "red_cube_1");
  EXPECT_EQ(aff["anchor"]["from"], "grasp_proximity");

  // A forced rebuild gives byte-identical poses (timings go to the run log, not poses.json), so
  // nothing downstream is rebuilt.
  const std::string poses_json = ReadText(out / "demo_0/poses.json");
  const std::string poses_tensors = ReadText(out / "demo_0/poses.safetensors");
  EXPECT_EQ(poses_json.find("_ms"), std::string::npos) << poses_json;
  CommandResult again =
      Giftprep(ws, {"make", "affordance", "-e", "real/pick_place/demo_0", "--force=object_poses"});
  ASSERT_EQ(again.exit_code, 0) << again.out << again.err;
  EXPECT_EQ(ReadText(out / "demo_0/poses.json"), poses_json);
  EXPECT_EQ(ReadText(out / "demo_0/poses.safetensors"), poses_tensors);
  EXPECT_NE(again.out.find("make: 1 built"), std::string::npos) << again.out;
  std::vector<fs::path> logs;
  for (const auto& e : fs::directory_iterator(ws / ".giftprep/runs")) logs.push_back(e.path());
  std::sort(logs.begin(), logs.end());
  ASSERT_FALSE(logs.empty());
  const std::string log = ReadText(logs.back());
  const size_t metrics = log.find("\"metrics\":{\"timing_ms\":{");
  ASSERT_NE(metrics, std::string::npos) << log;
  EXPECT_NE(log.find("\"cleanup\":", metrics), std::string::npos) << log;
  EXPECT_NE(log.find("\"total_ms\":", metrics), std::string::npos) << log;

  // A mesh that fails to load fails that episode, naming the file.
  WriteText(ws / "rgbd/pick_place/demo_0/meshes/basket_1.obj", "this is not a mesh\n");
  CommandResult bad = Giftprep(ws, {"make", "-k", "affordance"});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE((bad.out + bad.err).find("basket_1.obj"), std::string::npos) << bad.out << bad.err;
  EXPECT_NE((bad.out + bad.err).find("FAILED object_poses real/pick_place/demo_0"),
            std::string::npos)
      << bad.out << bad.err;
}

// A drawer: the gripper closes on the handle, ~0.3 m from the cabinet's origin. Grasp proximity
// measures to the estimated surface, so the cabinet is found as the anchor; a role hint wins.
TEST(ObjectPosesStage, GraspProximityMeasuresToTheSurface) {
  TempDir dir;
  const fs::path ws = dir.path() / "ws";
  CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), ws.string(), "--tasks",
                                  "open_drawer", "--demos", "1"});
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd}\n"
            "object_poses: {cleanup: {max_points: 1500}}\n");  // the cabinet needs all hypotheses
  CommandResult r = Giftprep(ws, {"make", "affordance"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const json aff = ReadJson(ws / "out/affordance/real/open_drawer/demo_0/affordance.json");
  EXPECT_EQ(aff["anchor"]["entity"], "wooden_cabinet_1");
  EXPECT_EQ(aff["anchor"]["from"], "grasp_proximity");
  const int frame = aff["anchor"]["frame"];
  ASSERT_GE(frame, 0);
  auto poses =
      SafetensorsFile::Open(ws / "out/object_poses/real/open_drawer/demo_0/poses.safetensors");
  ASSERT_TRUE(poses.ok());
  auto surface = poses->Read<float>("ee_surface_distance_m");
  auto wfe = poses->Read<double>("world_from_entity");
  ASSERT_TRUE(surface.ok() && wfe.ok());
  auto frames = SafetensorsFile::Open(ws / "out/ingest/real/open_drawer/demo_0/frames.safetensors");
  ASSERT_TRUE(frames.ok());
  auto wee = frames->Read<double>("world_from_ee");
  ASSERT_TRUE(wee.ok());
  const size_t E = (*wfe).size() / 7 / ((*wee).size() / 7);  // one end effector
  const size_t f = static_cast<size_t>(frame);
  // The cabinet is entity 0; at the anchor frame the gripper is at its surface, far from its
  // origin.
  EXPECT_LT((*surface)[f * E], 0.02);
  double origin = 0;
  for (int i = 0; i < 3; ++i) origin += std::pow((*wfe)[f * E * 7 + i] - (*wee)[f * 7 + i], 2);
  EXPECT_GT(std::sqrt(origin), 0.1);
  // The report does not judge a fixture's grasp by its origin; the gripper's f matches its state.
  CommandResult rep = Giftprep(ws, {"report"});
  ASSERT_EQ(rep.exit_code, 0) << rep.out << rep.err;
  const json report = ReadJson(ws / "out/report/report.json");
  int seen = 0;
  for (const json& c : report["checks"]) {
    if (c["name"] == "grasp_distance") {
      ++seen;
      EXPECT_EQ(c["not_applicable"], 1) << c.dump();
      EXPECT_NE(c["not_applicable_reasons"].dump().find("wooden_cabinet_1 is a fixture"),
                std::string::npos)
          << c.dump();
    }
    if (c["name"] == "closure_consistency") {
      ++seen;
      EXPECT_EQ(c["status"], "pass") << c.dump();
    }
  }
  EXPECT_EQ(seen, 2);

  // A role hint names the anchor outright; its frame is its first grasp, if any.
  const fs::path doc_path = ws / "rgbd/open_drawer/demo_0/episode.json";
  const json original = ReadJson(doc_path);
  ASSERT_GE(original["objects"].size(), 2u);
  for (const int hinted_object : {0, 1}) {  // the cabinet (grasped), the cube (never touched)
    json doc = original;
    doc["objects"][hinted_object]["role_hints"].push_back("anchor");
    WriteText(doc_path, doc.dump(1));
    CommandResult again = Giftprep(ws, {"make", "affordance"});
    ASSERT_EQ(again.exit_code, 0) << again.out << again.err;
    const json hinted = ReadJson(ws / "out/affordance/real/open_drawer/demo_0/affordance.json");
    EXPECT_EQ(hinted["anchor"]["entity"], doc["objects"][hinted_object]["name"]);
    EXPECT_EQ(hinted["anchor"]["from"], "role_hint");
    EXPECT_EQ(hinted["anchor"]["frame"], hinted_object == 0 ? frame : -1);
  }

  // Closure thresholds the wrong way round are refused when the config is read, naming the line
  // and both fields.
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd}\n"
            "object_poses: {cleanup: {max_points: 1500}}\n"
            "affordance: {closure: {travel_open_below: 0.7}}\n");
  CommandResult bad = Giftprep(ws, {"make", "affordance"});
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("giftprep.yaml:5: affordance.closure.travel_open_below: 0.7 must be <= "
                         "affordance.closure.travel_close_above (0.6)"),
            std::string::npos)
      << bad.out << bad.err;
  // A four-component up direction is refused when the config is read, naming line and field.
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd}\n"
            "object_poses:\n  init: {up_world: [0, 0, 1, 0]}\n");
  CommandResult up = Giftprep(ws, {"make", "affordance"});
  EXPECT_EQ(up.exit_code, 2);
  EXPECT_NE(up.err.find("giftprep.yaml:5: object_poses.init.up_world: takes at most 3 entries, "
                        "has 4"),
            std::string::npos)
      << up.err;
}

TEST(ObjectPosesStage, SimulationEstimateReportsItsErrorAgainstPrivilegedPoses) {
  TempDir dir;
  const fs::path ws = dir.path() / "ws";
  CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), ws.string(), "--tasks",
                                  "pick_place", "--demos", "1", "--no-rgbd"});
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: libero, kind: sim_hdf5, path: libero}\n"
            "replay: {cameras: [agentview]}\n"
            "object_poses: {mode: estimate, hypotheses: 16, cleanup: {max_points: 1500}}\n");
  CommandResult r = Giftprep(ws, {"make", "object_poses", "affordance"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const json doc = ReadJson(ws / "out/object_poses/libero/pick_place/demo_0/poses.json");
  bool reported = false;
  for (const json& e : doc["entities"]) {
    if (!e.contains("error_vs_privileged")) continue;
    reported = true;
    // Sim entities carry no mesh: model-free, measured as centroid tracking.
    EXPECT_EQ(e["method"], "model_free");
    const double median = e["error_vs_privileged"]["centroid_tracking_m"]["median"];
    std::cout << e["name"] << " centroid tracking median " << median * 1000 << " mm\n";
    EXPECT_LT(median, 0.01) << e.dump();
  }
  EXPECT_TRUE(reported);
  // Affordance keeps the privileged poses: its output does not depend on the estimate.
  CommandResult st = Giftprep(ws, {"status"});
  EXPECT_EQ(st.exit_code, 0);
}

}  // namespace
}  // namespace giftprep::testing

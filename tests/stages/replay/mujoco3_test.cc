// Replay under MuJoCo 3 on the real robosuite Lift demo, through the shipped CLI (that the
// replay of the file itself equals MuJoCo 2.2.2's is asserted by replay_stage_test's Lift test):
//   - a MuJoCo-3-style copy of its XML (no autolimits, a camera given by focalpixel / sensorsize /
//     resolution) replays to the same poses and instance ids;
//   - the robosuite 1.0 layout (model XML in models/ beside the HDF5) with Python-list attribute
//     values replays, warning about the conversion;
//   - EGL and OSMesa give identical instance ids and depth within 1e-6 m;
//   - the K of a MuJoCo 3 intrinsics camera matches what MuJoCo renders.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "stages/replay/hdf5_source.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/render.h"
#include "tests/stages/replay/lift_reference.h"
#include "tests/support/h5_writer.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using lift_reference::Tensor;
using nlohmann::json;
using replay::Matrix;

fs::path SourceDir() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return fs::path(src ? src : ".");
}
fs::path LiftDir() {
  return (SourceDir() / ".." / "shared" / "datasets" / "robosuite-lift").lexically_normal();
}

CommandResult Giftprep(const fs::path& ws, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {BinaryPath("giftprep").string(), "-w", ws.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  return RunCommand(argv);
}

std::string Config(const fs::path& hdf5, const std::string& cameras, const std::string& backend) {
  return "version: 1\n"
         "sources:\n"
         "  - name: lift\n"
         "    kind: sim_hdf5\n"
         "    path: " +
         hdf5.string() +
         "\n"
         "    asset_roots: [" +
         (LiftDir() / "assets").string() +
         "]\n"
         "    missing_assets: drop_geoms\n"
         "    entities: [cube]\n"
         "replay:\n"
         "  cameras: [" +
         cameras +
         "]\n"
         "  render: {backend: " +
         backend + "}\n";
}

struct Episode {
  json doc;
  std::optional<SafetensorsFile> frames, views;
};

Episode ReadEpisode(const fs::path& ws, const std::string& source_stem, const std::string& demo) {
  const fs::path ep = ws / "out" / "replay" / "lift" / source_stem / demo;
  Episode e;
  e.doc = json::parse(ReadText(ep / "episode.json"));
  auto frames = SafetensorsFile::Open(ep / "frames.safetensors");
  auto views = SafetensorsFile::Open(ep / "views.safetensors");
  EXPECT_TRUE(frames.ok() && views.ok()) << ep;
  if (frames.ok()) e.frames.emplace(std::move(*frames));
  if (views.ok()) e.views.emplace(std::move(*views));
  return e;
}

void ExpectSameAsMujoco222(const Episode& e, const std::string& demo,
                           const std::vector<std::string>& cameras) {
  ASSERT_TRUE(e.frames && e.views);
  lift_reference::ExpectSameAsMujoco222(*e.frames, *e.views, demo, cameras);
}

// Copies demo `demo` of the Lift file into `out`, with `model_xml` as its model_file (or the
// name of a models/ file, robosuite 1.0 style) and `repository_version`.
void WriteLiftCopy(const fs::path& out, const std::string& demo, const std::string& model_file,
                   const std::string& repository_version) {
  const std::string lift = (LiftDir() / "demo.hdf5").string();
  auto states = replay::ReadDemoStates(lift, demo);
  auto actions = replay::ReadDemoActions(lift, demo);
  ASSERT_TRUE(states.ok() && actions.ok());
  H5Writer w(out);
  const std::string g = "/data/" + demo;
  w.F64(g + "/states", {states->rows, states->cols}, states->data);
  w.F64(g + "/actions", {actions->rows, actions->cols}, actions->data);
  w.StrAttr(g, "model_file", model_file);
  w.StrAttr("/data", "env", "Lift");
  w.StrAttr("/data", "repository_version", repository_version);
}

std::string LiftModelXml(const std::string& demo) {
  auto xml = replay::ReadModelXml((LiftDir() / "demo.hdf5").string(), demo);
  EXPECT_TRUE(xml.ok()) << xml.status().message();
  return xml.ok() ? *xml : "";
}

void ReplaceOnce(std::string* s, const std::string& from, const std::string& to) {
  const size_t at = s->find(from);
  ASSERT_NE(at, std::string::npos) << from;
  s->replace(at, from.size(), to);
}

// ---- the real file --------------------------------------------------------------------------

TEST(LiftUnderMujoco3, AMujocoThreeStyleCopyReplaysToTheSamePosesAndInstanceIds) {
  TempDir ws;
  std::string xml = LiftModelXml("demo_3");
  // MuJoCo 3 defaults autolimits to true: the copy leaves it out, as MuJoCo 3 writes it.
  ReplaceOnce(&xml, " autolimits=\"true\"", "");
  // agentview (fovy 45 at 128 x 128) given by intrinsics: f = 64 / tan(22.5 deg) pixels.
  const double focal_px = 64.0 / std::tan(22.5 * M_PI / 180.0);
  ReplaceOnce(&xml, "<camera name=\"agentview\" ",
              "<camera name=\"agentview\" focalpixel=\"" + std::to_string(focal_px) + " " +
                  std::to_string(focal_px) +
                  "\" sensorsize=\"0.00512 0.00512\" resolution=\"128 128\" ");
  const fs::path copy = ws.path() / "lift-mujoco3.hdf5";
  WriteLiftCopy(copy, "demo_3", xml, "1.5.1");
  WriteText(ws.path() / "giftprep.yaml", Config(copy, "agentview", "osmesa"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const Episode e = ReadEpisode(ws.path(), "lift-mujoco3", "demo_3");
  EXPECT_TRUE(e.doc["model"]["warnings"].size() == 1u)
      << e.doc["model"]["warnings"].dump() << ": only the dropped meshes are warned";
  ExpectSameAsMujoco222(e, "demo_3", {"agentview"});
  EXPECT_EQ(e.doc["simulator"]["mujoco_recorded"], "3");
}

TEST(LiftUnderMujoco3, TheRobosuite10LayoutWithListValuedAttributesReplays) {
  TempDir ws;
  // robosuite 1.0 stored the model in models/ beside the HDF5 and wrote Python lists as
  // attribute values (its Wipe model: pos="[0, 0, 0.005]" on ~100 sites). Every site position
  // of the Lift model is written that way here.
  std::string xml = LiftModelXml("demo_3");
  const std::regex site_pos("(<site [^>]*pos=\")([-0-9.e]+) ([-0-9.e]+) ([-0-9.e]+)\"");
  const std::string listed = std::regex_replace(xml, site_pos, "$1[$2, $3, $4]\"");
  const size_t converted = static_cast<size_t>(std::count(listed.begin(), listed.end(), '[')) -
                           static_cast<size_t>(std::count(xml.begin(), xml.end(), '['));
  ASSERT_GE(converted, 5u);
  fs::create_directories(ws.path() / "data" / "models");
  WriteText(ws.path() / "data" / "models" / "model_3.xml", listed);
  WriteLiftCopy(ws.path() / "data" / "lift-rs10.hdf5", "demo_3", "model_3.xml", "1.0.0");
  WriteText(ws.path() / "giftprep.yaml",
            Config(ws.path() / "data" / "lift-rs10.hdf5", "agentview", "osmesa"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.err.find("list-valued site pos"), std::string::npos) << r.err;
  const Episode e = ReadEpisode(ws.path(), "lift-rs10", "demo_3");
  EXPECT_EQ(e.doc["source"]["layout"], "robosuite_legacy");
  const std::string warnings = e.doc["model"]["warnings"].dump();
  EXPECT_NE(warnings.find("converted " + std::to_string(converted) + " list-valued site pos"),
            std::string::npos)
      << warnings;
  ExpectSameAsMujoco222(e, "demo_3", {"agentview"});
  EXPECT_EQ(e.doc["simulator"]["mujoco_recorded"], "2");
}

TEST(LiftUnderMujoco3, AModelErrorNamesTheModelsFileAndItsOwnLine) {
  TempDir ws;
  std::string xml = LiftModelXml("demo_3");
  // A misspelt attribute on the cube's geom: the error must give this line of model_3.xml,
  // though MuJoCo compiles a rebased copy laid out differently.
  const size_t at = xml.find("<geom name=\"cube_g0\"");
  ASSERT_NE(at, std::string::npos);
  xml.insert(at + 5, " frobnicate=\"1\"");
  const long line = 1 + std::count(xml.begin(), xml.begin() + static_cast<long>(at), '\n');
  fs::create_directories(ws.path() / "data" / "models");
  WriteText(ws.path() / "data" / "models" / "model_3.xml", xml);
  WriteLiftCopy(ws.path() / "data" / "bad.hdf5", "demo_3", "model_3.xml", "1.0.0");
  WriteText(ws.path() / "giftprep.yaml",
            Config(ws.path() / "data" / "bad.hdf5", "agentview", "osmesa"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay"});
  EXPECT_NE(r.exit_code, 0);
  const std::string all = r.out + r.err;
  EXPECT_NE(all.find((ws.path() / "data" / "models" / "model_3.xml").string()), std::string::npos)
      << all;
  EXPECT_NE(all.find("frobnicate"), std::string::npos) << all;
  EXPECT_NE(all.find("line " + std::to_string(line)), std::string::npos)
      << "line " << line << ": " << all;
  EXPECT_EQ(all.find("rebased copy"), std::string::npos) << all;
  EXPECT_FALSE(fs::exists(ws.path() / "out" / "replay" / "lift" / "bad" / "demo_3"));
}

// ---- camera intrinsics -----------------------------------------------------------------------

// A MuJoCo 3 camera given by focalpixel / principalpixel / sensorsize / resolution: the K the
// artifact records projects a sphere's centre onto the centroid of its rendered pixels, for a
// principal point shifted in x and in y, and for an image of another aspect than the sensor's.
TEST(CameraIntrinsics, KOfAnIntrinsicsCameraMatchesWhatMujocoRenders) {
  const std::string xml =
      "<mujoco>\n"
      "  <visual><global offwidth=\"160\" offheight=\"120\"/></visual>\n"
      "  <worldbody>\n"
      "    <camera name=\"c\" pos=\"0 0 1\" focalpixel=\"300 280\" principalpixel=\"20 -12\"\n"
      "            sensorsize=\"0.0064 0.0048\" resolution=\"640 480\"/>\n"
      "    <geom name=\"ball\" type=\"sphere\" size=\"0.06\" pos=\"0.3 0.2 0\"/>\n"
      "  </worldbody>\n"
      "</mujoco>\n";
  replay::ModelLoadOptions options;
  options.asset_roots = {fs::temp_directory_path().string()};
  auto model = replay::LoadModel(xml, options, "intrinsics.xml");
  ASSERT_TRUE(model.ok()) << model.status().message();
  mjModel* m = model->mutable_model();
  mjData* d = mj_makeData(m);
  mj_forward(m, d);
  auto renderer = replay::Renderer::Create(m);
  ASSERT_TRUE(renderer.ok()) << renderer.status().message();
  auto view = (*renderer)->Render(m, d, {"c", false, false, true});
  ASSERT_TRUE(view.ok()) << view.status().message();
  auto cam = replay::GetCameraModel(m, d, "c");
  ASSERT_TRUE(cam.ok());
  const double ball[3] = {0.3, 0.2, 0};
  double u = 0, v = 0;
  ASSERT_TRUE(cam->Project(ball, &u, &v));
  double su = 0, sv = 0;
  size_t n = 0;
  for (int y = 0; y < view->height; ++y) {
    for (int x = 0; x < view->width; ++x) {
      if (view->geom_id[static_cast<size_t>(y * view->width + x)] < 0) continue;
      su += x + 0.5;  // pixel centres at half-integers
      sv += y + 0.5;
      ++n;
    }
  }
  mj_deleteData(d);
  ASSERT_GT(n, 20u);
  // focalpixel is given at 640 x 480 and rendered at 160 x 120: K scales by 1/4.
  EXPECT_NEAR(cam->fx, 300.0 / 4, 1e-3);
  EXPECT_NEAR(cam->fy, 280.0 / 4, 1e-3);
  EXPECT_NEAR(su / n, u, 0.35) << "cx " << cam->cx;
  EXPECT_NEAR(sv / n, v, 0.35) << "cy " << cam->cy;
}

// ---- the render backends ----------------------------------------------------------------------

TEST(RenderBackends, EglAndOsmesaGiveIdenticalInstanceIdsAndDepthWithinAMicrometre) {
  std::vector<Episode> runs;
  std::vector<std::unique_ptr<TempDir>> dirs;
  for (const std::string backend : {"egl", "osmesa"}) {
    dirs.push_back(std::make_unique<TempDir>());
    const fs::path ws = dirs.back()->path();
    WriteText(ws / "giftprep.yaml", Config(LiftDir() / "demo.hdf5", "agentview", backend));
    CommandResult r = Giftprep(ws, {"make", "replay", "-e", "lift/robosuite-lift/demo_3"});
    ASSERT_EQ(r.exit_code, 0) << backend << ": " << r.out << r.err;
    runs.push_back(ReadEpisode(ws, "robosuite-lift", "demo_3"));
    EXPECT_EQ(runs.back().doc["simulator"]["renderer"]["backend"], backend);
  }
  EXPECT_EQ(runs[0].doc["simulator"]["renderer"]["platform"], "surfaceless");
  const auto ids_egl = Tensor<uint16_t>(*runs[0].views, "agentview/instance");
  const auto ids_osmesa = Tensor<uint16_t>(*runs[1].views, "agentview/instance");
  ASSERT_FALSE(ids_egl.empty());
  EXPECT_EQ(ids_egl, ids_osmesa);
  const auto depth_egl = Tensor<float>(*runs[0].views, "agentview/depth");
  const auto depth_osmesa = Tensor<float>(*runs[1].views, "agentview/depth");
  ASSERT_EQ(depth_egl.size(), depth_osmesa.size());
  float worst = 0;
  for (size_t i = 0; i < depth_egl.size(); ++i) {
    worst = std::max(worst, std::abs(depth_egl[i] - depth_osmesa[i]));
  }
  EXPECT_LE(worst, 1e-6f) << "metres";
}

TEST(RenderBackends, AnUnknownBackendIsRefusedBeforeAnyWork) {
  TempDir ws;
  WriteText(ws.path() / "giftprep.yaml", Config(LiftDir() / "demo.hdf5", "agentview", "vulkan"));
  CommandResult r = Giftprep(ws.path(), {"make", "replay"});
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE((r.out + r.err).find("replay.render.backend"), std::string::npos) << r.out << r.err;
  EXPECT_FALSE(fs::exists(ws.path() / "out" / "replay"));
}

}  // namespace
}  // namespace giftprep::testing

// ingest on the generated RGB-D episode folders, through the CLI: the artifact
// holds exactly the folder's images, depth (× depth_scale, holes NaN), masks (remapped to instance
// ids), camera and robot state; goal masks build on it; the four mask formats read the same;
// editing one mask file makes exactly that episode stale; bad folders fail alone, named.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "samples/rgbd/indexed_png.h"
#include "stages/ingest/masks.h"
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

std::string Frame(int t, const char* ext) {
  char b[32];
  std::snprintf(b, sizeof(b), "%06d%s", t, ext);
  return b;
}

std::vector<uint8_t> MaskIndices(const fs::path& p) {
  auto decoded = samples::DecodeIndexedPng(ReadText(p), p.string());
  EXPECT_TRUE(decoded.ok()) << decoded.status().message();
  return decoded.ok() ? decoded->indices : std::vector<uint8_t>{};
}

// pycocotools rleToString, written from its definition, to produce test inputs.
std::string EncodeCocoRle(const std::vector<uint32_t>& counts) {
  std::string s;
  for (size_t i = 0; i < counts.size(); ++i) {
    long long x = counts[i];
    if (i > 2) x -= counts[i - 2];
    bool more = true;
    while (more) {
      long long c = x & 0x1f;
      x >>= 5;
      more = (c & 0x10) ? x != -1 : x != 0;
      if (more) c |= 0x20;
      s.push_back(static_cast<char>(c + 48));
    }
  }
  return s;
}

std::vector<uint32_t> ColumnMajorRuns(const std::vector<uint8_t>& mask, int w, int h) {
  std::vector<uint32_t> runs;
  uint8_t current = 0;
  uint32_t run = 0;
  for (int x = 0; x < w; ++x) {
    for (int y = 0; y < h; ++y) {
      const uint8_t v = mask[static_cast<size_t>(y) * w + x] ? 1 : 0;
      if (v != current) {
        runs.push_back(run);
        run = 0;
        current = v;
      }
      ++run;
    }
  }
  runs.push_back(run);
  return runs;
}

class Ingest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new TempDir();
    CommandResult gen =
        RunCommand({BinaryPath("giftprep-samples").string(), (world_->path() / "world").string(),
                    "--tasks", "pick_place,bimanual_insert", "--demos", "2"});
    ASSERT_EQ(gen.exit_code, 0) << gen.err;
  }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  static fs::path Rgbd() { return world_->path() / "world" / "rgbd"; }
  // A workspace whose `rgbd` folder is a copy of the generated one (tests edit it).
  fs::path Workspace(const std::string& extra_source = "") {
    const fs::path ws = dir_.path() / "ws";
    fs::create_directories(ws);
    fs::copy(Rgbd(), ws / "rgbd", fs::copy_options::recursive);
    WriteText(ws / "giftprep.yaml",
              "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd" +
                  extra_source + "}\n");
    return ws;
  }
  static TempDir* world_;
  TempDir dir_;
};
TempDir* Ingest::world_ = nullptr;

TEST_F(Ingest, ArtifactHoldsTheFolderAndGoalMasksBuildOnIt) {
  const fs::path ws = Workspace();
  CommandResult r = Giftprep(ws, {"make", "ingest", "goal_masks"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  int checked = 0;
  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    for (const std::string demo : {"demo_0", "demo_1"}) {
      const std::string id = "real/" + task + "/" + demo;
      SCOPED_TRACE(id);
      const fs::path folder = ws / "rgbd" / task / demo;
      const fs::path art = ws / "out" / "ingest" / id;
      const json src = ReadJson(folder / "episode.json");
      const json camera = ReadJson(folder / "camera.json");
      const json doc = ReadJson(art / "episode.json");
      const int T = src["num_frames"], W = camera["width"], H = camera["height"];
      EXPECT_EQ(doc["filters"]["kept_frames"], T);
      EXPECT_EQ(doc["poses_from"], "object_poses");
      EXPECT_EQ(doc["instruction"], src["instruction"]);
      EXPECT_EQ(doc["source"]["path"], "rgbd/" + task + "/" + demo + "/episode.json");
      // Entities in episode.json order, instance id = index + 1, relevant from the role hints.
      std::map<int, int> instance_of_mask;
      for (size_t i = 0; i < src["objects"].size(); ++i) {
        const json& o = src["objects"][i];
        const json& e = doc["entities"][i];
        EXPECT_EQ(e["name"], o["name"]);
        EXPECT_EQ(e["instance_id"], i + 1);
        bool relevant = false;
        for (const json& h : o["role_hints"]) relevant |= h == "instruction_relevant";
        EXPECT_EQ(e["relevant"], relevant) << e.dump();
        EXPECT_EQ(e["mesh"],
                  "rgbd/" + task + "/" + demo + "/" + o["mesh"]["path"].get<std::string>());
        instance_of_mask[o["id"]] = static_cast<int>(i + 1);
      }
      const double scale = src["depth"]["depth_scale"];
      auto views = SafetensorsFile::Open(art / "views.safetensors");
      ASSERT_TRUE(views.ok()) << views.status().message();
      const std::string cam = camera["name"];
      auto rgb = views->Read<uint8_t>(cam + "/rgb", {T, H, W, 3});
      auto depth = views->Read<float>(cam + "/depth", {T, H, W});
      auto instance = views->Read<uint16_t>(cam + "/instance", {T, H, W});
      ASSERT_TRUE(rgb.ok() && depth.ok() && instance.ok());
      const size_t P = static_cast<size_t>(H) * W;
      for (int t = 0; t < T; t += 9) {
        const cv::Mat bgr =
            cv::imread((folder / "rgb" / Frame(t, ".png")).string(), cv::IMREAD_COLOR);
        const cv::Mat d =
            cv::imread((folder / "depth" / Frame(t, ".png")).string(), cv::IMREAD_UNCHANGED);
        const auto mask = MaskIndices(folder / "masks" / Frame(t, ".png"));
        for (size_t p = 0; p < P; p += 7) {
          const int y = static_cast<int>(p / W), x = static_cast<int>(p % W);
          const size_t i = static_cast<size_t>(t) * P + p;
          ASSERT_EQ((*rgb)[i * 3], bgr.at<cv::Vec3b>(y, x)[2]);
          ASSERT_EQ((*rgb)[i * 3 + 2], bgr.at<cv::Vec3b>(y, x)[0]);
          const uint16_t v = d.at<uint16_t>(y, x);
          if (v == 0) {
            ASSERT_TRUE(std::isnan((*depth)[i]));
          } else {
            ASSERT_FLOAT_EQ((*depth)[i], static_cast<float>(v * scale));
          }
          ASSERT_EQ((*instance)[i], mask[p] ? instance_of_mask.at(mask[p]) : 0);
        }
      }
      // Camera and robot state.
      auto frames = SafetensorsFile::Open(art / "frames.safetensors");
      auto K = frames->Read<double>("intrinsics", {1, 3, 3});
      EXPECT_DOUBLE_EQ((*K)[0], camera["intrinsics"]["fx"].get<double>());
      EXPECT_DOUBLE_EQ((*K)[5], camera["intrinsics"]["cy"].get<double>());
      auto cfw = frames->Read<double>("cam_from_world", {T, 1, 3, 4});
      const json& wfc = camera["extrinsics"]["world_from_cam"];
      // cam_from_world · world_from_cam's translation = 0.
      for (int r = 0; r < 3; ++r) {
        double v = (*cfw)[r * 4 + 3];
        for (int c = 0; c < 3; ++c) v += (*cfw)[r * 4 + c] * wfc["translation_m"][c].get<double>();
        EXPECT_NEAR(v, 0.0, 1e-9);
      }
      std::ifstream robot(folder / "robot.jsonl");
      std::string line;
      std::getline(robot, line);
      const json first = json::parse(line);
      auto wee = frames->Read<double>("world_from_ee");
      auto closure = frames->Read<float>("closure");
      const std::string ee0 = src["end_effectors"][0]["name"];
      for (int k = 0; k < 3; ++k)
        EXPECT_DOUBLE_EQ(
            (*wee)[k],
            first["end_effectors"][ee0]["world_from_ee"]["translation_m"][k].get<double>());
      EXPECT_FLOAT_EQ((*closure)[0], first["end_effectors"][ee0]["gripper_closure"].get<float>());
      auto wfe = frames->Read<double>("world_from_entity");
      EXPECT_TRUE(std::isnan((*wfe)[0]));  // filled by object_poses
      // Goal masks on the recording: the relevant entities' pixels.
      auto goal = SafetensorsFile::Open(ws / "out" / "goal_masks" / id / "goal_masks.safetensors");
      ASSERT_TRUE(goal.ok()) << goal.status().message();
      auto full = goal->Read<uint8_t>(cam + "/full", {T, H, W});
      size_t covered = 0;
      for (size_t i = 0; i < full->size(); ++i) {
        const uint16_t inst = (*instance)[i];
        const bool relevant = inst > 0 && doc["entities"][inst - 1]["relevant"].get<bool>();
        ASSERT_EQ((*full)[i], relevant ? 1 : 0);
        covered += (*full)[i];
      }
      EXPECT_GT(covered, 0u);
      ++checked;
    }
  }
  EXPECT_EQ(checked, 4);
  // A second make changes nothing; editing one mask file makes exactly that episode stale.
  CommandResult again = Giftprep(ws, {"make", "ingest"});
  EXPECT_NE(again.out.find("0 built"), std::string::npos) << again.out;
  const fs::path mask = ws / "rgbd/pick_place/demo_1/masks/000003.png";
  auto m = samples::DecodeIndexedPng(ReadText(mask), mask.string());
  m->indices[0] = 1;
  WriteText(mask, *samples::EncodeIndexedPng(*m));
  CommandResult st = Giftprep(ws, {"status", "--explain"});
  EXPECT_NE(st.out.find("input rgbd/pick_place/demo_1/masks/000003.png changed"), std::string::npos)
      << st.out;
  EXPECT_EQ(st.out.find("stale  ingest real/pick_place/demo_0"), std::string::npos) << st.out;
  EXPECT_EQ(st.out.find("stale  ingest real/bimanual_insert"), std::string::npos) << st.out;
}

TEST_F(Ingest, EveryMaskFormatReadsTheSameIds) {
  const fs::path ws = Workspace();
  const fs::path base = ws / "rgbd/pick_place/demo_0";
  const json src = ReadJson(base / "episode.json");
  const json camera = ReadJson(base / "camera.json");
  const int T = src["num_frames"], W = camera["width"], H = camera["height"];
  for (const std::string format : {"per_object_png", "coco_rle", "npy"}) {
    const fs::path folder = ws / "rgbd/formats" / format;
    fs::create_directories(folder.parent_path());
    fs::copy(base, folder, fs::copy_options::recursive);
    fs::remove_all(folder / "masks");
    fs::create_directories(folder / "masks");
    json coco = {{"frames", json::array()}};
    for (int t = 0; t < T; ++t) {
      const auto ids = MaskIndices(base / "masks" / Frame(t, ".png"));
      if (format == "npy") {
        std::string header = "{'descr': '<u2', 'fortran_order': False, 'shape': (" +
                             std::to_string(H) + ", " + std::to_string(W) + "), }";
        while ((10 + header.size() + 1) % 64 != 0) header += ' ';
        header += '\n';
        std::string bytes = std::string("\x93NUMPY\x01\x00", 8);
        bytes.push_back(static_cast<char>(header.size() & 0xff));
        bytes.push_back(static_cast<char>(header.size() >> 8));
        bytes += header;
        for (uint8_t v : ids) {
          bytes.push_back(static_cast<char>(v));
          bytes.push_back(0);
        }
        WriteText(folder / "masks" / Frame(t, ".npy"), bytes);
        continue;
      }
      json objects = json::array();
      for (const json& o : src["objects"]) {
        std::vector<uint8_t> mine(ids.size());
        size_t n = 0;
        for (size_t p = 0; p < ids.size(); ++p)
          n += mine[p] = ids[p] == o["id"].get<int>() ? 255 : 0;
        if (n == 0) continue;  // not visible: no file / no entry
        if (format == "per_object_png") {
          fs::create_directories(folder / "masks" / o["name"].get<std::string>());
          cv::Mat m(H, W, CV_8UC1, mine.data());
          cv::imwrite((folder / "masks" / o["name"].get<std::string>() / Frame(t, ".png")).string(),
                      m);
        } else {
          const auto runs = ColumnMajorRuns(mine, W, H);
          // Both COCO forms: the compressed string, and plain counts for odd ids.
          const json counts = o["id"].get<int>() % 2 ? json(EncodeCocoRle(runs)) : json(runs);
          objects.push_back(
              {{"id", o["id"]}, {"segmentation", {{"size", {H, W}}, {"counts", counts}}}});
        }
      }
      if (format == "coco_rle") coco["frames"].push_back({{"frame", t}, {"objects", objects}});
    }
    for (const auto& o : src["objects"])
      fs::create_directories(folder / "masks" /
                             o["name"].get<std::string>());  // per_object needs every folder
    if (format != "per_object_png") {
      for (const auto& o : src["objects"])
        fs::remove_all(folder / "masks" / o["name"].get<std::string>());
    }
    if (format == "coco_rle") WriteText(folder / "masks" / "masks.json", coco.dump());
    json episode = src;
    episode["masks"] = {{"format", format}, {"dir", "masks"}};
    WriteText(folder / "episode.json", episode.dump());
  }
  CommandResult r =
      Giftprep(ws, {"make", "ingest", "-e", "real/pick_place/demo_0", "-e", "real/formats/*"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  auto reference =
      SafetensorsFile::Open(ws / "out/ingest/real/pick_place/demo_0/views.safetensors");
  const std::string cam = camera["name"];
  auto want = reference->Read<uint16_t>(cam + "/instance");
  for (const std::string format : {"per_object_png", "coco_rle", "npy"}) {
    auto got = SafetensorsFile::Open(ws / "out/ingest/real/formats" / format / "views.safetensors");
    ASSERT_TRUE(got.ok()) << format << ": " << got.status().message();
    EXPECT_EQ(*got->Read<uint16_t>(cam + "/instance"), *want) << format;
  }
  // The RLE decoder against a hand example: "0" decodes to [0]; a 2x2 all-on mask is [0, 4].
  EXPECT_EQ(*ingest::DecodeCocoRleString(EncodeCocoRle({0, 4})), (std::vector<uint32_t>{0, 4}));
  EXPECT_EQ(*ingest::DecodeCocoRleString(EncodeCocoRle({5, 3, 100, 2, 7000, 1})),
            (std::vector<uint32_t>{5, 3, 100, 2, 7000, 1}));
  EXPECT_FALSE(ingest::DecodeCocoRleString("~").ok());

  // Ids no object carries are refused in every format: COCO 65537 would wrap onto object 1, and an
  // unlabelled .npy value would pass as an object or as background (the palette path refused them).
  const int first_id = src["objects"][0]["id"];
  json coco = ReadJson(ws / "rgbd/formats/coco_rle/masks/masks.json");
  for (json& frame : coco["frames"]) {
    for (json& o : frame["objects"]) {
      if (o["id"] == first_id) o["id"] = 65536 + first_id;
    }
  }
  WriteText(ws / "rgbd/formats/coco_rle/masks/masks.json", coco.dump());
  std::string npy = ReadText(ws / "rgbd/formats/npy/masks" / Frame(0, ".npy"));
  npy[npy.size() - 2] = static_cast<char>(0x09);  // the last pixel becomes id 777 (0x0309)
  npy[npy.size() - 1] = static_cast<char>(0x03);
  WriteText(ws / "rgbd/formats/npy/masks" / Frame(0, ".npy"), npy);
  CommandResult bad =
      Giftprep(ws, {"make", "-k", "ingest", "--force=ingest", "-e", "real/formats/*"});
  const std::string all = bad.out + bad.err;
  EXPECT_EQ(bad.exit_code, 1) << all;
  EXPECT_NE(all.find("masks.json: frame "), std::string::npos) << all;
  EXPECT_NE(all.find(": id " + std::to_string(65536 + first_id) + " is not an object id"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find(Frame(0, ".npy") + ": mask value 777 is not an object id"), std::string::npos)
      << all;
}

TEST_F(Ingest, BadFoldersFailAloneWithTheFileAndFieldNamed) {
  const fs::path ws = Workspace();
  const fs::path r = ws / "rgbd";
  // Missing depth_scale.
  json e = ReadJson(r / "pick_place/demo_0/episode.json");
  e["depth"].erase("depth_scale");
  WriteText(r / "pick_place/demo_0/episode.json", e.dump());
  // Mask and frame counts differ.
  const int T1 = ReadJson(r / "pick_place/demo_1/episode.json")["num_frames"];
  fs::remove(r / "pick_place/demo_1/masks" / Frame(T1 - 1, ".png"));
  // A bad quaternion in the robot log.
  std::string robot = ReadText(r / "bimanual_insert/demo_0/robot.jsonl");
  const size_t q = robot.find("\"rotation_wxyz\":[1.0");
  ASSERT_NE(q, std::string::npos);
  robot.replace(q, 20, "\"rotation_wxyz\":[2.0");  // norm 2: not a rotation
  WriteText(r / "bimanual_insert/demo_0/robot.jsonl", robot);
  CommandResult k = Giftprep(ws, {"make", "-k", "ingest"});
  const std::string all = k.out + k.err;
  EXPECT_EQ(k.exit_code, 1) << all;
  EXPECT_NE(all.find("pick_place/demo_0/episode.json: depth.depth_scale is required"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find("masks/" + Frame(T1 - 1, ".png") +
                     " is missing: masks must have one file per frame"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find("robot.jsonl: frame 0 end_effectors['"), std::string::npos) << all;
  EXPECT_NE(all.find(".world_from_ee.rotation_wxyz: norm 2"), std::string::npos) << all;
  EXPECT_FALSE(fs::exists(ws / "out/ingest/real/pick_place/demo_0"));
  EXPECT_TRUE(
      fs::exists(ws / "out/ingest/real/bimanual_insert/demo_1/episode.json"));  // the good one
  // The source-level depth_scale repairs the first folder.
  WriteText(ws / "giftprep.yaml",
            "version: 1\nsources:\n  - {name: real, kind: rgbd_episode, path: rgbd, depth_scale: "
            "0.001}\n");
  CommandResult fixed = Giftprep(ws, {"make", "ingest", "-e", "real/pick_place/demo_0"});
  EXPECT_EQ(fixed.exit_code, 0) << fixed.out << fixed.err;
}

// frame_name_format is data: a printf conversion in it (%n writes memory, %s reads it) or a path
// out of the folder is refused for that folder alone, naming the file and field.
TEST_F(Ingest, FrameNameFormatIsNeverAPrintfFormatAndHeaderSizesAreBounded) {
  const fs::path ws = Workspace();
  const fs::path r = ws / "rgbd";
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"pick_place/demo_0", "%n%n.png"},
      {"pick_place/demo_1", "%s%s%s%s.png"},
      {"bimanual_insert/demo_0", "../%06d.png"}};
  for (const auto& [episode, format] : bad) {
    json e = ReadJson(r / episode / "episode.json");
    e["frame_name_format"] = format;
    WriteText(r / episode / "episode.json", e.dump());
  }
  // Sizes from headers are checked before anything is allocated from them.
  json big = ReadJson(r / "bimanual_insert/demo_1/episode.json");
  big["num_frames"] = 30000000;
  WriteText(r / "bimanual_insert/demo_1/episode.json", big.dump());
  CommandResult k = Giftprep(ws, {"make", "-k", "ingest"});
  const std::string all = k.out + k.err;
  EXPECT_EQ(k.exit_code, 1) << all;
  EXPECT_NE(all.find("bimanual_insert/demo_1/episode.json: num_frames: expected an integer in "
                     "1..1000000"),
            std::string::npos)
      << all;
  for (const auto& [episode, format] : bad) {
    EXPECT_NE(all.find(episode + "/episode.json: frame_name_format: \"" + format + "\""),
              std::string::npos)
        << episode << ": " << all;
    EXPECT_FALSE(fs::exists(ws / "out/ingest/real" / episode));
  }
  // The camera's size, in the good folder's copy.
  fs::create_directories(r / "big");
  fs::copy(r / "pick_place/demo_0", r / "big/demo_0", fs::copy_options::recursive);
  json episode = ReadJson(r / "big/demo_0/episode.json");
  episode["frame_name_format"] = "%06d.png";
  WriteText(r / "big/demo_0/episode.json", episode.dump());
  const std::string camera_file = episode.value("camera", "camera.json");
  json camera = ReadJson(r / "big/demo_0" / camera_file);
  camera["width"] = 40000;
  camera["height"] = 40000;
  WriteText(r / "big/demo_0" / camera_file, camera.dump());
  CommandResult cam = Giftprep(ws, {"make", "ingest", "-e", "real/big/demo_0"});
  EXPECT_EQ(cam.exit_code, 1) << cam.out << cam.err;
  EXPECT_NE((cam.out + cam.err).find("width and height must be in 1..8192, got 40000x40000"),
            std::string::npos)
      << cam.out << cam.err;
}

// Paths named by a folder's files stay inside it: a mesh at /dev/zero (it hung ingest), a mesh
// outside the folder (/etc/passwd was read), a frame that is a symlink to a device, an object
// name that would become a mask path outside the folder.
TEST_F(Ingest, PathsFromTheFolderStayInsideIt) {
  const fs::path ws = Workspace();
  const fs::path r = ws / "rgbd";
  auto set_mesh = [&](const std::string& episode, const std::string& path) {
    json e = ReadJson(r / episode / "episode.json");
    ASSERT_TRUE(e["objects"][0].contains("mesh")) << e["objects"][0].dump();
    e["objects"][0]["mesh"]["path"] = path;
    WriteText(r / episode / "episode.json", e.dump());
  };
  set_mesh("pick_place/demo_0", "/dev/zero");
  set_mesh("pick_place/demo_1", "../../../../../../../../etc/passwd");
  const json b0 = ReadJson(r / "bimanual_insert/demo_0/episode.json");
  const fs::path frame0 = r / "bimanual_insert/demo_0" /
                          b0.value("rgb", json::object()).value("dir", "rgb") / Frame(0, ".png");
  ASSERT_TRUE(fs::exists(frame0));
  fs::remove(frame0);
  fs::create_symlink("/dev/zero", frame0);
  json b1 = ReadJson(r / "bimanual_insert/demo_1/episode.json");
  b1["objects"][0]["name"] = "../../../etc";
  b1["masks"]["format"] = "per_object_png";
  WriteText(r / "bimanual_insert/demo_1/episode.json", b1.dump());

  CommandResult k = Giftprep(ws, {"make", "-k", "ingest"});
  const std::string all = k.out + k.err;
  EXPECT_EQ(k.exit_code, 1) << all;
  EXPECT_NE(all.find("objects[0].mesh.path: \"/dev/zero\" must be a non-empty path relative"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find("objects[0].mesh.path: \"../../../../../../../../etc/passwd\" leaves the "
                     "episode folder"),
            std::string::npos)
      << all;
  EXPECT_NE(all.find(frame0.string() + ": rgb image is not a regular file"), std::string::npos)
      << all;
  EXPECT_NE(all.find("object name: \"../../../etc\" may hold only"), std::string::npos) << all;
  for (const char* episode : {"pick_place/demo_0", "pick_place/demo_1", "bimanual_insert/demo_0",
                              "bimanual_insert/demo_1"}) {
    EXPECT_FALSE(fs::exists(ws / "out/ingest/real" / episode)) << episode;
  }
}

}  // namespace
}  // namespace giftprep::testing

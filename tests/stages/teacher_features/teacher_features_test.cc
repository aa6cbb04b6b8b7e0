// teacher_features + cache end to end on the generated samples, through the CLI: the
// built-in teacher, the cache files against their inputs, the index, the Python reader and a
// bare numpy memmap, re-annotating one episode against a from-scratch build, the external
// teacher's faults (one bad episode fails, the rest is kept), precomputed files (their content
// is part of the fingerprint) and the bf16 fallback.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "pipeline/half.h"
#include "pipeline/hash.h"
#include "pipeline/tensor_file.h"
#include "stages/teacher_features/builtin_teacher.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string SourceDir() {
  const char* s = std::getenv("GIFTPREP_SOURCE_DIR");
  return s ? s : ".";
}

const std::vector<std::string> kEpisodes = {"libero/bimanual_insert/demo_0",
                                            "libero/bimanual_insert/demo_1",
                                            "libero/pick_place/demo_0", "libero/pick_place/demo_1"};

std::string Config(const std::string& extra) {
  return "version: 1\n"
         "sources:\n"
         "  - {name: libero, kind: sim_hdf5, path: libero}\n"
         "replay: {cameras: [agentview, robot0_eye_in_hand]}\n"
         "affordance: {slots: 5}\n"
         "cache: {shards: 8}\n" +
         extra;
}

CommandResult Giftprep(const fs::path& ws, std::vector<std::string> args) {
  args.insert(args.begin(), {BinaryPath("giftprep").string(), "-w", ws.string()});
  return RunCommand(args);
}

// One generated world shared by the tests (replay is the slow part); each test gets its own
// workspace folder whose `libero` links to it.
class TeacherCache : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new TempDir();
    CommandResult gen =
        RunCommand({BinaryPath("giftprep-samples").string(), (world_->path() / "world").string(),
                    "--tasks", "pick_place,bimanual_insert", "--demos", "2", "--no-rgbd"});
    ASSERT_EQ(gen.exit_code, 0) << gen.err;
  }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  fs::path Workspace(const std::string& name, const std::string& config) {
    const fs::path ws = dir_.path() / name;
    fs::create_directories(ws);
    fs::create_directory_symlink(world_->path() / "world" / "libero", ws / "libero");
    WriteText(ws / "giftprep.yaml", config);
    return ws;
  }
  static TempDir* world_;
  TempDir dir_;
};
TempDir* TeacherCache::world_ = nullptr;

json ReadJson(const fs::path& p) { return json::parse(ReadText(p)); }

std::vector<uint8_t> Bytes(const SafetensorsFile& f, const std::string& name, DType dtype) {
  auto b = f.Bytes(name, dtype);
  EXPECT_TRUE(b.ok()) << b.status().message();
  if (!b.ok()) return {};
  const auto* p = reinterpret_cast<const uint8_t*>(b->data());
  return {p, p + b->size()};
}

TEST(BuiltinTeacher, PlaneGivesItsPointsAndNormal) {
  // A camera looking down -z_world from 2 m (x_cam = x_world, y_cam = -y_world, z_cam = 2 - z)
  // at the plane z_world = 0.5 tilted... kept flat: depth 1.5 everywhere.
  const int64_t H = 40, W = 60;
  std::vector<float> depth(static_cast<size_t>(H * W), 1.5f);
  depth[0] = std::nanf("");  // one hole: the patch stays valid (fraction 0.98 >= 0.5)
  for (int64_t x = 0; x < W; ++x)
    for (int64_t y = 30; y < H; ++y) depth[static_cast<size_t>(y * W + x)] = 0;  // invalid band
  std::vector<uint8_t> rgb(static_cast<size_t>(H * W * 3), 0);
  teacher_features::BuiltinTeacherOptions o;
  o.grid_height = 4;
  o.grid_width = 3;
  auto teacher = teacher_features::MakeBuiltinTeacher(o);
  teacher_features::TeacherView view;
  view.name = "top";
  view.height = H;
  view.width = W;
  view.rgb = rgb.data();
  view.depth = depth.data();
  view.intrinsics = {50, 0, 30, 0, 50, 20, 0, 0, 1};
  view.cam_from_world = {1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 2};
  ASSERT_TRUE(teacher->BeginEpisode("e", 1, {view}).ok());
  teacher_features::TeacherFrame frame{"e", 0, 0, {view}};
  teacher_features::TeacherOutput out;
  ASSERT_TRUE(teacher->Infer(frame, out).ok());
  ASSERT_EQ(out.features.size(), 4u * 3 * teacher_features::kBuiltinDim);
  // Rows 0-2 (y < 30) are valid, row 3 (y 30..40) is all invalid.
  EXPECT_EQ(out.valid, (std::vector<uint8_t>{1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0}));
  for (int64_t cell = 0; cell < 9; ++cell) {
    const float* f = out.features.data() + cell * teacher_features::kBuiltinDim;
    const int64_t gy = cell / 3, gx = cell % 3;
    // Patch centre in pixels: bins of 10 rows, 20 columns.
    const double u = gx * 20 + 10, v = gy * 10 + 5;
    // The hole at pixel (0, 0) moves patch 0's mean point a little.
    const double tolerance = cell == 0 ? 2e-3 : 1e-5;
    EXPECT_NEAR(f[0], (u - 30) * 1.5 / 50, tolerance) << cell;
    EXPECT_NEAR(f[1], (v - 20) * 1.5 / 50, tolerance) << cell;
    EXPECT_NEAR(f[2], 1.5, 1e-6);
    EXPECT_NEAR(f[3], f[0], 1e-5);   // world x = cam x
    EXPECT_NEAR(f[4], -f[1], 1e-5);  // world y = -cam y
    EXPECT_NEAR(f[5], 0.5, 1e-5);    // world z = 2 - 1.5
    EXPECT_NEAR(f[8], -1.0, 1e-5);   // normal towards the camera
    EXPECT_NEAR(f[11], 1.0, 1e-5);   // world normal +z
    EXPECT_NEAR(f[12], 0.0, 1e-5);
    EXPECT_NEAR(f[13], cell == 0 ? 199.0 / 200 : 1.0, 1e-6);
  }
  for (size_t i = 9 * teacher_features::kBuiltinDim; i < out.features.size(); ++i)
    EXPECT_EQ(out.features[i], 0.0f);
  // Without depth, the teacher says what is missing.
  frame.views[0].depth = nullptr;
  const Status s = teacher->Infer(frame, out);
  EXPECT_NE(s.message().find("needs depth"), std::string::npos) << s.message();
}

TEST_F(TeacherCache, BuiltinCacheHoldsItsInputsAndReadsInNumpyAndPython) {
  const fs::path ws = Workspace("ws", Config(""));
  CommandResult r = Giftprep(ws, {"make", "cache_index"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const fs::path out = ws / "out";
  const json index = ReadJson(out / "cache" / "index.json");
  EXPECT_EQ(index["schema"], "giftprep.cache_index");
  EXPECT_EQ(index["teacher_id"], "builtin-depth/1");
  EXPECT_EQ(index["views"], json({"agentview", "robot0_eye_in_hand"}));
  EXPECT_EQ(index["geometry_grid"], json({16, 16}));
  EXPECT_EQ(index["dim"], 14);
  EXPECT_EQ(index["slots"], 5);
  ASSERT_EQ(index["episodes"].size(), 4u);
  EXPECT_TRUE(index["failed"].empty());
  int64_t total_frames = 0;
  for (size_t i = 0; i < kEpisodes.size(); ++i) {
    const json& e = index["episodes"][i];
    const std::string id = kEpisodes[i];
    SCOPED_TRACE(id);
    EXPECT_EQ(e["episode_id"], id);
    const fs::path file = out / "cache" / e["path"].get<std::string>();
    EXPECT_EQ(e["bytes"].get<uint64_t>(), fs::file_size(file));
    EXPECT_EQ(e["digest"], *HashFile(file));
    EXPECT_EQ(e["path"].get<std::string>().substr(0, 12).substr(0, 6), "shard-");
    auto cache = SafetensorsFile::Open(file);
    ASSERT_TRUE(cache.ok()) << cache.status().message();
    const json episode = ReadJson(out / "replay" / id / "episode.json");
    const int64_t T = episode["filters"]["kept_frames"];
    EXPECT_EQ(e["frames"], T);
    total_frames += T;
    EXPECT_EQ(cache->metadata().at("frames"), std::to_string(T));
    EXPECT_EQ(cache->metadata().at("geometry_dtype"), "F16");
    const json meta = json::parse(cache->metadata().at("metadata"));
    EXPECT_EQ(meta["affordance"]["rotation_layout"], "columns");
    EXPECT_EQ(meta["source_digest"], episode["source"]["digest"]);
    // Every tensor is its upstream artifact's, re-laid frame-major.
    auto feat = SafetensorsFile::Open(out / "teacher_features" / id / "features.safetensors");
    auto aff = SafetensorsFile::Open(out / "affordance" / id / "affordance.safetensors");
    auto goal = SafetensorsFile::Open(out / "goal_masks" / id / "goal_masks.safetensors");
    auto frames = SafetensorsFile::Open(out / "replay" / id / "frames.safetensors");
    ASSERT_TRUE(feat.ok() && aff.ok() && goal.ok() && frames.ok());
    EXPECT_EQ(cache->entries().at("geometry/features").shape,
              (std::vector<int64_t>{T, 2, 16, 16, 14}));
    EXPECT_EQ(Bytes(*cache, "geometry/features", DType::kF16),
              Bytes(*feat, "features", DType::kF16));
    EXPECT_EQ(Bytes(*cache, "geometry/valid", DType::kU8), Bytes(*feat, "valid", DType::kU8));
    EXPECT_EQ(Bytes(*cache, "affordance/tokens", DType::kF32), Bytes(*aff, "tokens", DType::kF32));
    EXPECT_EQ(Bytes(*cache, "affordance/valid", DType::kU8), Bytes(*aff, "valid", DType::kU8));
    EXPECT_EQ(Bytes(*cache, "frame_index", DType::kI64),
              Bytes(*frames, "frame_index", DType::kI64));
    const auto mask = Bytes(*cache, "goal/mask", DType::kU8);
    const auto agent = Bytes(*goal, "agentview/grid", DType::kU8);
    const auto wrist = Bytes(*goal, "robot0_eye_in_hand/grid", DType::kU8);
    ASSERT_EQ(mask.size(), agent.size() * 2);
    for (int64_t t = 0; t < T; ++t) {
      ASSERT_TRUE(std::equal(agent.begin() + t * 256, agent.begin() + (t + 1) * 256,
                             mask.begin() + t * 512));
      ASSERT_TRUE(std::equal(wrist.begin() + t * 256, wrist.begin() + (t + 1) * 256,
                             mask.begin() + t * 512 + 256));
    }
    // Far background (beyond builtin.max_depth) is not a surface: most tokens are valid, and a
    // valid token has at least half its pixels with depth, in front of the camera.
    const auto valid = Bytes(*cache, "geometry/valid", DType::kU8);
    EXPECT_GT(std::count(valid.begin(), valid.end(), 1),
              static_cast<int64_t>(valid.size() * 3 / 4));
    auto features = cache->Bytes("geometry/features", DType::kF16);
    const auto* half = reinterpret_cast<const uint16_t*>(features->data());
    for (size_t token = 0; token < valid.size(); token += 37) {
      if (!valid[token]) continue;
      EXPECT_GE(HalfToFloat(half[token * 14 + 13]), 0.5f) << token;
      EXPECT_LE(HalfToFloat(half[token * 14 + 13]), 1.0f) << token;
      EXPECT_GT(HalfToFloat(half[token * 14 + 2]), 0.0f)
          << token;  // the wrist camera sees fingers 2 cm away
    }
  }
  EXPECT_EQ(index["totals"]["frames"], total_frames);

  // The repository's Python reader (numpy + torch Dataset) verifies the whole cache.
  const std::string index_path = (out / "cache" / "index.json").string();
  CommandResult py = RunCommand({ProjectPython(), "-m", "giftprep_cache", "verify", index_path},
                                {{"PYTHONPATH", SourceDir() + "/tools/python"}});
  ASSERT_EQ(py.exit_code, 0) << py.out << py.err;
  const json summary = json::parse(py.out);
  EXPECT_EQ(summary["episodes"], 4);
  EXPECT_EQ(summary["frames"], total_frames);
  EXPECT_TRUE(summary["problems"].empty()) << py.out;

  // A bare numpy memmap from the header alone (no giftprep code) gives the same sums.
  const std::string script =
      "import json, struct, sys, numpy as np\n"
      "p = sys.argv[1]\n"
      "n = struct.unpack('<Q', open(p, 'rb').read(8))[0]\n"
      "h = json.loads(open(p, 'rb').read(8 + n)[8:])\n"
      "def get(name, dt):\n"
      "    b, e = h[name]['data_offsets']\n"
      "    return np.memmap(p, dtype=dt, mode='r', offset=8 + n + b, "
      "shape=tuple(h[name]['shape']))\n"
      "f = get('geometry/features', np.float16).astype(np.float64)\n"
      "print(json.dumps({'mask': int(get('goal/mask', np.uint8).astype(np.int64).sum()),\n"
      "                  'features': float(f.sum()), 'channel13': float(f[..., 13].mean()),\n"
      "                  'tokens': float(get('affordance/tokens', "
      "np.float32).astype(np.float64).sum())}))\n";
  WriteText(dir_.path() / "bare.py", script);
  const fs::path first = out / "cache" / index["episodes"][2]["path"].get<std::string>();
  CommandResult bare =
      RunCommand({ProjectPython(), (dir_.path() / "bare.py").string(), first.string()});
  ASSERT_EQ(bare.exit_code, 0) << bare.err;
  const json sums = json::parse(bare.out);
  auto cache = SafetensorsFile::Open(first);
  const auto mask = Bytes(*cache, "goal/mask", DType::kU8);
  int64_t mask_sum = 0;
  for (uint8_t m : mask) mask_sum += m;
  EXPECT_EQ(sums["mask"], mask_sum);
  EXPECT_GT(mask_sum, 0);
  auto fb = cache->Bytes("geometry/features", DType::kF16);
  const auto* hb = reinterpret_cast<const uint16_t*>(fb->data());
  double feature_sum = 0;
  for (size_t i = 0; i < fb->size() / 2; ++i) feature_sum += HalfToFloat(hb[i]);
  EXPECT_NEAR(sums["features"].get<double>(), feature_sum, 1e-9 * std::abs(feature_sum) + 1e-6);
  EXPECT_GT(sums["channel13"].get<double>(), 0.5);
  auto tokens = cache->Read<float>("affordance/tokens");
  double token_sum = 0;
  for (float t : *tokens) token_sum += t;
  EXPECT_NEAR(sums["tokens"].get<double>(), token_sum, 1e-9 * std::abs(token_sum) + 1e-9);
}

struct FileIdentity {
  uint64_t inode;
  int64_t mtime_ns;
  bool operator==(const FileIdentity&) const = default;
};
std::map<std::string, FileIdentity> Identities(const fs::path& root) {
  std::map<std::string, FileIdentity> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file()) continue;
    struct stat st {};
    ::stat(e.path().c_str(), &st);
    out[fs::relative(e.path(), root).generic_string()] = {
        st.st_ino, st.st_mtim.tv_sec * 1000000000LL + st.st_mtim.tv_nsec};
  }
  return out;
}

// The metrics of the latest run of `stage` recorded in the workspace's run logs.
json LastRunMetrics(const fs::path& ws, const std::string& stage) {
  json latest;
  double latest_t = -1;
  for (const auto& log : fs::directory_iterator(ws / ".giftprep" / "runs")) {
    std::istringstream lines(ReadText(log.path()));
    for (std::string line; std::getline(lines, line);) {
      const json e = json::parse(line);
      if (e.value("stage", "") == stage && e.value("decision", "") == "run" &&
          e.value("t", 0.0) > latest_t) {
        latest_t = e.value("t", 0.0);
        latest = e.value("metrics", json());
      }
    }
  }
  return latest;
}

TEST_F(TeacherCache, ReannotatingOneEpisodeRewritesOnlyItsFileAndEntryAndEqualsAFreshBuild) {
  const fs::path ws = Workspace("ws", Config(""));
  ASSERT_EQ(Giftprep(ws, {"make", "cache_index"}).exit_code, 0);
  const fs::path cache = ws / "out" / "cache";
  const auto digests_before = TreeDigests(cache);
  const auto ids_before = Identities(cache);
  const json index_before = ReadJson(cache / "index.json");

  // Re-annotate libero/pick_place/demo_0: its anchor becomes the basket.
  const std::string fix =
      "affordance: {slots: 5, anchor_overrides: {libero/pick_place/demo_0: basket_1}}\n";
  std::string config = Config("");
  config.replace(config.find("affordance: {slots: 5}\n"), 23, fix);
  WriteText(ws / "giftprep.yaml", config);
  CommandResult r = Giftprep(ws, {"make", "cache_index"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  // cache_index opened only the re-annotated episode's file; the entries of the others came
  // from its last index.json.
  const json metrics = LastRunMetrics(ws, "cache_index");
  EXPECT_EQ(metrics["episodes_read"], 1) << metrics;
  EXPECT_EQ(metrics["episodes_reused"],
            index_before["episodes"].size() - 1 + index_before["skipped"].size())
      << metrics;
  const auto digests_after = TreeDigests(cache);
  const auto ids_after = Identities(cache);
  const json index_after = ReadJson(cache / "index.json");
  std::string changed_file;
  for (const json& e : index_before["episodes"]) {
    if (e["episode_id"] == "libero/pick_place/demo_0") changed_file = e["path"];
  }
  ASSERT_FALSE(changed_file.empty());
  ASSERT_EQ(digests_after.size(), digests_before.size());
  for (const auto& [path, digest] : digests_before) {
    SCOPED_TRACE(path);
    if (path == changed_file || path == "index.json") {
      EXPECT_NE(digests_after.at(path), digest);
    } else {
      EXPECT_EQ(digests_after.at(path), digest);
      EXPECT_EQ(ids_after.at(path), ids_before.at(path));  // not rewritten at all
    }
  }
  ASSERT_EQ(index_after["episodes"].size(), index_before["episodes"].size());
  for (size_t i = 0; i < index_before["episodes"].size(); ++i) {
    const json& b = index_before["episodes"][i];
    const json& a = index_after["episodes"][i];
    if (b["episode_id"] == "libero/pick_place/demo_0") {
      EXPECT_NE(a["digest"], b["digest"]);
      EXPECT_EQ(a["path"], b["path"]);
    } else {
      EXPECT_EQ(a, b);
    }
  }
  json rest_before = index_before, rest_after = index_after;
  rest_before.erase("episodes");
  rest_after.erase("episodes");
  rest_before["totals"].erase("bytes");  // the new anchor's name makes one header longer
  rest_after["totals"].erase("bytes");
  EXPECT_EQ(rest_after, rest_before);
  auto file = SafetensorsFile::Open(cache / changed_file);
  EXPECT_EQ(json::parse(file->metadata().at("metadata"))["affordance"]["anchor"]["entity"],
            "basket_1");

  // A from-scratch build of the fixed config gives the same bytes, file for file.
  const fs::path fresh = Workspace("fresh", config);
  CommandResult f = Giftprep(fresh, {"make", "cache_index"});
  ASSERT_EQ(f.exit_code, 0) << f.out << f.err;
  EXPECT_EQ(TreeDigests(fresh / "out" / "cache"), digests_after);
}

std::string ExternalConfig(const std::string& teacher_args) {
  return Config("teacher_features:\n  teacher: external\n  external:\n    command: [" +
                ProjectPython() + ", " + SourceDir() + "/tools/teachers/numpy_teacher.py" +
                teacher_args + "]\n    frame_timeout_s: 20\n");
}

TEST_F(TeacherCache, ExternalTeacherFaultsFailOnlyTheirEpisode) {
  const fs::path ws = Workspace("ws", ExternalConfig(", --dim, '24'"));
  CommandResult good = Giftprep(ws, {"make", "cache_index"});
  ASSERT_EQ(good.exit_code, 0) << good.out << good.err;
  json index = ReadJson(ws / "out" / "cache" / "index.json");
  EXPECT_EQ(index["dim"], 24);
  EXPECT_EQ(index["episodes"].size(), 4u);
  const std::string teacher_id = index["teacher_id"];
  EXPECT_FALSE(teacher_id.empty());

  struct Fault {
    std::string flag, episode, expect;
  };
  const std::vector<Fault> faults = {
      {"nan", "libero/pick_place/demo_0", "NaN"},
      {"wrong-shape", "libero/bimanual_insert/demo_1", "shape"},
      {"exit", "libero/pick_place/demo_1", "exit"},
  };
  for (const Fault& fault : faults) {
    SCOPED_TRACE(fault.flag);
    WriteText(ws / "giftprep.yaml",
              ExternalConfig(", --dim, '24', --fail, " + fault.flag + ", --fail-episode, '" +
                             fault.episode + "', --fail-at-frame, '3'"));
    CommandResult r = Giftprep(ws, {"make", "-k", "cache_index"});
    const std::string all = r.out + r.err;
    EXPECT_NE(r.exit_code, 0) << all;
    EXPECT_NE(all.find(fault.episode), std::string::npos) << all;
    EXPECT_NE(all.find("frame 3"), std::string::npos) << all;
    EXPECT_NE(all.find(fault.expect), std::string::npos) << all;
    // The other episodes are built, and their cache files exist.
    index = ReadJson(ws / "out" / "cache" / "index.json");
    std::vector<std::string> built;
    for (const json& e : index["episodes"]) built.push_back(e["episode_id"]);
    EXPECT_EQ(built.size(), 3u) << index.dump();
    EXPECT_EQ(std::count(built.begin(), built.end(), fault.episode), 0);
    ASSERT_EQ(index["failed"].size(), 1u);
    EXPECT_EQ(index["failed"][0]["episode_id"], fault.episode);
    EXPECT_NE(index["failed"][0]["error"].get<std::string>().find("teacher_features"),
              std::string::npos);
  }
}

void WritePrecomputed(const fs::path& file, int64_t source_frames, float value) {
  // features [N, 2, 4, 4, 3]: channel c of every patch of view v at row n = value + n + 10v + c.
  const int64_t N = source_frames;
  std::vector<float> f(static_cast<size_t>(N * 2 * 16 * 3));
  for (int64_t n = 0; n < N; ++n)
    for (int64_t v = 0; v < 2; ++v)
      for (int64_t p = 0; p < 16; ++p)
        for (int64_t c = 0; c < 3; ++c)
          f[static_cast<size_t>(((n * 2 + v) * 16 + p) * 3 + c)] =
              value + static_cast<float>(n + 10 * v + c);
  std::vector<int64_t> rows(static_cast<size_t>(N));
  for (int64_t n = 0; n < N; ++n) rows[static_cast<size_t>(n)] = n;
  fs::create_directories(file.parent_path());
  ASSERT_TRUE(WriteSafetensors(file,
                               {MakeTensorView("features", f, {N, 2, 4, 4, 3}),
                                MakeTensorView("frame_index", rows, {N})},
                               {{"teacher_id", "test-pattern"},
                                {"views", R"(["agentview","robot0_eye_in_hand"])"}})
                  .ok());
}

TEST_F(TeacherCache, PrecomputedFilesAreFingerprintedAndOverflowFallsBackToBf16) {
  const fs::path ws = Workspace("ws", Config("teacher_features: {teacher: precomputed}\n"));
  ASSERT_EQ(Giftprep(ws, {"make", "replay"}).exit_code, 0);
  std::map<std::string, int64_t> source_frames;
  for (const std::string& id : kEpisodes) {
    const json episode = ReadJson(ws / "out" / "replay" / id / "episode.json");
    source_frames[id] = episode["filters"]["source_frames"];
    WritePrecomputed(ws / "features" / (id + ".safetensors"), source_frames[id],
                     id == "libero/pick_place/demo_1" ? 70000.0f : 0.0f);
  }
  CommandResult r = Giftprep(ws, {"make", "cache_index"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const fs::path out = ws / "out";
  // Constant patches resample to the same constant: token (t, v, y, x, c) = frame_index[t] + 10v +
  // c.
  auto cache = SafetensorsFile::Open(out / "teacher_features" / "libero/pick_place/demo_0" /
                                     "features.safetensors");
  ASSERT_TRUE(cache.ok());
  auto rows = cache->Read<int64_t>("frame_index");
  auto f = cache->Bytes("features", DType::kF16);
  ASSERT_TRUE(f.ok()) << f.status().message();
  const auto* h = reinterpret_cast<const uint16_t*>(f->data());
  const size_t T = rows->size();
  for (size_t t = 0; t < T; t += 7)
    for (size_t v = 0; v < 2; ++v)
      for (size_t c = 0; c < 3; ++c)
        EXPECT_EQ(HalfToFloat(h[((t * 2 + v) * 256 + 100) * 3 + c]),
                  static_cast<float>((*rows)[t] + 10 * static_cast<int64_t>(v) +
                                     static_cast<int64_t>(c)));
  // 70000 does not fit fp16: that episode is stored in bf16, flagged in its metadata and the log.
  const json overflow =
      ReadJson(out / "teacher_features" / "libero/pick_place/demo_1" / "features.json");
  EXPECT_EQ(overflow["dtype"], "BF16");
  EXPECT_EQ(overflow["fp16_overflow"]["frame"], 0);
  EXPECT_NE((r.out + r.err).find("stored as BF16"), std::string::npos) << r.out << r.err;
  const json index = ReadJson(out / "cache" / "index.json");
  for (const json& e : index["episodes"]) {
    auto file = SafetensorsFile::Open(out / "cache" / e["path"].get<std::string>());
    EXPECT_EQ(file->metadata().at("geometry_dtype"),
              e["episode_id"] == "libero/pick_place/demo_1" ? "BF16" : "F16");
    EXPECT_EQ(file->metadata().at("teacher_id"), "precomputed:test-pattern");
  }

  // Editing one precomputed file makes exactly that episode stale, and says why.
  WritePrecomputed(ws / "features" / "libero/pick_place/demo_0.safetensors",
                   source_frames["libero/pick_place/demo_0"], 1.0f);
  CommandResult st = Giftprep(ws, {"status", "--explain"});
  // Keyed relative to the workspace: the same workspace mounted elsewhere stays fresh.
  EXPECT_NE(st.out.find("input features/libero/pick_place/demo_0.safetensors changed"),
            std::string::npos)
      << st.out;
  EXPECT_NE(st.out.find("demo_0.safetensors changed: 1 episode, "), std::string::npos) << st.out;
  const size_t items_at = st.out.find("\nitems:\n");
  ASSERT_NE(items_at, std::string::npos) << st.out;
  const std::string items = st.out.substr(items_at);
  EXPECT_EQ(items.find("demo_0.safetensors changed"), items.rfind("demo_0.safetensors changed"))
      << st.out;
  // A missing file fails its episode, naming the file.
  fs::remove(ws / "features" / "libero/bimanual_insert/demo_0.safetensors");
  CommandResult missing = Giftprep(ws, {"make", "-k", "cache_index"});
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(
      (missing.out + missing.err).find("bimanual_insert/demo_0.safetensors: input file is missing"),
      std::string::npos)
      << missing.out << missing.err;
  auto patched = SafetensorsFile::Open(out / "teacher_features" / "libero/pick_place/demo_0" /
                                       "features.safetensors");
  auto pf = patched->Bytes("features", DType::kF16);
  EXPECT_EQ(HalfToFloat(reinterpret_cast<const uint16_t*>(pf->data())[0]),
            1.0f + static_cast<float>((*patched->Read<int64_t>("frame_index"))[0]));

  // A grid of height 0 (it crashed the resampler once) and view names that are not strings fail
  // their episode, naming the file and the rule; the others stay built.
  const int64_t n0 = source_frames["libero/pick_place/demo_0"];
  std::vector<float> none;
  std::vector<int64_t> rows0(static_cast<size_t>(n0));
  for (int64_t i = 0; i < n0; ++i) rows0[static_cast<size_t>(i)] = i;
  ASSERT_TRUE(WriteSafetensors(ws / "features" / "libero/pick_place/demo_0.safetensors",
                               {MakeTensorView("features", none, {n0, 2, 0, 4, 3}),
                                MakeTensorView("frame_index", rows0, {n0})},
                               {{"teacher_id", "test-pattern"}})
                  .ok());
  WritePrecomputed(ws / "features" / "libero/pick_place/demo_1.safetensors",
                   source_frames["libero/pick_place/demo_1"], 0.0f);
  std::string names_file = ReadText(ws / "features" / "libero/pick_place/demo_1.safetensors");
  const size_t at = names_file.find(R"([\"agentview\",\"robot0_eye_in_hand\"])");
  ASSERT_NE(at, std::string::npos);
  std::string numbers = "[1,2]";  // not names; padded so that the header keeps its size
  numbers.resize(38, ' ');
  names_file.replace(at, 38, numbers);
  WriteText(ws / "features" / "libero/pick_place/demo_1.safetensors", names_file);
  CommandResult zero = Giftprep(ws, {"make", "-k", "teacher_features"});
  const std::string zall = zero.out + zero.err;
  EXPECT_EQ(zero.exit_code, 1) << zall;
  EXPECT_NE(
      zall.find("demo_0.safetensors: features shape [" + std::to_string(n0) + ",2,0,4,3]: Hg is 0"),
      std::string::npos)
      << zall;
  EXPECT_NE(zall.find("demo_1.safetensors: metadata views"), std::string::npos) << zall;
  EXPECT_EQ(zall.find("uncaught"), std::string::npos) << zall;
}

}  // namespace
}  // namespace giftprep::testing

#include "stages/lerobot_export/lerobot_dataset.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <array>
#include <csignal>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "stages/lerobot_export/dataset_videos.h"
#include "tests/support/process.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using giftprep::testing::ProjectPython;
using giftprep::testing::ReadText;
using giftprep::testing::RunCommand;
using giftprep::testing::TempDir;
using giftprep::testing::WriteText;
using nlohmann::json;

// Two episodes (3 and 4 frames, two tasks): an action vector, [2, 20] tokens, a done flag.
LeRobotDataset SampleDataset() {
  LeRobotDataset d;
  d.fps = 20;
  d.robot_type = "panda";
  d.features = {{.name = "action", .shape = {2}, .names = json{"x", "y"}},
                {.name = "observation.gift.affordance_tokens", .shape = {2, 20}},
                {.name = "next.done", .type = ElementType::kBool}};
  const std::vector<std::string> tasks = {"lift the cube", "open the drawer"};
  for (int e = 0; e < 2; ++e) {
    EpisodeData ep{.task = tasks[e], .length = 3 + e};
    Column action{.name = "action", .type = ElementType::kFloat32, .shape = {2}};
    Column tokens{.name = "observation.gift.affordance_tokens",
                  .type = ElementType::kFloat32,
                  .shape = {2, 20},
                  .fixed_size_lists = false};
    Column done{.name = "next.done", .type = ElementType::kBool};
    for (int k = 0; k < ep.length; ++k) {
      const auto fe = static_cast<float>(e);
      const auto fk = static_cast<float>(k);
      action.float32_values.insert(action.float32_values.end(), {10.0f * fe + fk, -fk});
      for (int i = 0; i < 40; ++i) {
        tokens.float32_values.push_back(100.0f * fe + fk + 0.01f * static_cast<float>(i));
      }
      done.bool_values.push_back(k + 1 == ep.length);
    }
    action.fixed_size_lists = true;
    ep.columns = {action, tokens, done};
    d.episodes.push_back(ep);
  }
  return d;
}

TEST(LeRobotDataset, WritesTheV3LayoutPyarrowReads) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  const Status s = WriteLeRobotDataset(SampleDataset(), root);
  ASSERT_TRUE(s.ok()) << s.message();
  const json info = json::parse(ReadText(root / "meta/info.json"));
  EXPECT_EQ(info["codebase_version"], "v3.0");
  EXPECT_EQ(info["fps"], 20);
  EXPECT_EQ(info["total_episodes"], 2);
  EXPECT_EQ(info["total_frames"], 7);
  EXPECT_EQ(info["total_tasks"], 2);
  EXPECT_EQ(info["features"]["action"],
            json::parse(R"({"dtype": "float32", "shape": [2], "names": ["x", "y"]})"));
  EXPECT_EQ(info["features"]["observation.gift.affordance_tokens"]["shape"],
            json::parse("[2, 20]"));
  EXPECT_EQ(info["features"]["next.done"]["dtype"], "bool");
  EXPECT_EQ(info["features"]["task_index"],
            json::parse(R"({"dtype": "int64", "shape": [1], "names": null})"));
  EXPECT_EQ(info["features"].size(), 8u);
  const fs::path script = dir.path() / "read.py";
  WriteText(script, R"(import json, sys
import pyarrow.parquet as pq
root = sys.argv[1]
def read(p):
    t = pq.read_table(root + "/" + p)
    return {"types": {f.name: str(f.type) for f in t.schema}, "values": t.to_pydict(),
            "pandas": json.loads(t.schema.metadata[b"pandas"]) if t.schema.metadata and b"pandas" in t.schema.metadata else None}
print(json.dumps({"data": read("data/chunk-000/file-000.parquet"),
                  "episodes": read("meta/episodes/chunk-000/file-000.parquet"),
                  "tasks": read("meta/tasks.parquet")}))
)");
  const auto r = RunCommand({ProjectPython(), script.string(), root.string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json got = json::parse(r.out);
  const json& data = got["data"];
  EXPECT_EQ(data["types"]["action"], "fixed_size_list<element: float>[2]");
  EXPECT_EQ(data["types"]["observation.gift.affordance_tokens"],
            "list<element: list<element: float>>");
  EXPECT_EQ(data["types"]["next.done"], "bool");
  EXPECT_EQ(data["types"]["timestamp"], "float");
  EXPECT_EQ(data["types"]["index"], "int64");
  EXPECT_EQ(data["values"]["index"], json::parse("[0, 1, 2, 3, 4, 5, 6]"));
  EXPECT_EQ(data["values"]["frame_index"], json::parse("[0, 1, 2, 0, 1, 2, 3]"));
  EXPECT_EQ(data["values"]["episode_index"], json::parse("[0, 0, 0, 1, 1, 1, 1]"));
  EXPECT_EQ(data["values"]["task_index"], json::parse("[0, 0, 0, 1, 1, 1, 1]"));
  EXPECT_FLOAT_EQ(data["values"]["timestamp"][6].get<float>(), 0.15f);
  EXPECT_EQ(data["values"]["action"][4], json::parse("[11.0, -1.0]"));
  EXPECT_FLOAT_EQ(data["values"]["observation.gift.affordance_tokens"][3][1][0].get<float>(),
                  100.2f);
  EXPECT_EQ(data["values"]["next.done"],
            json::parse("[false, false, true, false, false, false, true]"));
  const json& episodes = got["episodes"];
  EXPECT_EQ(episodes["types"]["tasks"], "list<element: string>");
  EXPECT_EQ(episodes["values"]["episode_index"], json::parse("[0, 1]"));
  EXPECT_EQ(episodes["values"]["tasks"],
            json::parse(R"([["lift the cube"], ["open the drawer"]])"));
  EXPECT_EQ(episodes["values"]["dataset_from_index"], json::parse("[0, 3]"));
  EXPECT_EQ(episodes["values"]["dataset_to_index"], json::parse("[3, 7]"));
  EXPECT_EQ(episodes["values"]["length"], json::parse("[3, 4]"));
  const json& tasks = got["tasks"];
  EXPECT_EQ(tasks["values"]["task"], json::parse(R"(["lift the cube", "open the drawer"])"));
  EXPECT_EQ(tasks["values"]["task_index"], json::parse("[0, 1]"));
  ASSERT_TRUE(tasks["pandas"].is_object());
  EXPECT_EQ(tasks["pandas"]["index_columns"], json::parse(R"(["task"])"));
}

TEST(LeRobotDataset, BadInputsNameTheFieldAndWriteNothing) {
  TempDir dir;
  const auto expect_refused = [&](const LeRobotDataset& d, const std::string& words) {
    const fs::path root = dir.path() / "ds";
    const Status s = WriteLeRobotDataset(d, root);
    ASSERT_FALSE(s.ok()) << words;
    EXPECT_NE(s.message().find(words), std::string::npos) << s.message();
    EXPECT_FALSE(fs::exists(root));
    EXPECT_TRUE(fs::is_empty(dir.path())) << "left behind in " << dir.path();
  };
  LeRobotDataset no_fps = SampleDataset();
  no_fps.fps = 0;
  expect_refused(no_fps, "fps");
  LeRobotDataset slash = SampleDataset();
  slash.features[0].name = "gift/action";
  expect_refused(slash, "feature 'gift/action': '/' in its name");
  LeRobotDataset reserved = SampleDataset();
  reserved.features[2].name = "index";
  expect_refused(reserved, "feature 'index': named twice, or as one of LeRobot's default features");
  LeRobotDataset short_episode = SampleDataset();
  short_episode.episodes[1].columns[0].float32_values.resize(6);
  expect_refused(short_episode, "episode 1, feature 'action': 6 values for 4 frames of 2");
  LeRobotDataset wrong_shape = SampleDataset();
  wrong_shape.episodes[0].columns[1].shape = {40};
  expect_refused(wrong_shape, "episode 0, feature 'observation.gift.affordance_tokens'");
  LeRobotDataset mixed = SampleDataset();
  mixed.episodes[1].columns[2].int64_values = {1};
  expect_refused(mixed, "episode 1, feature 'next.done': values given for a type other");
  LeRobotDataset none = SampleDataset();
  none.episodes.clear();
  expect_refused(none, "no episodes");
  LeRobotDataset huge_shape = SampleDataset();
  huge_shape.features[1].shape = {int64_t{1} << 40, int64_t{1} << 40};
  expect_refused(huge_shape, "feature 'observation.gift.affordance_tokens': a dimension");
  LeRobotDataset huge_fps = SampleDataset();
  huge_fps.fps = 1e30;
  expect_refused(huge_fps, "fps");
  // A missing parent folder is not made.
  const Status no_parent = WriteLeRobotDataset(SampleDataset(), dir.path() / "a" / "ds");
  ASSERT_FALSE(no_parent.ok());
  EXPECT_EQ(no_parent.code(), StatusCode::kNotFound);
  EXPECT_TRUE(fs::is_empty(dir.path()));
  // A full disk half-way: nothing at the target, no staging folder left.
  rlimit old{};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = old;
  small.rlim_cur = 1024;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  LeRobotDataset big = SampleDataset();
  const Status s = WriteLeRobotDataset(big, dir.path() / "ds");
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kIoError) << s.message();
  EXPECT_FALSE(fs::exists(dir.path() / "ds"));
  EXPECT_TRUE(fs::is_empty(dir.path()));
  // A trailing '/' names the same folder.
  ASSERT_TRUE(WriteLeRobotDataset(SampleDataset(), dir.path().string() + "/slash/").ok());
  EXPECT_TRUE(fs::exists(dir.path() / "slash" / "meta" / "info.json"));
  fs::remove_all(dir.path() / "slash");
  // An existing target is left alone.
  fs::create_directories(dir.path() / "ds");
  WriteText(dir.path() / "ds" / "keep", "x");
  const Status exists = WriteLeRobotDataset(SampleDataset(), dir.path() / "ds");
  ASSERT_FALSE(exists.ok());
  EXPECT_NE(exists.message().find("already exists"), std::string::npos);
  EXPECT_EQ(ReadText(dir.path() / "ds" / "keep"), "x");
}

TEST(LeRobotDataset, StatsOfEveryNumericFeaturePerEpisodeAndOverTheDataset) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  ASSERT_TRUE(WriteLeRobotDataset(SampleDataset(), root).ok());
  const json stats = json::parse(ReadText(root / "meta/stats.json"));
  for (const char* f : {"action", "observation.gift.affordance_tokens", "next.done", "timestamp",
                        "frame_index", "episode_index", "index", "task_index"}) {
    ASSERT_TRUE(stats.contains(f)) << f;
    EXPECT_EQ(stats[f]["count"], json::parse("[7]")) << f;
  }
  // frame_index: 0 1 2 | 0 1 2 3; the (2, 20) tokens reduce to 20 entries.
  EXPECT_EQ(stats["frame_index"]["max"], json::parse("[3.0]"));
  EXPECT_NEAR(stats["frame_index"]["mean"][0].get<double>(), 9.0 / 7, 1e-12);
  EXPECT_EQ(stats["observation.gift.affordance_tokens"]["mean"].size(), 20u);
  EXPECT_NEAR(stats["next.done"]["mean"][0].get<double>(), 2.0 / 7, 1e-12);
  auto table = ReadParquet(root / "meta/episodes/chunk-000/file-000.parquet");
  ASSERT_TRUE(table.ok()) << table.status().message();
  const Column* max = nullptr;
  const Column* count = nullptr;
  for (const Column& c : table->columns) {
    if (c.name == "stats/frame_index/max") max = &c;
    if (c.name == "stats/frame_index/count") count = &c;
  }
  ASSERT_NE(max, nullptr);
  ASSERT_NE(count, nullptr);
  EXPECT_EQ(max->float64_values, (std::vector<double>{2, 3}));
  EXPECT_EQ(count->int64_values, (std::vector<int64_t>{3, 4}));
}

TEST(LeRobotDataset, ReplaceSwapsADatasetAndRefusesAnythingElse) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  ASSERT_TRUE(WriteLeRobotDataset(SampleDataset(), root).ok());
  LeRobotDataset changed = SampleDataset();
  changed.episodes[0].task = "stack the cubes";
  const Status refused = WriteLeRobotDataset(changed, root);
  EXPECT_FALSE(refused.ok());
  EXPECT_NE(refused.message().find("already exists"), std::string::npos) << refused.message();
  const Status replaced = WriteLeRobotDataset(changed, root, {.replace = true});
  ASSERT_TRUE(replaced.ok()) << replaced.message();
  auto tasks = ReadParquet(root / "meta/tasks.parquet");
  ASSERT_TRUE(tasks.ok());
  EXPECT_EQ(tasks->columns[1].string_values,
            (std::vector<std::string>{"stack the cubes", "open the drawer"}));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1)
      << "the old dataset or a staging folder was left in " << dir.path();
  const fs::path other = dir.path() / "notes";
  fs::create_directory(other);
  WriteText(other / "a.txt", "mine");
  const Status not_dataset = WriteLeRobotDataset(changed, other, {.replace = true});
  EXPECT_FALSE(not_dataset.ok());
  EXPECT_NE(not_dataset.message().find("not a LeRobot dataset"), std::string::npos);
  EXPECT_EQ(ReadText(other / "a.txt"), "mine");
}

// The sample dataset with one 4x2 video: episode 0 all (10, 20, 30), episode 1 all (200, 100, 0).
LeRobotDataset WithVideo() {
  LeRobotDataset d = SampleDataset();
  d.videos = {{.name = "observation.images.cam", .width = 4, .height = 2}};
  d.video_frames = [](size_t e, size_t) -> StatusOr<std::vector<uint8_t>> {
    const std::array<uint8_t, 3> rgb =
        e == 0 ? std::array<uint8_t, 3>{10, 20, 30} : std::array<uint8_t, 3>{200, 100, 0};
    std::vector<uint8_t> frames;
    for (int i = 0; i < (e == 0 ? 3 : 4) * 8; ++i)
      frames.insert(frames.end(), rgb.begin(), rgb.end());
    return frames;
  };
  return d;
}

TEST(LeRobotDataset, WritesVideosWithTheirPlaceInTheFileAndPerChannelStats) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  const Status s = WriteLeRobotDataset(WithVideo(), root);
  ASSERT_TRUE(s.ok()) << s.message();
  const json info = json::parse(ReadText(root / "meta/info.json"));
  EXPECT_EQ(info["video_path"],
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4");
  const json& cam = info["features"]["observation.images.cam"];
  EXPECT_EQ(cam["dtype"], "video");
  EXPECT_EQ(cam["shape"], json::parse("[2, 4, 3]"));
  EXPECT_EQ(cam["info"]["video.codec"], "h264");
  const json stats = json::parse(ReadText(root / "meta/stats.json"));
  const json& mean = stats["observation.images.cam"]["mean"];
  ASSERT_EQ(mean.size(), 3u);  // (3, 1, 1)
  EXPECT_NEAR(mean[0][0][0].get<double>(), (3 * 10 + 4 * 200) / 7.0 / 255, 1e-12);
  EXPECT_NEAR(mean[2][0][0].get<double>(), 3 * 30 / 7.0 / 255, 1e-12);
  EXPECT_EQ(stats["observation.images.cam"]["count"], json::parse("[7]"));
  const fs::path script = dir.path() / "read.py";
  WriteText(script, R"(import json, sys
import av
import pyarrow.parquet as pq
root = sys.argv[1]
t = pq.read_table(root + "/meta/episodes/chunk-000/file-000.parquet").to_pydict()
with av.open(root + "/videos/observation.images.cam/chunk-000/file-000.mp4") as c:
    frames = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")[0, 0].tolist())
              for f in c.decode(video=0)]
print(json.dumps({"from": t["videos/observation.images.cam/from_timestamp"],
                  "to": t["videos/observation.images.cam/to_timestamp"],
                  "q50": t["stats/observation.images.cam/q50"], "frames": frames}))
)");
  const auto r = RunCommand({ProjectPython(), script.string(), root.string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json got = json::parse(r.out);
  EXPECT_EQ(got["from"], json::parse("[0.0, 0.15]"));
  EXPECT_EQ(got["to"], json::parse("[0.15, 0.35]"));
  EXPECT_NEAR(got["q50"][1][0][0][0].get<double>(), 200 / 255.0, 1e-12);  // episode 1, red
  ASSERT_EQ(got["frames"].size(), 7u);
  EXPECT_NEAR(got["frames"][6][0].get<double>(), 0.3, 1e-9);
  for (int k = 0; k < 7; ++k) {
    const int want = k < 3 ? 10 : 200;
    EXPECT_NEAR(got["frames"][k][1][0].get<int>(), want, 6) << "frame " << k;
  }
}

TEST(LeRobotDataset, BadVideosNameTheVideoAndWriteNothing) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  LeRobotDataset odd = WithVideo();
  odd.videos[0].width = 5;
  Status s = WriteLeRobotDataset(odd, root);
  EXPECT_NE(s.message().find("video 'observation.images.cam': 5x2 is not an even size"),
            std::string::npos)
      << s.message();
  LeRobotDataset short_frames = WithVideo();
  short_frames.video_frames = [](size_t, size_t) -> StatusOr<std::vector<uint8_t>> {
    return std::vector<uint8_t>(10);
  };
  s = WriteLeRobotDataset(short_frames, root);
  EXPECT_NE(s.message().find("video 'observation.images.cam', episode 0: 10 bytes"),
            std::string::npos)
      << s.message();
  LeRobotDataset failing = WithVideo();
  failing.video_frames = [](size_t, size_t) -> StatusOr<std::vector<uint8_t>> {
    return NotFound("views.safetensors: no such file");
  };
  s = WriteLeRobotDataset(failing, root);
  EXPECT_NE(s.message().find("views.safetensors: no such file"), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(root));
  EXPECT_TRUE(fs::is_empty(dir.path())) << "left behind in " << dir.path();
}

TEST(LeRobotDataset, ColumnsHandedOverPerEpisodeAndSplitDataFiles) {
  TempDir dir;
  const LeRobotDataset given = SampleDataset();
  LeRobotDataset lazy = given;
  for (EpisodeData& ep : lazy.episodes) ep.columns.clear();
  lazy.episode_columns = [&given](size_t e) -> StatusOr<std::vector<Column>> {
    return given.episodes[e].columns;
  };
  lazy.data_file_size_mb = 0;  // one file per episode
  const fs::path root = dir.path() / "ds";
  const Status s = WriteLeRobotDataset(lazy, root);
  ASSERT_TRUE(s.ok()) << s.message();
  auto first = ReadParquet(root / "data/chunk-000/file-000.parquet");
  auto second = ReadParquet(root / "data/chunk-000/file-001.parquet");
  ASSERT_TRUE(first.ok() && second.ok());
  EXPECT_EQ(first->RowCount(), 3);
  EXPECT_EQ(second->RowCount(), 4);
  auto episodes = ReadParquet(root / "meta/episodes/chunk-000/file-000.parquet");
  ASSERT_TRUE(episodes.ok());
  for (const Column& c : episodes->columns) {
    if (c.name == "data/file_index") {
      EXPECT_EQ(c.int64_values, (std::vector<int64_t>{0, 1}));
    }
  }
  EXPECT_EQ(json::parse(ReadText(root / "meta/info.json"))["data_files_size_in_mb"], 0);
  // The default limit keeps both episodes in one file.
  const fs::path together = dir.path() / "together";
  ASSERT_TRUE(WriteLeRobotDataset(given, together).ok());
  EXPECT_FALSE(fs::exists(together / "data/chunk-000/file-001.parquet"));
}

TEST(LeRobotDataset, AnEpisodeHandedOverWrongOrFailingWritesNothing) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  const LeRobotDataset given = SampleDataset();
  LeRobotDataset lazy = given;
  lazy.episode_columns = [&given](size_t e) -> StatusOr<std::vector<Column>> {
    std::vector<Column> columns = given.episodes[e].columns;
    if (e == 1) columns[0].float32_values.pop_back();
    return columns;
  };
  Status s = WriteLeRobotDataset(lazy, root);
  EXPECT_NE(s.message().find("episode 1, feature 'action': 7 values for 4 frames of 2"),
            std::string::npos)
      << s.message();
  lazy.episode_columns = [](size_t) -> StatusOr<std::vector<Column>> {
    return IoError("cache.safetensors: truncated");
  };
  s = WriteLeRobotDataset(lazy, root);
  EXPECT_NE(s.message().find("cache.safetensors: truncated"), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(root));
  EXPECT_TRUE(fs::is_empty(dir.path())) << "left behind in " << dir.path();
}

// Per-channel video stats from histograms: exact (a constant channel has std 0), quantiles as
// numpy's 'linear' method gives them.
TEST(LeRobotDataset, ChannelStatsAreExact) {
  std::array<std::array<int64_t, 256>, 3> h{};
  h[0][200] = 5;
  h[1][0] = 2;
  h[1][255] = 2;
  for (int v : {10, 20, 30, 40}) h[2][static_cast<size_t>(v)] = 1;
  const FeatureStats s = ChannelStats(h, 5);
  EXPECT_EQ(s.count, 5);
  EXPECT_EQ(s.std[0], 0.0);
  EXPECT_EQ(s.mean[0], 200 / 255.0);
  EXPECT_DOUBLE_EQ(s.mean[1], 0.5);
  EXPECT_DOUBLE_EQ(s.std[1], 0.5);
  EXPECT_DOUBLE_EQ(s.q50[2], 25 / 255.0);  // numpy.quantile([10, 20, 30, 40], 0.5)
  EXPECT_DOUBLE_EQ(s.q10[2], 13 / 255.0);  // position 0.3: 10 + 0.3 * 10
  EXPECT_DOUBLE_EQ(s.min[2], 10 / 255.0);
  EXPECT_DOUBLE_EQ(s.max[2], 40 / 255.0);
}

TEST(LeRobotDataset, VideoFilesSplitByEpisodeAtTheirSizeLimit) {
  TempDir dir;
  const fs::path root = dir.path() / "ds";
  LeRobotDataset d = WithVideo();
  d.video_file_size_mb = 0;  // one file per episode
  ASSERT_TRUE(WriteLeRobotDataset(d, root).ok());
  const fs::path videos = root / "videos/observation.images.cam/chunk-000";
  EXPECT_TRUE(fs::exists(videos / "file-000.mp4"));
  EXPECT_TRUE(fs::exists(videos / "file-001.mp4"));
  auto episodes = ReadParquet(root / "meta/episodes/chunk-000/file-000.parquet");
  ASSERT_TRUE(episodes.ok());
  for (const Column& c : episodes->columns) {
    if (c.name == "videos/observation.images.cam/file_index") {
      EXPECT_EQ(c.int64_values, (std::vector<int64_t>{0, 1}));
    }
    if (c.name == "videos/observation.images.cam/from_timestamp") {
      EXPECT_EQ(c.float64_values, (std::vector<double>{0.0, 0.0}));  // each at its file's start
    }
    if (c.name == "videos/observation.images.cam/to_timestamp") {
      EXPECT_EQ(c.float64_values, (std::vector<double>{0.15, 0.2}));
    }
  }
  EXPECT_EQ(json::parse(ReadText(root / "meta/info.json"))["video_files_size_in_mb"], 0);
}

}  // namespace
}  // namespace giftprep::lerobot_export

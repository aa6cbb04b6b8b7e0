// BuildWorkspaceExport on the artifacts of a real sample-world build (one LIBERO task, one RGB-D
// recording), and on copies of them made wrong one way at a time: each is refused with a message
// naming the file and the field.
#include "stages/lerobot_export/workspace_export.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "tests/support/process.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using giftprep::testing::BinaryPath;
using giftprep::testing::CommandResult;
using giftprep::testing::ReadText;
using giftprep::testing::RunCommand;
using giftprep::testing::TempDir;
using giftprep::testing::WriteText;
using nlohmann::json;

class WorkspaceExportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    const fs::path world = dir_->path() / "world";
    CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), world.string(),
                                    "--tasks", "pick_place", "--demos", "2", "--rgbd-demos", "1"});
    ASSERT_EQ(gen.exit_code, 0) << gen.out << gen.err;
    const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
    fs::copy_file(fs::path(src ? src : ".") / "samples" / "configs" / "sample_world.yaml",
                  world / "giftprep.yaml");
    CommandResult made = RunCommand({BinaryPath("giftprep").string(), "-w", world.string(), "make",
                                     "cache_index", "--progress", "plain"});
    ASSERT_EQ(made.exit_code, 0) << made.out << made.err;
    out_ = world / "out";
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }

  // The inputs of one episode, copied into a folder of its own so that a test can spoil them.
  ExportEpisode Copy(const std::string& id, const std::string& stage, const std::string& name) {
    const fs::path to = scratch_.path() / name;
    fs::create_directories(to);
    for (const char* f : {"episode.json", "frames.safetensors", "views.safetensors"}) {
      fs::copy_file(out_ / stage / id / f, to / f);
    }
    const json index = json::parse(ReadText(out_ / "cache" / "index.json"));
    for (const json& e : index["episodes"]) {
      if (e["episode_id"] == id)
        fs::copy_file(out_ / "cache" / e["path"].get<std::string>(), to / "cache.safetensors");
    }
    ExportEpisode ep{.episode_id = id,
                     .episode_doc = to / "episode.json",
                     .frames = to / "frames.safetensors",
                     .cache_file = to / "cache.safetensors"};
    if (fs::exists(out_ / "object_poses" / id / "poses.safetensors")) {
      fs::copy_file(out_ / "object_poses" / id / "poses.safetensors", to / "poses.safetensors");
      ep.poses = to / "poses.safetensors";
    }
    return ep;
  }
  ExportEpisode Sim(const std::string& name, int demo = 0) {
    return Copy("libero/pick_place/demo_" + std::to_string(demo), "replay", name);
  }

  // Overwrites the first bytes of tensor `name` of a safetensors file with `bytes`.
  static void Spoil(const fs::path& file, const std::string& name, const void* bytes, size_t n) {
    auto opened = SafetensorsFile::Open(file);
    ASSERT_TRUE(opened.ok()) << opened.status().message();
    const size_t offset = [&] {
      std::string text = ReadText(file);
      uint64_t header = 0;
      std::memcpy(&header, text.data(), 8);
      return 8 + header + opened->entries().at(name).begin;
    }();
    std::string text = ReadText(file);
    std::memcpy(text.data() + offset, bytes, n);
    WriteText(file, text);
  }

  static void ExpectRefused(const std::vector<ExportEpisode>& episodes,
                            const std::vector<std::string>& words) {
    auto built = BuildWorkspaceExport(episodes);
    ASSERT_FALSE(built.ok());
    for (const std::string& w : words) {
      EXPECT_NE(built.status().message().find(w), std::string::npos)
          << "'" << w << "' missing from: " << built.status().message();
    }
  }

  // The columns of episode e, as the writer asks for them.
  static StatusOr<std::vector<Column>> Columns(const WorkspaceExport& x, size_t e) {
    return x.dataset.episode_columns(e);
  }

  static TempDir* dir_;
  static fs::path out_;
  TempDir scratch_;
};

TempDir* WorkspaceExportTest::dir_ = nullptr;
fs::path WorkspaceExportTest::out_;

TEST_F(WorkspaceExportTest, FeaturesOfASimulationEpisodeAndARecording) {
  auto sim = BuildWorkspaceExport({Sim("a"), Sim("b", 1)});
  ASSERT_TRUE(sim.ok()) << sim.status().message();
  std::vector<std::string> names;
  for (const FeatureSpec& f : sim->dataset.features) names.push_back(f.name);
  EXPECT_EQ(names, (std::vector<std::string>{kStateFeature, kActionFeature, kGoalMaskFeature,
                                             kTokensFeature, kTokensValidFeature, kGeometryFeature,
                                             kGeometryValidFeature, kObjectPoseFeature,
                                             kObjectPoseValidFeature}));
  ASSERT_EQ(sim->dataset.videos.size(), 2u);  // agentview, robot0_eye_in_hand
  EXPECT_EQ(sim->dataset.videos[0].name, "observation.images.agentview");
  auto columns = Columns(*sim, 1);
  ASSERT_TRUE(columns.ok()) << columns.status().message();
  EXPECT_EQ(columns->size(), names.size());
  auto frames = sim->dataset.video_frames(1, 0);
  ASSERT_TRUE(frames.ok()) << frames.status().message();
  EXPECT_EQ(frames->size(), static_cast<size_t>(sim->dataset.episodes[1].length) * 128 * 128 * 3);
  auto real = BuildWorkspaceExport({Copy("real/demo_0", "ingest", "r")}, {.videos = false});
  ASSERT_TRUE(real.ok()) << real.status().message();
  EXPECT_TRUE(real->dataset.videos.empty());
  ASSERT_EQ(real->notes.size(), 1u);
  EXPECT_NE(real->notes[0].find("action: not exported"), std::string::npos);
}

TEST_F(WorkspaceExportTest, ANonFiniteTokenOrFeatureNamesTheCacheFileTensorAndFrame) {
  ExportEpisode bad = Sim("a");
  const float nan = std::nanf("");
  Spoil(bad.cache_file, "affordance/tokens", &nan, sizeof(nan));
  auto built = BuildWorkspaceExport({bad});
  ASSERT_TRUE(built.ok());  // found when the columns are read, before any file is written
  auto columns = Columns(*built, 0);
  ASSERT_FALSE(columns.ok());
  EXPECT_NE(columns.status().message().find(bad.cache_file.string() +
                                            ": affordance/tokens of frame 0 is not finite"),
            std::string::npos)
      << columns.status().message();
  ExportEpisode inf = Sim("b");
  const uint16_t half_inf = 0x7C00;
  Spoil(inf.cache_file, "geometry/features", &half_inf, sizeof(half_inf));
  columns = Columns(*BuildWorkspaceExport({inf}), 0);
  ASSERT_FALSE(columns.ok());
  EXPECT_NE(columns.status().message().find("geometry/features of frame 0 is not finite"),
            std::string::npos)
      << columns.status().message();
}

TEST_F(WorkspaceExportTest, EpisodesThatDisagreeOrLackWhatTheyNeedAreRefused) {
  // Another camera set: the field is named.
  ExportEpisode other = Sim("b", 1);
  json doc = json::parse(ReadText(other.episode_doc));
  doc["cameras"][1]["name"] = "frontview";
  WriteText(other.episode_doc, doc.dump());
  ExpectRefused({Sim("a"), other}, {"libero/pick_place/demo_1", "cameras", "differs"});
  // A recording whose object poses are not on record.
  ExportEpisode real = Copy("real/demo_0", "ingest", "r");
  real.poses.clear();
  ExpectRefused({real}, {"real/demo_0", "object_poses", "poses.safetensors"});
  // A cache file older than its episode.
  ExportEpisode stale = Sim("c");
  json shorter = json::parse(ReadText(stale.episode_doc));
  shorter["filters"]["kept_frames"] = shorter["filters"]["kept_frames"].get<int>() - 1;
  WriteText(stale.episode_doc, shorter.dump());
  ExpectRefused({stale}, {"cache.safetensors", "run make"});
  ExpectRefused({}, {"no built episode"});
}

TEST_F(WorkspaceExportTest, AnActionTensorOfTheWrongRankIsAnErrorNotANote) {
  ExportEpisode bad = Sim("a");
  auto frames = SafetensorsFile::Open(bad.frames);
  ASSERT_TRUE(frames.ok());
  // Rewrite frames.safetensors with `action` as [T, 7, 1].
  std::vector<TensorView> views;
  std::vector<std::vector<std::byte>> keep;
  for (const auto& [name, entry] : frames->entries()) {
    auto bytes = frames->Bytes(name, entry.dtype);
    ASSERT_TRUE(bytes.ok());
    keep.emplace_back(bytes->begin(), bytes->end());
    std::vector<int64_t> shape = entry.shape;
    if (name == "action") shape.push_back(1);
    views.push_back({name, entry.dtype, shape, keep.back().data(), keep.back().size()});
  }
  const fs::path respoiled = bad.frames.parent_path() / "frames2.safetensors";
  ASSERT_TRUE(WriteSafetensors(respoiled, views, frames->metadata()).ok());
  fs::rename(respoiled, bad.frames);
  ExpectRefused({bad}, {bad.frames.string(), "action has shape [", ",7,1]"});
}

}  // namespace
}  // namespace giftprep::lerobot_export

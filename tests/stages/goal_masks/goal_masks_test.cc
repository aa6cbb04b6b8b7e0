// goal_masks: area downsampling against a reference computation, and the stage
// on the generated samples against the generator's goal masks.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "stages/goal_masks/area_downsample.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Reference: adaptive average pooling written from its definition with floating-point bin edges
// (start = floor(i·H/h), end = ceil((i+1)·H/h)), averaging in double.
std::vector<double> ReferencePool(const std::vector<uint8_t>& m, int H, int W, int h, int w) {
  std::vector<double> out(static_cast<size_t>(h) * w);
  for (int i = 0; i < h; ++i) {
    const int y0 = static_cast<int>(std::floor(static_cast<double>(i) * H / h));
    const int y1 = static_cast<int>(std::ceil(static_cast<double>(i + 1) * H / h));
    for (int j = 0; j < w; ++j) {
      const int x0 = static_cast<int>(std::floor(static_cast<double>(j) * W / w));
      const int x1 = static_cast<int>(std::ceil(static_cast<double>(j + 1) * W / w));
      double sum = 0;
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) sum += m[static_cast<size_t>(y) * W + x] ? 1.0 : 0.0;
      out[static_cast<size_t>(i) * w + j] = sum / ((y1 - y0) * (x1 - x0));
    }
  }
  return out;
}

TEST(AreaDownsample, HandExample) {
  // 4x4 -> 2x2: each cell is a 2x2 block mean.
  const std::vector<uint8_t> m = {1, 1, 0, 0,  //
                                  1, 0, 0, 0,  //
                                  0, 0, 1, 1,  //
                                  0, 0, 1, 1};
  const auto f = goal_masks::AreaFractions(m.data(), 4, 4, 2, 2);
  EXPECT_EQ(f, (std::vector<float>{0.75f, 0.0f, 0.0f, 1.0f}));
  EXPECT_EQ(goal_masks::SoftU8(0.75f), 191);  // round(191.25)
  EXPECT_EQ(goal_masks::SoftU8(0.5f), 128);   // halves round away from zero
  EXPECT_EQ(goal_masks::SoftU8(1.0f), 255);
  // 5 rows -> 2: bins [0, 3) and [2, 5) overlap at row 2 (adaptive pooling).
  const std::vector<uint8_t> col = {1, 1, 1, 0, 0};
  const auto g = goal_masks::AreaFractions(col.data(), 5, 1, 2, 1);
  EXPECT_FLOAT_EQ(g[0], 1.0f);
  EXPECT_FLOAT_EQ(g[1], 1.0f / 3.0f);
}

TEST(AreaDownsample, EqualsTheReferenceOnRandomMasks) {
  std::mt19937 rng(7);
  for (auto [H, W, h, w] : std::vector<std::array<int, 4>>{{128, 128, 16, 16},
                                                           {128, 128, 8, 8},
                                                           {128, 128, 7, 7},
                                                           {96, 128, 7, 16},
                                                           {37, 53, 5, 9}}) {
    std::vector<uint8_t> m(static_cast<size_t>(H) * W);
    // Blobs, not noise, so fractions spread over [0, 1].
    std::uniform_int_distribution<int> cx(0, W - 1), cy(0, H - 1), r(2, 30);
    for (int k = 0; k < 6; ++k) {
      const int x = cx(rng), y = cy(rng), rad = r(rng);
      for (int yy = 0; yy < H; ++yy)
        for (int xx = 0; xx < W; ++xx)
          if ((xx - x) * (xx - x) + (yy - y) * (yy - y) < rad * rad)
            m[static_cast<size_t>(yy) * W + xx] = 1;
    }
    const auto got = goal_masks::AreaFractions(m.data(), H, W, h, w);
    const auto want = ReferencePool(m, H, W, h, w);
    ASSERT_EQ(got.size(), want.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_NEAR(got[i], want[i], 1e-6) << H << "x" << W << "->" << h << "x" << w << " cell " << i;
      EXPECT_EQ(goal_masks::SoftU8(got[i]), static_cast<uint8_t>(std::lround(want[i] * 255.0)));
    }
  }
}

std::vector<uint8_t> ReadNpyU8(const fs::path& p) {
  const std::string bytes = ReadText(p);
  const size_t header = static_cast<uint8_t>(bytes[8]) | (static_cast<uint8_t>(bytes[9]) << 8);
  return std::vector<uint8_t>(bytes.begin() + 10 + header, bytes.end());
}

TEST(GoalMasksStage, SampleMasksEqualTheGroundTruthAndTheGridIsTheirAreaAverage) {
  TempDir dir;
  const fs::path world = dir.path() / "world";
  CommandResult gen =
      RunCommand({BinaryPath("giftprep-samples").string(), world.string(), "--tasks",
                  "pick_place,bimanual_insert", "--demos", "2", "--no-rgbd"});
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  WriteText(world / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: libero, kind: sim_hdf5, path: libero}\n"
            "replay: {cameras: [agentview, robot0_eye_in_hand]}\n"
            "goal_masks: {grid_height: 7, grid_width: 7, binary_threshold: 0.5}\n");
  CommandResult r =
      RunCommand({BinaryPath("giftprep").string(), "-w", world.string(), "make", "goal_masks"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  int checked = 0;
  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    const json gt = json::parse(ReadText(world / "ground_truth" / (task + ".json")));
    for (const json& gd : gt["demos"]) {
      SCOPED_TRACE(task + " " + gd["name"].get<std::string>());
      const fs::path ep =
          world / "out" / "goal_masks" / "libero" / task / gd["name"].get<std::string>();
      const json meta = json::parse(ReadText(ep / "goal_masks.json"));
      EXPECT_EQ(meta["grid"], json({7, 7}));
      EXPECT_EQ(meta["binary_threshold"], 0.5);
      auto file = SafetensorsFile::Open(ep / "goal_masks.safetensors");
      ASSERT_TRUE(file.ok()) << file.status().message();
      const int T = gd["num_frames"];
      for (size_t v = 0; v < 2; ++v) {
        const json& cam = gd["cameras"][v];
        const std::string name = cam["name"];
        const int H = cam["height"], W = cam["width"];
        const auto truth =
            ReadNpyU8(world / "ground_truth" / cam["goal_mask_file"].get<std::string>());
        auto full = file->Read<uint8_t>(name + "/full", {T, H, W});
        auto grid = file->Read<uint8_t>(name + "/grid", {T, 7, 7});
        auto binary = file->Read<uint8_t>(name + "/grid_binary", {T, 7, 7});
        ASSERT_TRUE(full.ok() && grid.ok() && binary.ok()) << full.status().message();
        EXPECT_EQ(*full, truth) << name;
        for (int t = 0; t < T; t += 5) {
          const std::vector<uint8_t> frame(truth.begin() + static_cast<size_t>(t) * H * W,
                                           truth.begin() + static_cast<size_t>(t + 1) * H * W);
          const auto want = ReferencePool(frame, H, W, 7, 7);
          for (size_t c = 0; c < want.size(); ++c) {
            EXPECT_EQ((*grid)[static_cast<size_t>(t) * 49 + c], std::lround(want[c] * 255.0));
            EXPECT_EQ((*binary)[static_cast<size_t>(t) * 49 + c], want[c] >= 0.5 ? 1 : 0);
          }
        }
        ++checked;
      }
    }
  }
  EXPECT_EQ(checked, 8);
  // A grid finer than the image is refused with the field named.
  WriteText(world / "giftprep.yaml",
            "version: 1\n"
            "sources:\n"
            "  - {name: libero, kind: sim_hdf5, path: libero}\n"
            "replay: {cameras: [agentview, robot0_eye_in_hand]}\n"
            "goal_masks: {grid_height: 200, grid_width: 7}\n");
  CommandResult fine = RunCommand({BinaryPath("giftprep").string(), "-w", world.string(), "make",
                                   "goal_masks", "-e", "libero/pick_place/demo_0"});
  EXPECT_EQ(fine.exit_code, 1);
  EXPECT_NE((fine.out + fine.err).find("goal_masks.grid_height/grid_width: 200x7"),
            std::string::npos)
      << fine.out << fine.err;
}

}  // namespace
}  // namespace giftprep::testing

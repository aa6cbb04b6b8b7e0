// Feature resampling and half-precision storage: hand examples, a double-precision
// reference written from the definitions, validity propagation, fp16 / bf16 conversion (every
// half value round-trips), and parity with PyTorch's F.interpolate / adaptive_avg_pool2d.
#include "stages/teacher_features/resample.h"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "pipeline/half.h"
#include "pipeline/tensor_file.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using teacher_features::ResampleMode;
using teacher_features::Resampler;

std::vector<float> RandomFeatures(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> dist(0.0f, 1.0f);
  std::vector<float> v(n);
  for (float& x : v) x = dist(rng);
  return v;
}

std::vector<float> ResampleOnce(ResampleMode mode, const std::vector<float>& in, int64_t H,
                                int64_t W, int64_t h, int64_t w, int64_t D,
                                const std::vector<uint8_t>* in_valid = nullptr,
                                std::vector<uint8_t>* out_valid = nullptr) {
  Resampler r(mode, H, W, h, w, D);
  std::vector<float> out(static_cast<size_t>(h * w * D));
  std::vector<uint8_t> valid(static_cast<size_t>(h * w));
  r.Run(in.data(), in_valid ? in_valid->data() : nullptr, out.data(), valid.data());
  if (out_valid) *out_valid = valid;
  return out;
}

// Bilinear with align_corners=True from its definition, in double.
std::vector<double> ReferenceBilinear(const std::vector<float>& in, int64_t H, int64_t W, int64_t h,
                                      int64_t w, int64_t D) {
  std::vector<double> out(static_cast<size_t>(h * w * D));
  for (int64_t i = 0; i < h; ++i) {
    const double sy = h > 1 ? static_cast<double>(i) * (H - 1) / (h - 1) : 0;
    const auto y0 = static_cast<int64_t>(std::floor(sy));
    const int64_t y1 = std::min(y0 + 1, H - 1);
    const double fy = sy - y0;
    for (int64_t j = 0; j < w; ++j) {
      const double sx = w > 1 ? static_cast<double>(j) * (W - 1) / (w - 1) : 0;
      const auto x0 = static_cast<int64_t>(std::floor(sx));
      const int64_t x1 = std::min(x0 + 1, W - 1);
      const double fx = sx - x0;
      for (int64_t d = 0; d < D; ++d) {
        auto at = [&](int64_t y, int64_t x) {
          return static_cast<double>(in[(y * W + x) * D + d]);
        };
        out[(i * w + j) * D + d] = (1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x1)) +
                                   fy * ((1 - fx) * at(y1, x0) + fx * at(y1, x1));
      }
    }
  }
  return out;
}

std::vector<double> ReferenceArea(const std::vector<float>& in, int64_t H, int64_t W, int64_t h,
                                  int64_t w, int64_t D) {
  std::vector<double> out(static_cast<size_t>(h * w * D));
  for (int64_t i = 0; i < h; ++i) {
    const auto y0 = static_cast<int64_t>(std::floor(static_cast<double>(i) * H / h));
    const auto y1 = static_cast<int64_t>(std::ceil(static_cast<double>(i + 1) * H / h));
    for (int64_t j = 0; j < w; ++j) {
      const auto x0 = static_cast<int64_t>(std::floor(static_cast<double>(j) * W / w));
      const auto x1 = static_cast<int64_t>(std::ceil(static_cast<double>(j + 1) * W / w));
      for (int64_t d = 0; d < D; ++d) {
        double sum = 0;
        for (int64_t y = y0; y < y1; ++y)
          for (int64_t x = x0; x < x1; ++x) sum += in[(y * W + x) * D + d];
        out[(i * w + j) * D + d] = sum / static_cast<double>((y1 - y0) * (x1 - x0));
      }
    }
  }
  return out;
}

TEST(Resample, BilinearHandExample) {
  // 2x2 -> 3x3 with align_corners: corners kept, the centre is the mean of all four.
  const std::vector<float> in = {0, 10, 20, 30};  // D = 1
  const auto out = ResampleOnce(ResampleMode::kBilinearAlignCorners, in, 2, 2, 3, 3, 1);
  EXPECT_EQ(out, (std::vector<float>{0, 5, 10, 10, 15, 20, 20, 25, 30}));
  // A 1x1 output reads the top-left patch (scale 0), as torch does.
  EXPECT_EQ(ResampleOnce(ResampleMode::kBilinearAlignCorners, in, 2, 2, 1, 1, 1),
            std::vector<float>{0});
}

TEST(Resample, AreaHandExample) {
  // 3 columns -> 2: bins [0, 2) and [1, 3) overlap (adaptive pooling).
  const std::vector<float> in = {1, 2, 4};
  EXPECT_EQ(ResampleOnce(ResampleMode::kArea, in, 1, 3, 1, 2, 1), (std::vector<float>{1.5f, 3.0f}));
}

TEST(Resample, EqualsTheDefinitionsInDouble) {
  for (auto [H, W, h, w] : std::vector<std::array<int64_t, 4>>{{37, 37, 16, 16},
                                                               {37, 37, 8, 8},
                                                               {37, 37, 7, 7},
                                                               {16, 16, 37, 37},
                                                               {5, 9, 16, 3},
                                                               {37, 37, 37, 37}}) {
    const int64_t D = 7;
    const auto in = RandomFeatures(static_cast<size_t>(H * W * D), 3);
    for (ResampleMode mode : {ResampleMode::kBilinearAlignCorners, ResampleMode::kArea}) {
      if (mode == ResampleMode::kArea && (h > H || w > W)) continue;
      const auto got = ResampleOnce(mode, in, H, W, h, w, D);
      const auto want = mode == ResampleMode::kArea ? ReferenceArea(in, H, W, h, w, D)
                                                    : ReferenceBilinear(in, H, W, h, w, D);
      for (size_t i = 0; i < got.size(); ++i) {
        // fp32 source coordinates (as torch computes them) move a tap by up to ~1e-6 of a patch.
        ASSERT_NEAR(got[i], want[i], 1e-5) << H << "x" << W << "->" << h << "x" << w << " at " << i;
      }
    }
  }
  // Same size: bilinear is the identity.
  const auto in = RandomFeatures(37 * 37 * 3, 5);
  EXPECT_EQ(ResampleOnce(ResampleMode::kBilinearAlignCorners, in, 37, 37, 37, 37, 3), in);
}

TEST(Resample, ValidityCoversEveryWeightedTap) {
  const int64_t H = 5, W = 5, D = 2;
  std::vector<float> in(static_cast<size_t>(H * W * D), 1.0f);
  std::vector<uint8_t> valid(static_cast<size_t>(H * W), 1);
  valid[2 * W + 2] = 0;  // the centre patch
  std::vector<uint8_t> out_valid;
  // 5 -> 3 with align_corners samples exactly patches 0, 2, 4: only the centre output reads it.
  ResampleOnce(ResampleMode::kBilinearAlignCorners, in, H, W, 3, 3, D, &valid, &out_valid);
  EXPECT_EQ(out_valid, (std::vector<uint8_t>{1, 1, 1, 1, 0, 1, 1, 1, 1}));
  // 5 -> 4: src = i·4/3, so outputs 1 and 2 on each axis read patch 2 with non-zero weight.
  ResampleOnce(ResampleMode::kBilinearAlignCorners, in, H, W, 4, 4, D, &valid, &out_valid);
  for (int64_t y = 0; y < 4; ++y)
    for (int64_t x = 0; x < 4; ++x)
      EXPECT_EQ(out_valid[y * 4 + x], (y == 1 || y == 2) && (x == 1 || x == 2) ? 0 : 1) << y << x;
  // Area 5 -> 2: bins [0, 3) and [2, 5) both contain index 2.
  ResampleOnce(ResampleMode::kArea, in, H, W, 2, 2, D, &valid, &out_valid);
  EXPECT_EQ(out_valid, (std::vector<uint8_t>{0, 0, 0, 0}));
}

TEST(Half, KnownValuesAndRounding) {
  EXPECT_EQ(FloatToHalf(1.0f), 0x3c00);
  EXPECT_EQ(FloatToHalf(-2.0f), 0xc000);
  EXPECT_EQ(FloatToHalf(65504.0f), 0x7bff);
  EXPECT_EQ(FloatToHalf(65519.0f), 0x7bff);                // rounds down to the largest finite half
  EXPECT_EQ(FloatToHalf(65520.0f), 0x7c00);                // the tie rounds to even: inf
  EXPECT_EQ(FloatToHalf(6.103515625e-5f), 0x0400);         // smallest normal
  EXPECT_EQ(FloatToHalf(5.9604644775390625e-8f), 0x0001);  // smallest subnormal
  EXPECT_EQ(FloatToHalf(2.98023223876953125e-8f), 0x0000);  // half of it: tie to even (0)
  EXPECT_EQ(FloatToHalf(4.4703483581542969e-8f), 0x0001);   // 0.75 of it rounds up
  EXPECT_EQ(FloatToHalf(1.0f + 1.0f / 2048), 0x3c00);       // tie between 1 and 1+2^-10: even
  EXPECT_EQ(FloatToHalf(1.0f + 3.0f / 2048), 0x3c02);       // tie: even is up
  EXPECT_EQ(FloatToHalf(std::nanf("")) & 0x7c00, 0x7c00);
  EXPECT_NE(FloatToHalf(std::nanf("")) & 0x03ff, 0);
  EXPECT_EQ(FloatToHalf(-INFINITY), 0xfc00);
  EXPECT_EQ(FloatToBfloat16(1.0f), 0x3f80);
  EXPECT_EQ(FloatToBfloat16(std::bit_cast<float>(0x3f808000u)), 0x3f80);  // tie: even
  EXPECT_EQ(FloatToBfloat16(std::bit_cast<float>(0x3f818000u)), 0x3f82);
  EXPECT_EQ(Bfloat16ToFloat(FloatToBfloat16(1e20f)), std::bit_cast<float>(0x60ad0000u));
}

TEST(Half, EveryHalfRoundTrips) {
  for (uint32_t h = 0; h < 65536; ++h) {
    const auto bits = static_cast<uint16_t>(h);
    const float f = HalfToFloat(bits);
    if (std::isnan(f)) {
      EXPECT_EQ(bits & 0x7c00, 0x7c00);
      continue;
    }
    ASSERT_EQ(FloatToHalf(f), bits) << std::hex << h;
  }
}

TEST(Half, BulkConversionEqualsScalarAndReportsTheRange) {
  auto values = RandomFeatures(1003, 11);  // not a multiple of 8: the tail path runs
  for (float& v : values) v *= 3000.0f;
  values[17] = 65519.0f;
  values[500] = 1e-7f;
  values[1001] = -70000.0f;
  std::vector<uint16_t> bulk(values.size());
  const float max_abs = FloatsToHalves(values.data(), bulk.data(), values.size());
  EXPECT_EQ(max_abs, 70000.0f);
  for (size_t i = 0; i < values.size(); ++i) ASSERT_EQ(bulk[i], FloatToHalf(values[i])) << i;
  std::vector<float> back(values.size());
  HalvesToFloats(bulk.data(), back.data(), bulk.size());
  for (size_t i = 0; i < values.size(); ++i) ASSERT_EQ(back[i], HalfToFloat(bulk[i])) << i;
  values[3] = std::nanf("");
  EXPECT_TRUE(std::isnan(FloatsToHalves(values.data(), bulk.data(), values.size())));
  values[3] = 0;
  values[1002] = std::nanf("");  // in the scalar tail
  EXPECT_TRUE(std::isnan(FloatsToHalves(values.data(), bulk.data(), values.size())));
}

TEST(Resample, EqualsTorchInFp32) {
  // The teacher grid VGGT gives (37x37) to the student grids of plus odd shapes,
  // upsampling, and a width that is not a multiple of the vector size.
  struct Case {
    std::string name;
    ResampleMode mode;
    int64_t H, W, h, w, D;
  };
  const std::vector<Case> cases = {
      {"bilinear_37_16", ResampleMode::kBilinearAlignCorners, 37, 37, 16, 16, 64},
      {"bilinear_37_8", ResampleMode::kBilinearAlignCorners, 37, 37, 8, 8, 64},
      {"bilinear_37_7", ResampleMode::kBilinearAlignCorners, 37, 37, 7, 7, 33},
      {"bilinear_up_9x5_to_16x31", ResampleMode::kBilinearAlignCorners, 9, 5, 16, 31, 5},
      {"bilinear_1x1", ResampleMode::kBilinearAlignCorners, 37, 37, 1, 1, 4},
      {"area_37_16", ResampleMode::kArea, 37, 37, 16, 16, 64},
      {"area_37_8", ResampleMode::kArea, 37, 37, 8, 8, 64},
      {"area_37_7", ResampleMode::kArea, 37, 37, 7, 7, 33},
      {"area_23x41_to_6x9", ResampleMode::kArea, 23, 41, 6, 9, 3},
  };
  std::vector<std::vector<float>> buffers;
  std::vector<TensorView> views;
  nlohmann::json list = nlohmann::json::array();
  buffers.reserve(cases.size() * 2);
  uint32_t seed = 100;
  for (const Case& c : cases) {
    buffers.push_back(RandomFeatures(static_cast<size_t>(c.H * c.W * c.D), seed++));
    for (float& x : buffers.back()) x = x * 4.0f + 1.0f;
    const std::vector<float>& in = buffers.back();
    buffers.push_back(ResampleOnce(c.mode, in, c.H, c.W, c.h, c.w, c.D));
    views.push_back(MakeTensorView("in/" + c.name, buffers[buffers.size() - 2], {c.H, c.W, c.D}));
    views.push_back(MakeTensorView("out/" + c.name, buffers.back(), {c.h, c.w, c.D}));
    list.push_back({{"name", c.name},
                    {"mode", c.mode == ResampleMode::kArea ? "area" : "bilinear"},
                    {"h", c.h},
                    {"w", c.w}});
  }
  TempDir dir;
  const fs::path file = dir.path() / "cases.safetensors";
  ASSERT_TRUE(WriteSafetensors(file, views, {{"cases", list.dump()}}).ok());
  const std::string source =
      std::getenv("GIFTPREP_SOURCE_DIR") ? std::getenv("GIFTPREP_SOURCE_DIR") : ".";
  const CommandResult r =
      RunCommand({ProjectPython(), source + "/tests/stages/teacher_features/torch_parity.py",
                  file.string(), source + "/tools/python"});
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("\"failures\": []"), std::string::npos) << r.out;
  std::cout << "torch parity: " << r.out;
}

}  // namespace
}  // namespace giftprep::testing

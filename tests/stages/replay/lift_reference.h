// The robosuite Lift demo as MuJoCo 2.2.2 replayed it (tests/data/lift_mujoco222_reference.
// safetensors, made by the last giftprep build on Debian's MuJoCo 2.2.2), and the comparison of a
// replay under MuJoCo 3 with it. Shared by the replay tests that replay Lift.
#pragma once

#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/tensor_file.h"

namespace giftprep::testing::lift_reference {

inline std::filesystem::path Reference() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return std::filesystem::path(src ? src : ".") / "tests" / "data" /
         "lift_mujoco222_reference.safetensors";
}

template <class T>
inline std::vector<T> Tensor(const SafetensorsFile& f, const std::string& name) {
  auto v = f.Read<T>(name);
  EXPECT_TRUE(v.ok()) << name << ": " << v.status().message();
  return v.ok() ? *v : std::vector<T>{};
}

// The reference's instance ids of one camera: zlib of uint8 frames, each XORed with the previous.
inline std::vector<uint16_t> ReferenceInstance(const SafetensorsFile& ref, const std::string& key,
                                               size_t pixels) {
  const auto packed = Tensor<uint8_t>(ref, key);
  std::vector<uint8_t> xored(pixels);
  uLongf size = static_cast<uLongf>(pixels);
  EXPECT_EQ(uncompress(xored.data(), &size, packed.data(), static_cast<uLong>(packed.size())), Z_OK)
      << key;
  EXPECT_EQ(size, pixels) << key;
  std::vector<uint16_t> out(pixels);
  const size_t frame = 128 * 128;
  for (size_t i = 0; i < pixels; ++i) {
    out[i] = i < frame ? xored[i] : static_cast<uint16_t>(xored[i] ^ out[i - frame]);
  }
  return out;
}

// Pixels whose id differs from the reference; each must lie on a silhouette in the reference
// (a 4-neighbour there has the new id): a rasterisation tie at a triangle edge, not a change of
// geometry or of the id mapping.
inline size_t DifferingPixels(const std::vector<uint16_t>& got, const std::vector<uint16_t>& want,
                              const std::string& label) {
  EXPECT_EQ(got.size(), want.size()) << label;
  if (got.size() != want.size()) return got.size() + want.size();
  constexpr int kSide = 128;
  size_t differing = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    if (got[i] == want[i]) continue;
    ++differing;
    const int x = static_cast<int>(i % kSide), y = static_cast<int>((i / kSide) % kSide);
    const size_t base = i - static_cast<size_t>(y * kSide + x);
    bool on_edge = false;
    for (const auto& [dx, dy] :
         {std::pair{1, 0}, std::pair{-1, 0}, std::pair{0, 1}, std::pair{0, -1}}) {
      const int nx = x + dx, ny = y + dy;
      if (nx < 0 || ny < 0 || nx >= kSide || ny >= kSide) continue;
      on_edge = on_edge || want[base + static_cast<size_t>(ny * kSide + nx)] == got[i];
    }
    EXPECT_TRUE(on_edge) << label << ": pixel " << i << " became " << got[i] << " (was " << want[i]
                         << "), not next to a pixel of that id";
  }
  return differing;
}

double MaxAbsDiff(const std::vector<double>& a, const std::vector<double>& b) {
  EXPECT_EQ(a.size(), b.size());
  double worst = a.size() == b.size() ? 0.0 : INFINITY;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    worst = std::max(worst, std::abs(a[i] - b[i]));
  }
  return worst;
}

// Poses within 1e-9 (m, quaternion units) of the MuJoCo 2.2.2 replay, the same intrinsics, and the
// same instance ids but for at most a few rasterisation ties on silhouettes: MuJoCo 3 builds its
// projection differently (reversed z), so a pixel centre lying on a triangle edge to float
// precision may fall to the other side.
// `frames` / `views`: the replay's frames.safetensors and views.safetensors of `demo`.
inline void ExpectSameAsMujoco222(const SafetensorsFile& frames, const SafetensorsFile& views,
                                  const std::string& demo,
                                  const std::vector<std::string>& cameras) {
  auto ref = SafetensorsFile::Open(Reference());
  ASSERT_TRUE(ref.ok()) << ref.status().message();
  EXPECT_EQ(Tensor<int64_t>(frames, "frame_index"), Tensor<int64_t>(*ref, demo + "/frame_index"));
  for (const char* pose : {"world_from_entity", "world_from_ee"}) {
    const double diff =
        MaxAbsDiff(Tensor<double>(frames, pose), Tensor<double>(*ref, demo + "/" + pose));
    EXPECT_LE(diff, 1e-9) << demo << " " << pose;
  }
  const std::vector<std::string> ref_cameras = {"agentview", "frontview"};
  const auto intrinsics = Tensor<double>(frames, "intrinsics");
  const auto ref_intrinsics = Tensor<double>(*ref, demo + "/intrinsics");
  const size_t T = Tensor<int64_t>(frames, "frame_index").size();
  for (size_t v = 0; v < cameras.size(); ++v) {
    const std::string& cam = cameras[v];
    const size_t r = static_cast<size_t>(std::find(ref_cameras.begin(), ref_cameras.end(), cam) -
                                         ref_cameras.begin());
    ASSERT_LT(r, ref_cameras.size()) << cam;
    ASSERT_GE(intrinsics.size(), 9 * (v + 1));
    // 1e-4 px: a camera given by intrinsics has them stored as float32 by MuJoCo.
    for (size_t k = 0; k < 9; ++k) {
      EXPECT_NEAR(intrinsics[9 * v + k], ref_intrinsics[9 * r + k], 1e-4)
          << cam << " K[" << k << "]";
    }
    const auto instance = Tensor<uint16_t>(views, cam + "/instance");
    const auto want =
        ReferenceInstance(*ref, demo + "/" + cam + "/instance_xor_zlib", T * 128 * 128);
    const size_t differing = DifferingPixels(instance, want, demo + " " + cam);
    EXPECT_LE(differing, 8u) << demo << " " << cam << ": of " << want.size() << " pixels";
    std::printf("%s %s: %zu of %zu instance pixels differ from MuJoCo 2.2.2\n", demo.c_str(),
                cam.c_str(), differing, want.size());
  }
}

}  // namespace giftprep::testing::lift_reference

// D435-like depth noise: axial RMS against the formula, quantisation, and where holes and
// flying pixels may appear.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "samples/rgbd/depth_noise.h"

namespace giftprep::samples {
namespace {

constexpr int kW = 640, kH = 480;
constexpr double kF = 615.0;
const PinholeIntrinsics kK{kF, kF, kW / 2.0, kH / 2.0};

std::vector<float> Plane(double z) { return std::vector<float>(kW * kH, static_cast<float>(z)); }

DepthPixelLabel Label(const NoisyDepth& d, int u, int v) {
  return static_cast<DepthPixelLabel>(d.label[v * kW + u]);
}

// RMS of stored (quantised) depth minus truth over the central 200x200 patch, valid pixels only.
double CentralRms(const NoisyDepth& d, double z, double scale, int* valid_out = nullptr) {
  double s2 = 0;
  int n = 0;
  for (int v = kH / 2 - 100; v < kH / 2 + 100; ++v) {
    for (int u = kW / 2 - 100; u < kW / 2 + 100; ++u) {
      const uint16_t q = d.depth[v * kW + u];
      if (q == 0) continue;
      const double e = q * scale - z;
      s2 += e * e;
      ++n;
    }
  }
  if (valid_out) *valid_out = n;
  return std::sqrt(s2 / n);
}

TEST(RgbdNoise, FormulaConstants) {
  DepthNoiseOptions o;
  EXPECT_DOUBLE_EQ(o.baseline_m, 0.050);
  EXPECT_DOUBLE_EQ(o.subpixel_px, 0.08);
  // z^2 * 0.08 / (f * b): 0.25 * 0.08 / (615 * 0.05) = 0.650 mm at 0.5 m.
  EXPECT_NEAR(AxialNoiseRms(o, kF, 0.5), 0.25 * 0.08 / (615 * 0.05), 1e-12);
  EXPECT_NEAR(AxialNoiseRms(o, kF, 0.5), 0.00065, 0.00001);
}

class PlaneRms : public ::testing::TestWithParam<double> {};

TEST_P(PlaneRms, MeasuredRmsWithin20PercentOfFormula) {
  const double z = GetParam();
  DepthNoiseOptions o;  // defaults: every effect on
  auto d = ApplyDepthNoise(Plane(z), kW, kH, kK, o, 1234);
  ASSERT_TRUE(d.ok()) << d.status().message();
  int valid = 0;
  const double rms = CentralRms(*d, z, o.depth_scale_m, &valid);
  const double formula = AxialNoiseRms(o, kF, z);
  EXPECT_GT(valid, 200 * 200 * 9 / 10);
  std::printf("z %.2f m: measured RMS %.4f mm, formula %.4f mm, ratio %.3f\n", z, rms * 1e3,
              formula * 1e3, rms / formula);
  EXPECT_NEAR(rms, formula, 0.2 * formula) << "z " << z << " rms " << rms << " formula " << formula;
  // Tighter: noise and a uniform 1 mm quantisation add in quadrature.
  const double expected = std::sqrt(formula * formula + o.depth_scale_m * o.depth_scale_m / 12);
  EXPECT_NEAR(rms, expected, 0.05 * expected);
}

INSTANTIATE_TEST_SUITE_P(Depths, PlaneRms, ::testing::Values(0.5, 1.0));

TEST(RgbdNoise, QuantisationStepIsOneMillimetre) {
  DepthNoiseOptions o = DepthNoiseOptions::Clean();
  ASSERT_DOUBLE_EQ(o.depth_scale_m, 0.001);
  // Clean model: stored value = round(z / 1 mm) exactly.
  for (double z : {0.5, 0.5004, 0.5006, 0.8123, 1.0}) {
    auto d = ApplyDepthNoise(Plane(z), kW, kH, kK, o, 7);
    ASSERT_TRUE(d.ok());
    for (uint16_t q : d->depth) ASSERT_EQ(q, static_cast<uint16_t>(std::lround(z * 1000)));
  }
  // Noisy model: every stored value is a whole number of millimetres (trivially, uint16) and the
  // distinct values on a 0.5 m plane are consecutive millimetres.
  auto d = ApplyDepthNoise(Plane(0.5), kW, kH, kK, DepthNoiseOptions{}, 7);
  ASSERT_TRUE(d.ok());
  std::vector<int> hist(65536, 0);
  for (uint16_t q : d->depth)
    if (q) ++hist[q];
  int lo = 65535, hi = 0;
  for (int q = 1; q < 65536; ++q)
    if (hist[q]) lo = std::min(lo, q), hi = std::max(hi, q);
  EXPECT_LE(lo, 499);
  EXPECT_GE(hi, 501);
  for (int q = lo; q <= hi; ++q) EXPECT_GT(hist[q], 0) << "gap at " << q << " mm";
}

TEST(RgbdNoise, DeterministicForSeed) {
  DepthNoiseOptions o;
  auto a = ApplyDepthNoise(Plane(0.7), kW, kH, kK, o, 99);
  auto b = ApplyDepthNoise(Plane(0.7), kW, kH, kK, o, 99);
  auto c = ApplyDepthNoise(Plane(0.7), kW, kH, kK, o, 100);
  ASSERT_TRUE(a.ok() && b.ok() && c.ok());
  EXPECT_EQ(a->depth, b->depth);
  EXPECT_EQ(a->label, b->label);
  EXPECT_NE(a->depth, c->depth);
  // Pin the sampler (mt19937_64 is fully specified; our conversions are ours): the first draws of
  // seed 42 are the same on every standard library.
  DeterministicRng rng(42);
  const double u = rng.Uniform01();
  DeterministicRng rng2(42);
  EXPECT_EQ(u, rng2.Uniform01());
  std::mt19937_64 ref(42);
  EXPECT_EQ(u, static_cast<double>(ref() >> 11) * 0x1.0p-53);
  // Normal sampler moments.
  double s = 0, s2 = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double x = rng.Normal();
    s += x;
    s2 += x * x;
  }
  EXPECT_NEAR(s / n, 0.0, 0.01);
  EXPECT_NEAR(s2 / n, 1.0, 0.02);
}

TEST(RgbdNoise, FlatPlaneHasNoFlyingPixelsAndNoOutliers) {
  DepthNoiseOptions o;
  o.hole_blobs_per_megapixel = 0;
  auto d = ApplyDepthNoise(Plane(0.5), kW, kH, kK, o, 5);
  ASSERT_TRUE(d.ok());
  const double sigma = AxialNoiseRms(o, kF, 0.5);
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      ASSERT_EQ(Label(*d, u, v), DepthPixelLabel::kClean) << u << "," << v;
      const double e = d->depth[v * kW + u] * 0.001 - 0.5;
      ASSERT_LT(std::abs(e), 7 * sigma + 0.0005) << u << "," << v;
    }
  }
}

// Step scene: left half at z_left, right half at z_right (edge between columns 319 and 320).
std::vector<float> Step(double z_left, double z_right) {
  std::vector<float> d(kW * kH);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) d[v * kW + u] = static_cast<float>(u < kW / 2 ? z_left : z_right);
  return d;
}

TEST(RgbdNoise, FlyingPixelsOnlyNextToTheEdge) {
  DepthNoiseOptions o;
  o.hole_blobs_per_megapixel = 0;
  o.occlusion_shadow = false;  // tested separately
  const auto clean = Step(0.5, 0.8);
  auto d = ApplyDepthNoise(clean, kW, kH, kK, o, 11);
  ASSERT_TRUE(d.ok());
  int flying = 0, outliers = 0;
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const bool near_edge = u == kW / 2 - 1 || u == kW / 2;
      const DepthPixelLabel l = Label(*d, u, v);
      if (l == DepthPixelLabel::kFlying) {
        ASSERT_TRUE(near_edge) << "flying pixel at column " << u;
        ++flying;
        const double z = d->depth[v * kW + u] * 0.001;
        EXPECT_GT(z, 0.5 - 0.01);  // between the two sides (plus noise)
        EXPECT_LT(z, 0.8 + 0.02);
      } else {
        ASSERT_EQ(l, DepthPixelLabel::kClean) << u << "," << v;
      }
      // Measured outliers (> 7 sigma from the pixel's truth) only at the edge.
      const double z = clean[v * kW + u];
      const double e = d->depth[v * kW + u] * 0.001 - z;
      if (std::abs(e) > 7 * AxialNoiseRms(o, kF, z) + 0.0005) {
        ASSERT_TRUE(near_edge) << "outlier at column " << u;
        ++outliers;
      }
    }
  }
  // Probability 0.5 over 2 * 480 edge pixels.
  EXPECT_GT(flying, 380);
  EXPECT_LT(flying, 580);
  EXPECT_GT(outliers, 200);

  o.flying_pixel_probability = 0;
  auto none = ApplyDepthNoise(clean, kW, kH, kK, o, 11);
  ASSERT_TRUE(none.ok());
  for (uint8_t l : none->label) ASSERT_EQ(l, 0);
}

TEST(RgbdNoise, OcclusionShadowLeftOfANearSurface) {
  // Near surface on the right: the right imager cannot see a band of the far surface just left
  // of the edge, width f b (1/z_near - 1/z_far) = 615 * 0.05 * (2 - 1.25) = 23.06 px.
  DepthNoiseOptions o = DepthNoiseOptions::Clean();
  o.occlusion_shadow = true;
  auto d = ApplyDepthNoise(Step(0.8, 0.5), kW, kH, kK, o, 3);
  ASSERT_TRUE(d.ok());
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const bool in_band = u >= kW / 2 - 23 && u < kW / 2;
      EXPECT_EQ(Label(*d, u, v) == DepthPixelLabel::kHoleShadow, in_band) << u << "," << v;
      EXPECT_EQ(d->depth[v * kW + u] == 0, in_band);
      if (::testing::Test::HasFailure()) return;
    }
  }
  // Near surface on the left: nothing is hidden.
  auto e = ApplyDepthNoise(Step(0.5, 0.8), kW, kH, kK, o, 3);
  ASSERT_TRUE(e.ok());
  for (uint16_t q : e->depth) ASSERT_NE(q, 0);
}

TEST(RgbdNoise, OccluderBandHolesOnTheFarSideOfEdges) {
  // Near surface left (0.5 m), far right (0.8 m): only the far side's first 3 columns (320..322,
  // within 3 px of column 319) may become holes, each with probability 0.5.
  DepthNoiseOptions o = DepthNoiseOptions::Clean();
  o.occluder_band_px = 3;
  o.occluder_band_probability = 0.5;
  const auto clean = Step(0.5, 0.8);
  auto d = ApplyDepthNoise(clean, kW, kH, kK, o, 21);
  ASSERT_TRUE(d.ok()) << d.status().message();
  int holes = 0;
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const DepthPixelLabel l = Label(*d, u, v);
      if (l == DepthPixelLabel::kHoleOccluderBand) {
        ASSERT_TRUE(u >= kW / 2 && u < kW / 2 + 3) << "band hole at column " << u;
        ASSERT_EQ(d->depth[v * kW + u], 0);
        ++holes;
      } else {
        ASSERT_EQ(l, DepthPixelLabel::kClean) << u << "," << v;
        ASSERT_NE(d->depth[v * kW + u], 0);
      }
    }
  }
  // 3 * 480 = 1440 candidates at p = 0.5: 720 +- 19 (1 sigma).
  EXPECT_GT(holes, 620);
  EXPECT_LT(holes, 820);
  // Deterministic, and the default (off) labels nothing and draws nothing: with every other
  // effect on, the output equals that of a model without the band.
  auto again = ApplyDepthNoise(clean, kW, kH, kK, o, 21);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->label, d->label);
  DepthNoiseOptions with_off;
  ASSERT_EQ(with_off.occluder_band_px, 0);
  auto off = ApplyDepthNoise(clean, kW, kH, kK, with_off, 21);
  ASSERT_TRUE(off.ok());
  for (uint8_t l : off->label)
    ASSERT_NE(l, static_cast<uint8_t>(DepthPixelLabel::kHoleOccluderBand));
  // A wider band reaches further; probability 0 takes nothing.
  o.occluder_band_px = 6;
  o.occluder_band_probability = 1.0;
  auto wide = ApplyDepthNoise(clean, kW, kH, kK, o, 21);
  ASSERT_TRUE(wide.ok());
  for (int u = kW / 2; u < kW / 2 + 8; ++u) {
    EXPECT_EQ(Label(*wide, u, 100) == DepthPixelLabel::kHoleOccluderBand, u < kW / 2 + 6) << u;
  }
  o.occluder_band_probability = 0.0;
  auto zero = ApplyDepthNoise(clean, kW, kH, kK, o, 21);
  ASSERT_TRUE(zero.ok());
  for (uint8_t l : zero->label) ASSERT_EQ(l, 0);
}

// Plane through (0, 0, z0) tilted about the camera y axis by `deg`.
std::vector<float> Tilted(double z0, double deg) {
  const double t = std::tan(deg * std::numbers::pi / 180.0);
  std::vector<float> d(kW * kH);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u) {
      // Points X = x z, Z = z0 + X t  ->  z = z0 / (1 - x t), x = (u - cx) / f.
      const double x = (u - kK.cx) / kF;
      d[v * kW + u] = static_cast<float>(z0 / (1 - x * t));
    }
  return d;
}

TEST(RgbdNoise, GrazingSurfacesAreHoles) {
  DepthNoiseOptions o = DepthNoiseOptions::Clean();
  o.grazing_max_angle_deg = 80;
  // Central column: the viewing ray is the optical axis, so the angle equals the tilt.
  auto steep = ApplyDepthNoise(Tilted(0.6, 85), kW, kH, kK, o, 1);
  auto mild = ApplyDepthNoise(Tilted(0.6, 45), kW, kH, kK, o, 1);
  ASSERT_TRUE(steep.ok() && mild.ok());
  for (int v = 1; v < kH - 1; ++v) {
    EXPECT_EQ(Label(*steep, kW / 2, v), DepthPixelLabel::kHoleGrazing);
    EXPECT_EQ(steep->depth[v * kW + kW / 2], 0);
  }
  // 45 deg tilt: the ray-normal angle stays below 45 + atan(320 / 615) = 72.5 deg everywhere.
  for (size_t i = 0; i < mild->depth.size(); ++i) ASSERT_NE(mild->depth[i], 0) << i;
}

TEST(RgbdNoise, RangeAndInvalidInputAreHoles) {
  DepthNoiseOptions o;
  o.hole_blobs_per_megapixel = 0;
  o.flying_pixel_probability = 0;
  o.occlusion_shadow = false;
  auto clean = Plane(0.6);
  clean[0] = 5.0f;                                     // beyond max_depth_m
  clean[1] = 0.05f;                                    // nearer than min_depth_m
  clean[2] = 0.0f;                                     // no render
  clean[3] = std::numeric_limits<float>::quiet_NaN();  // NaN
  clean[4] = std::numeric_limits<float>::infinity();   // background at infinity
  auto d = ApplyDepthNoise(clean, kW, kH, kK, o, 1);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(Label(*d, 0, 0), DepthPixelLabel::kHoleRange);
  EXPECT_EQ(Label(*d, 1, 0), DepthPixelLabel::kHoleRange);
  EXPECT_EQ(Label(*d, 2, 0), DepthPixelLabel::kHoleInvalidInput);
  EXPECT_EQ(Label(*d, 3, 0), DepthPixelLabel::kHoleInvalidInput);
  EXPECT_EQ(Label(*d, 4, 0), DepthPixelLabel::kHoleInvalidInput);
  for (int u = 0; u < 5; ++u) EXPECT_EQ(d->depth[u], 0);
  for (size_t i = 5; i < d->depth.size(); ++i) ASSERT_NE(d->depth[i], 0) << i;
}

TEST(RgbdNoise, HoleBlobsAreSmallAndAtTheConfiguredRate) {
  DepthNoiseOptions o;
  o.hole_blobs_per_megapixel = 100;
  o.hole_blob_min_radius_px = 1;
  o.hole_blob_max_radius_px = 3;
  auto d = ApplyDepthNoise(Plane(0.6), kW, kH, kK, o, 8);
  ASSERT_TRUE(d.ok());
  int holes = 0;
  for (size_t i = 0; i < d->depth.size(); ++i) {
    const bool hole = d->depth[i] == 0;
    ASSERT_EQ(hole, d->label[i] == static_cast<uint8_t>(DepthPixelLabel::kHoleBlob)) << i;
    holes += hole;
  }
  // ~30.7 blobs of 5..29 px each (radius 1..3 discs): between a few dozen and ~900 pixels.
  EXPECT_GT(holes, 50);
  EXPECT_LT(holes, 1000);
}

TEST(RgbdNoise, ValidateNamesFieldValueAndRule) {
  DepthNoiseOptions o;
  o.baseline_m = -1;
  Status s = o.Validate();
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_EQ(s.message(), "depth_noise.baseline_m = -1: must be > 0");
  o = {};
  o.depth_scale_m = 0;
  EXPECT_NE(o.Validate().message().find("depth_noise.depth_scale_m = 0"), std::string::npos);
  o = {};
  o.flying_pixel_probability = 1.5;
  EXPECT_NE(o.Validate().message().find("flying_pixel_probability = 1.5: must be in [0, 1]"),
            std::string::npos);
  o = {};
  o.occluder_band_px = -1;
  EXPECT_EQ(o.Validate().message(),
            "depth_noise.occluder_band_px = -1: must be in [0, 64] (0 = off)");
  o = {};
  o.occluder_band_probability = 2;
  EXPECT_NE(o.Validate().message().find("occluder_band_probability = 2: must be in [0, 1]"),
            std::string::npos);
  o = {};
  o.depth_scale_m = 0.00001;  // 3 m does not fit uint16 at 10 um
  EXPECT_NE(o.Validate().message().find("max_depth_m"), std::string::npos);
  // Size mismatch is a clear error too.
  auto r = ApplyDepthNoise(std::vector<float>(10, 0.5f), kW, kH, kK, DepthNoiseOptions{}, 1);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("expected width*height = 307200"), std::string::npos);
}

}  // namespace
}  // namespace giftprep::samples

#include "samples/rgbd/depth_noise.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>

#include "pipeline/format.h"

namespace giftprep::samples {
namespace {

std::string Num(double v) { return FormatNumber(v, 6); }

Status FieldError(const std::string& field, double value, const std::string& rule) {
  return InvalidInput("depth_noise." + field + " = " + Num(value) + ": " + rule);
}

bool Finite(double v) { return std::isfinite(v); }

bool ValidDepth(float z, const DepthNoiseOptions& o) {
  return std::isfinite(z) && z > 0 && z >= o.min_depth_m && z <= o.max_depth_m;
}

// Nearest valid clean depth within `r` pixels (Chebyshev) of every pixel, +inf where there is
// none: a separable min filter (rows, then columns), O(n r).
std::vector<float> NearestWithin(const std::vector<float>& clean, int width, int height, int r,
                                 const DepthNoiseOptions& o) {
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> rows(clean.size(), inf), out(clean.size(), inf);
  for (int v = 0; v < height; ++v) {
    const size_t row = static_cast<size_t>(v) * width;
    for (int u = 0; u < width; ++u) {
      float m = inf;
      for (int uu = std::max(0, u - r); uu <= std::min(width - 1, u + r); ++uu) {
        if (ValidDepth(clean[row + uu], o)) m = std::min(m, clean[row + uu]);
      }
      rows[row + u] = m;
    }
  }
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      float m = inf;
      for (int vv = std::max(0, v - r); vv <= std::min(height - 1, v + r); ++vv) {
        m = std::min(m, rows[static_cast<size_t>(vv) * width + u]);
      }
      out[static_cast<size_t>(v) * width + u] = m;
    }
  }
  return out;
}

// Effect 5: holes on the far side of depth discontinuities. One draw per candidate pixel in
// raster order, so the stream depends only on the clean image and the options.
void MarkOccluderBand(const std::vector<float>& clean, int width, int height,
                      const DepthNoiseOptions& o, DeterministicRng& rng, NoisyDepth& out) {
  const std::vector<float> nearest = NearestWithin(clean, width, height, o.occluder_band_px, o);
  for (size_t i = 0; i < clean.size(); ++i) {
    if (out.label[i] != 0) continue;  // already a hole (invalid, range, shadow, grazing)
    if (clean[i] - nearest[i] <= o.edge_threshold_m) continue;  // no nearer surface in the band
    if (rng.Bernoulli(o.occluder_band_probability)) {
      out.label[i] = static_cast<uint8_t>(DepthPixelLabel::kHoleOccluderBand);
    }
  }
}

}  // namespace

uint64_t MixSeed(uint64_t seed, uint64_t stream) {
  uint64_t z = seed + 0x9E3779B97F4A7C15ULL * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

double DeterministicRng::Uniform01() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }

double DeterministicRng::Normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = 0;
  while (u1 <= 0) u1 = Uniform01();  // (0, 1): log(0) excluded
  const double u2 = Uniform01();
  const double r = std::sqrt(-2.0 * std::log(u1));
  const double a = 2.0 * std::numbers::pi * u2;
  spare_ = r * std::sin(a);
  has_spare_ = true;
  return r * std::cos(a);
}

uint64_t DeterministicRng::UniformInt(uint64_t n) {
  // Lemire-free simple form: 53-bit uniform scaled; n is small (image sizes) so bias is < 2^-30.
  const uint64_t v = static_cast<uint64_t>(Uniform01() * static_cast<double>(n));
  return v < n ? v : n - 1;
}

bool DeterministicRng::Bernoulli(double p) { return Uniform01() < p; }

Status DepthNoiseOptions::Validate() const {
  if (!Finite(baseline_m) || baseline_m <= 0)
    return FieldError("baseline_m", baseline_m, "must be > 0");
  if (!Finite(subpixel_px) || subpixel_px < 0)
    return FieldError("subpixel_px", subpixel_px, "must be >= 0");
  if (!Finite(depth_scale_m) || depth_scale_m <= 0)
    return FieldError("depth_scale_m", depth_scale_m, "must be > 0 (metres per uint16 unit)");
  if (!Finite(min_depth_m) || min_depth_m < 0)
    return FieldError("min_depth_m", min_depth_m, "must be >= 0");
  if (!Finite(max_depth_m) || max_depth_m <= min_depth_m)
    return FieldError("max_depth_m", max_depth_m,
                      "must be > min_depth_m (" + Num(min_depth_m) + ")");
  if (max_depth_m / depth_scale_m > 65535.0)
    return FieldError(
        "max_depth_m", max_depth_m,
        "must be <= 65535 * depth_scale_m (" + Num(65535.0 * depth_scale_m) + ") to fit uint16");
  if (!Finite(grazing_max_angle_deg) || grazing_max_angle_deg <= 0 || grazing_max_angle_deg > 90)
    return FieldError("grazing_max_angle_deg", grazing_max_angle_deg,
                      "must be in (0, 90] (90 disables grazing holes)");
  if (!Finite(edge_threshold_m) || edge_threshold_m <= 0)
    return FieldError("edge_threshold_m", edge_threshold_m, "must be > 0");
  if (!Finite(flying_pixel_probability) || flying_pixel_probability < 0 ||
      flying_pixel_probability > 1)
    return FieldError("flying_pixel_probability", flying_pixel_probability, "must be in [0, 1]");
  if (!Finite(hole_blobs_per_megapixel) || hole_blobs_per_megapixel < 0 ||
      hole_blobs_per_megapixel > 1e5)
    return FieldError("hole_blobs_per_megapixel", hole_blobs_per_megapixel,
                      "must be in [0, 100000]");
  if (hole_blob_min_radius_px < 0)
    return FieldError("hole_blob_min_radius_px", hole_blob_min_radius_px, "must be >= 0");
  if (hole_blob_max_radius_px < hole_blob_min_radius_px || hole_blob_max_radius_px > 64)
    return FieldError(
        "hole_blob_max_radius_px", hole_blob_max_radius_px,
        "must be in [hole_blob_min_radius_px (" + Num(hole_blob_min_radius_px) + "), 64]");
  if (occluder_band_px < 0 || occluder_band_px > 64)
    return FieldError("occluder_band_px", occluder_band_px, "must be in [0, 64] (0 = off)");
  if (!Finite(occluder_band_probability) || occluder_band_probability < 0 ||
      occluder_band_probability > 1)
    return FieldError("occluder_band_probability", occluder_band_probability, "must be in [0, 1]");
  return Status::Ok();
}

DepthNoiseOptions DepthNoiseOptions::Clean() {
  DepthNoiseOptions o;
  o.axial_noise = false;
  o.occlusion_shadow = false;
  o.grazing_max_angle_deg = 90.0;
  o.flying_pixel_probability = 0.0;
  o.hole_blobs_per_megapixel = 0.0;
  return o;
}

double AxialNoiseRms(const DepthNoiseOptions& o, double fx, double z_m) {
  return z_m * z_m * o.subpixel_px / (fx * o.baseline_m);
}

StatusOr<NoisyDepth> ApplyDepthNoise(const std::vector<float>& clean, int width, int height,
                                     const PinholeIntrinsics& k, const DepthNoiseOptions& o,
                                     uint64_t seed) {
  GP_RETURN_IF_ERROR(o.Validate());
  if (width <= 0 || height <= 0)
    return InvalidInput("depth: image size " + std::to_string(width) + "x" +
                        std::to_string(height) + " must be positive");
  const size_t n = static_cast<size_t>(width) * static_cast<size_t>(height);
  if (clean.size() != n)
    return InvalidInput("depth: clean depth has " + std::to_string(clean.size()) +
                        " values, expected width*height = " + std::to_string(n));
  for (auto [name, v] : {std::pair{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}}) {
    if (!Finite(v)) return InvalidInput(std::string("intrinsics.") + name + " is not finite");
  }
  if (k.fx <= 0 || k.fy <= 0) return InvalidInput("intrinsics.fx/fy must be > 0");

  NoisyDepth out;
  out.width = width;
  out.height = height;
  out.depth.assign(n, 0);
  out.label.assign(n, static_cast<uint8_t>(DepthPixelLabel::kClean));
  auto idx = [width](int u, int v) { return static_cast<size_t>(v) * width + u; };
  auto set_label = [&](size_t i, DepthPixelLabel l) { out.label[i] = static_cast<uint8_t>(l); };
  auto is_clean = [&](size_t i) { return out.label[i] == 0; };

  // 1-2: invalid input and range.
  for (size_t i = 0; i < n; ++i) {
    const float z = clean[i];
    if (!std::isfinite(z) || z <= 0) {
      set_label(i, DepthPixelLabel::kHoleInvalidInput);
    } else if (!ValidDepth(z, o)) {
      set_label(i, DepthPixelLabel::kHoleRange);
    }
  }
  auto valid = [&](int u, int v) { return ValidDepth(clean[idx(u, v)], o); };
  const double fb = k.fx * o.baseline_m;

  // 3: occlusion shadow. The right imager sits at +baseline along x; a point at left-image
  // column u appears at u - d (d = f b / z). It is hidden when a point further right in the left
  // image lands at or left of it in the right image.
  if (o.occlusion_shadow) {
    for (int v = 0; v < height; ++v) {
      double min_right = std::numeric_limits<double>::infinity();
      for (int u = width - 1; u >= 0; --u) {
        if (!valid(u, v)) continue;
        const double xr = u - fb / clean[idx(u, v)];
        if (min_right < xr && is_clean(idx(u, v)))
          set_label(idx(u, v), DepthPixelLabel::kHoleShadow);
        min_right = std::min(min_right, xr);
      }
    }
  }

  // 4: grazing angle, from the back-projected clean surface (the smoother side per axis).
  if (o.grazing_max_angle_deg < 90.0) {
    const double cos_max = std::cos(o.grazing_max_angle_deg * std::numbers::pi / 180.0);
    auto point = [&](int u, int v, double p[3]) {
      const double z = clean[idx(u, v)];
      p[0] = (u - k.cx) / k.fx * z;
      p[1] = (v - k.cy) / k.fy * z;
      p[2] = z;
    };
    for (int v = 0; v < height; ++v) {
      for (int u = 0; u < width; ++u) {
        const size_t i = idx(u, v);
        if (!is_clean(i)) continue;
        const float z = clean[i];
        auto pick = [&](int du, int dv, int& bu, int& bv) {
          double best = std::numeric_limits<double>::infinity();
          for (int s : {-1, 1}) {
            const int uu = u + s * du, vv = v + s * dv;
            if (uu < 0 || vv < 0 || uu >= width || vv >= height || !valid(uu, vv)) continue;
            const double dz = std::abs(clean[idx(uu, vv)] - z);
            if (dz < best) best = dz, bu = uu, bv = vv;
          }
          return std::isfinite(best);
        };
        int xu = 0, xv = 0, yu = 0, yv = 0;
        if (!pick(1, 0, xu, xv) || !pick(0, 1, yu, yv)) continue;
        double p[3], px[3], py[3];
        point(u, v, p);
        point(xu, xv, px);
        point(yu, yv, py);
        const double a[3] = {px[0] - p[0], px[1] - p[1], px[2] - p[2]};
        const double b[3] = {py[0] - p[0], py[1] - p[1], py[2] - p[2]};
        const double nrm[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                               a[0] * b[1] - a[1] * b[0]};
        const double nn = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
        const double pn = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        if (nn <= 0 || pn <= 0) continue;
        const double c = std::abs(nrm[0] * p[0] + nrm[1] * p[1] + nrm[2] * p[2]) / (nn * pn);
        if (c < cos_max) set_label(i, DepthPixelLabel::kHoleGrazing);
      }
    }
  }

  DeterministicRng rng(seed);

  // 5: holes beside occluders (no draws when off: the streams below stay those of older output).
  if (o.occluder_band_px > 0) MarkOccluderBand(clean, width, height, o, rng, out);

  // 6: random hole blobs (a fixed number of draws per blob keeps the stream aligned).
  {
    const double expected = o.hole_blobs_per_megapixel * static_cast<double>(n) / 1e6;
    int count = static_cast<int>(std::floor(expected));
    if (rng.Bernoulli(expected - count)) ++count;
    for (int b = 0; b < count; ++b) {
      const int cu = static_cast<int>(rng.UniformInt(width));
      const int cv = static_cast<int>(rng.UniformInt(height));
      const int r = o.hole_blob_min_radius_px +
                    static_cast<int>(
                        rng.UniformInt(o.hole_blob_max_radius_px - o.hole_blob_min_radius_px + 1));
      for (int v = std::max(0, cv - r); v <= std::min(height - 1, cv + r); ++v) {
        for (int u = std::max(0, cu - r); u <= std::min(width - 1, cu + r); ++u) {
          if ((u - cu) * (u - cu) + (v - cv) * (v - cv) > r * r) continue;
          if (is_clean(idx(u, v))) set_label(idx(u, v), DepthPixelLabel::kHoleBlob);
        }
      }
    }
  }

  // 7-9: flying pixels, axial noise, quantisation (raster order).
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t i = idx(u, v);
      if (!is_clean(i)) continue;
      double z = clean[i];
      if (o.flying_pixel_probability > 0) {
        double best = 0, other = z;
        for (int dv = -1; dv <= 1; ++dv) {
          for (int du = -1; du <= 1; ++du) {
            const int uu = u + du, vv = v + dv;
            if ((du == 0 && dv == 0) || uu < 0 || vv < 0 || uu >= width || vv >= height) continue;
            if (!valid(uu, vv)) continue;
            const double dz = std::abs(clean[idx(uu, vv)] - z);
            if (dz > best) best = dz, other = clean[idx(uu, vv)];
          }
        }
        if (best > o.edge_threshold_m && rng.Bernoulli(o.flying_pixel_probability)) {
          z = z + rng.Uniform01() * (other - z);
          set_label(i, DepthPixelLabel::kFlying);
        }
      }
      if (o.axial_noise && o.subpixel_px > 0) {
        const double d = fb / z + o.subpixel_px * rng.Normal();
        if (d <= 0) {
          set_label(i, DepthPixelLabel::kHoleRange);
          continue;
        }
        z = fb / d;
      }
      const double q = std::round(z / o.depth_scale_m);
      if (q < 1 || q > 65535) {
        set_label(i, DepthPixelLabel::kHoleRange);
        continue;
      }
      out.depth[i] = static_cast<uint16_t>(q);
    }
  }
  return out;
}

}  // namespace giftprep::samples

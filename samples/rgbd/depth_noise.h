// RealSense-D435-like depth noise for synthetic "real-robot" RGB-D episodes.
//
// The model turns a clean metric depth image (float metres, row-major H x W, as rendered) into
// what an active-stereo camera stores: a uint16 image in units of `depth_scale_m` with 0 = no
// depth. Effects, applied in this order per pixel (the label image records which one fired):
//   1. invalid input (non-finite or <= 0)        -> hole, label kHoleInvalidInput
//   2. outside [min_depth_m, max_depth_m]         -> hole, label kHoleRange
//   3. stereo occlusion shadow (right imager cannot see the point; D435 depth is referenced to
//      the left imager, the projector-less band appears left of foreground edges)
//                                                 -> hole, label kHoleShadow
//   4. grazing surface (angle between surface normal and viewing ray > grazing_max_angle_deg)
//                                                 -> hole, label kHoleGrazing
//   5. occluder band (off unless occluder_band_px > 0): a pixel of the farther surface within
//      occluder_band_px pixels (Chebyshev distance) of a pixel nearer by more than
//      edge_threshold_m becomes a hole with probability occluder_band_probability. A real D435
//      loses matches on both sides of a foreground object, not only in the one-sided shadow:
//      the matching window straddles the edge there and the left-right check rejects it.
//                                                 -> hole, label kHoleOccluderBand
//   6. random hole blobs (discs)                  -> hole, label kHoleBlob
//   7. flying pixel: a pixel whose 8-neighbourhood spans a clean depth jump > edge_threshold_m
//      becomes, with probability flying_pixel_probability, a random mix z_here + t (z_other -
//      z_here), t ~ U(0, 1), of its own and the far side's depth      -> label kFlying
//   8. axial noise in the disparity domain: d = f b / z, d' = d + subpixel_px * N(0, 1),
//      z' = f b / d'. To first order RMS(z) = z^2 * subpixel_px / (f * b), the D435 formula
//      "RMS ~ z^2 * 0.08 / (f * baseline)" with subpixel_px = 0.08 (f in pixels, z, b in metres).
//      Noise is independent per pixel (the real sensor's is spatially correlated over the
//      matching window; this model does not try to reproduce that).
//   9. quantisation: stored = round(z' / depth_scale_m); values that round to 0 or exceed 65535
//      become holes (kHoleRange).
//
// Determinism: every random draw comes from std::mt19937_64 (whose sequence the standard fixes)
// through this file's own uniform / Box-Muller normal conversions, never through <random>
// distributions (whose algorithms are implementation-defined), so a seed gives bit-identical
// output with any standard library. An effect that is off draws nothing, so turning on a new one
// (the occluder band) never moves the draws of the others in output made without it.
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::samples {

// Pinhole intrinsics in pixels (OpenCV convention: +x right, +y down, +z forward).
struct PinholeIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

struct DepthNoiseOptions {
  // Stereo geometry. D435: 50 mm baseline.
  double baseline_m = 0.050;
  // Disparity noise RMS in pixels (the "0.08" of the D435 formula).
  double subpixel_px = 0.08;
  // Storage unit: metres per uint16 step (D435 default 1 mm).
  double depth_scale_m = 0.001;
  // Valid range; outside it the sensor reports no depth. D435 min-Z at 640x480 is ~0.17 m; the
  // default is permissive so tabletop scenes keep their near objects.
  double min_depth_m = 0.105;
  double max_depth_m = 3.0;
  // Surfaces seen at more than this angle between normal and ray return no depth.
  double grazing_max_angle_deg = 80.0;
  // Stereo occlusion shadow holes on/off.
  bool occlusion_shadow = true;
  // Depth discontinuity (metres, between 8-neighbours in the clean image) that makes an edge.
  double edge_threshold_m = 0.02;
  // Probability that a pixel adjacent to an edge becomes a flying pixel.
  double flying_pixel_probability = 0.5;
  // Random hole blobs: expected number per megapixel, and disc radius range in pixels.
  double hole_blobs_per_megapixel = 30.0;
  int hole_blob_min_radius_px = 1;
  int hole_blob_max_radius_px = 4;
  // Master switch for the random axial noise (quantisation always applies).
  bool axial_noise = true;
  // Holes beside occluders (effect 5): band width in pixels, 0 = off (the default, so output
  // made before the option existed is unchanged), and the per-pixel hole probability in it.
  int occluder_band_px = 0;
  double occluder_band_probability = 0.5;

  // Error names the field, its value and the rule, e.g.
  // "depth_noise.baseline_m = -1: must be > 0".
  [[nodiscard]] Status Validate() const;

  // No noise, holes or flying pixels: only range gating and quantisation.
  static DepthNoiseOptions Clean();
};

// RMS of the axial noise at depth z (metres) for focal length fx (pixels): z^2 s / (f b).
double AxialNoiseRms(const DepthNoiseOptions& options, double fx, double z_m);

enum class DepthPixelLabel : uint8_t {
  kClean = 0,
  kHoleInvalidInput = 1,
  kHoleRange = 2,
  kHoleShadow = 3,
  kHoleGrazing = 4,
  kHoleBlob = 5,
  kFlying = 6,
  kHoleOccluderBand = 7,
};

struct NoisyDepth {
  int width = 0, height = 0;
  std::vector<uint16_t> depth;  // row-major, units of depth_scale_m, 0 = hole
  std::vector<uint8_t> label;   // DepthPixelLabel per pixel
};

// Applies the model. `clean_depth_m` must hold width * height values.
[[nodiscard]] StatusOr<NoisyDepth> ApplyDepthNoise(const std::vector<float>& clean_depth_m,
                                                   int width, int height,
                                                   const PinholeIntrinsics& intrinsics,
                                                   const DepthNoiseOptions& options, uint64_t seed);

// Deterministic random numbers (exposed for tests and for the writer's per-frame seeds).
class DeterministicRng {
 public:
  explicit DeterministicRng(uint64_t seed) : engine_(seed) {}
  double Uniform01();               // [0, 1), 53 bits
  double Normal();                  // N(0, 1) by Box-Muller
  uint64_t UniformInt(uint64_t n);  // [0, n), n > 0
  bool Bernoulli(double p);

 private:
  std::mt19937_64 engine_;
  double spare_ = 0;
  bool has_spare_ = false;
};

// splitmix64 mix of a seed and a stream index (frame number).
uint64_t MixSeed(uint64_t seed, uint64_t stream);

}  // namespace giftprep::samples

// Resampling teacher patch features [Hin, Win, D] (channel-last, per view) to the student token
// grid [Hout, Wout, D] in fp32. Two modes, each equal to its PyTorch counterpart:
// `bilinear` = F.interpolate(mode="bilinear", align_corners=True), `area` = adaptive_avg_pool2d.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::teacher_features {

enum class ResampleMode { kBilinearAlignCorners, kArea };

// "bilinear" | "area" (the config values); InvalidInput names `field` otherwise.
[[nodiscard]] StatusOr<ResampleMode> ParseResampleMode(const std::string& text,
                                                       const std::string& field);
// The metadata name: "bilinear_align_corners" | "area".
std::string ResampleModeName(ResampleMode mode);

// Precomputed taps for one axis. Bilinear: output i reads index0[i] with weight0[i] and index1[i]
// with weight1[i] (torch's formula: src = i·(in−1)/(out−1) in fp32, index0 = floor(src),
// index1 = min(index0 + 1, in − 1), weight1 = src − index0). Area: output i averages
// [begin[i], end[i]) with begin = floor(i·in/out), end = ceil((i+1)·in/out).
struct AxisTaps {
  std::vector<int64_t> index0, index1;
  std::vector<float> weight0, weight1;
  std::vector<int64_t> begin, end;
};

class Resampler {
 public:
  Resampler(ResampleMode mode, int64_t in_height, int64_t in_width, int64_t out_height,
            int64_t out_width, int64_t dim);

  // in: [Hin, Win, D]; out: [Hout, Wout, D]. in_valid: [Hin, Win] or null (all valid);
  // out_valid: [Hout, Wout], 1 where every input patch with a non-zero weight is valid.
  void Run(const float* in, const uint8_t* in_valid, float* out, uint8_t* out_valid) const;

  int64_t out_height() const { return out_h_; }
  int64_t out_width() const { return out_w_; }

 private:
  ResampleMode mode_;
  int64_t in_h_, in_w_, out_h_, out_w_, dim_;
  AxisTaps rows_, cols_;
  mutable std::vector<float> row_buffer_;  // area: sums of one output row's bins
};

}  // namespace giftprep::teacher_features

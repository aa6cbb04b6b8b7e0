#include "stages/teacher_features/resample.h"

#include <algorithm>
#include <cassert>

namespace giftprep::teacher_features {
namespace {

AxisTaps MakeTaps(ResampleMode mode, int64_t in, int64_t out) {
  AxisTaps taps;
  if (mode == ResampleMode::kBilinearAlignCorners) {
    // fp32 throughout, as torch computes it (area_pixel_compute_scale / _source_index).
    const float scale = out > 1 ? static_cast<float>(in - 1) / static_cast<float>(out - 1) : 0.0f;
    for (int64_t i = 0; i < out; ++i) {
      const float src = scale * static_cast<float>(i);
      const auto i0 = std::min(static_cast<int64_t>(src), in - 1);
      const int64_t i1 = std::min(i0 + 1, in - 1);
      const float w1 = src - static_cast<float>(i0);
      taps.index0.push_back(i0);
      taps.index1.push_back(i1);
      taps.weight0.push_back(1.0f - w1);
      taps.weight1.push_back(w1);
    }
  } else {
    for (int64_t i = 0; i < out; ++i) {
      taps.begin.push_back((i * in) / out);
      taps.end.push_back(((i + 1) * in + out - 1) / out);
    }
  }
  return taps;
}

}  // namespace

StatusOr<ResampleMode> ParseResampleMode(const std::string& text, const std::string& field) {
  if (text == "bilinear") return ResampleMode::kBilinearAlignCorners;
  if (text == "area") return ResampleMode::kArea;
  return InvalidInput(field + ": '" + text + "' is not a resampling mode (bilinear | area)");
}

std::string ResampleModeName(ResampleMode mode) {
  return mode == ResampleMode::kArea ? "area" : "bilinear_align_corners";
}

Resampler::Resampler(ResampleMode mode, int64_t in_height, int64_t in_width, int64_t out_height,
                     int64_t out_width, int64_t dim)
    : mode_(mode),
      in_h_(in_height),
      in_w_(in_width),
      out_h_(out_height),
      out_w_(out_width),
      dim_(dim),
      rows_(MakeTaps(mode, in_height, out_height)),
      cols_(MakeTaps(mode, in_width, out_width)) {
  assert(in_height > 0 && in_width > 0 && out_height > 0 && out_width > 0 && dim > 0);
}

void Resampler::Run(const float* in, const uint8_t* in_valid, float* out,
                    uint8_t* out_valid) const {
  const auto D = static_cast<size_t>(dim_);
  auto patch = [&](int64_t y, int64_t x) {
    return in + (static_cast<size_t>(y) * static_cast<size_t>(in_w_) + static_cast<size_t>(x)) * D;
  };
  auto valid_at = [&](int64_t y, int64_t x) {
    return in_valid == nullptr || in_valid[y * in_w_ + x] != 0;
  };
  if (mode_ == ResampleMode::kBilinearAlignCorners) {
    for (int64_t oy = 0; oy < out_h_; ++oy) {
      const int64_t y0 = rows_.index0[oy], y1 = rows_.index1[oy];
      const float h0 = rows_.weight0[oy], h1 = rows_.weight1[oy];
      for (int64_t ox = 0; ox < out_w_; ++ox) {
        const int64_t x0 = cols_.index0[ox], x1 = cols_.index1[ox];
        const float w0 = cols_.weight0[ox], w1 = cols_.weight1[ox];
        const float* __restrict a = patch(y0, x0);
        const float* __restrict b = patch(y0, x1);
        const float* __restrict c = patch(y1, x0);
        const float* __restrict e = patch(y1, x1);
        float* __restrict o =
            out +
            (static_cast<size_t>(oy) * static_cast<size_t>(out_w_) + static_cast<size_t>(ox)) * D;
        for (size_t d = 0; d < D; ++d)
          o[d] = h0 * (w0 * a[d] + w1 * b[d]) + h1 * (w0 * c[d] + w1 * e[d]);
        if (out_valid != nullptr) {
          // A tap with weight 0 does not reach the output, so its validity does not matter.
          bool ok = valid_at(y0, x0) || (h0 == 0 || w0 == 0);
          ok = ok && (valid_at(y0, x1) || h0 == 0 || w1 == 0);
          ok = ok && (valid_at(y1, x0) || h1 == 0 || w0 == 0);
          ok = ok && (valid_at(y1, x1) || h1 == 0 || w1 == 0);
          out_valid[oy * out_w_ + ox] = ok ? 1 : 0;
        }
      }
    }
    return;
  }
  row_buffer_.assign(D, 0.0f);
  for (int64_t oy = 0; oy < out_h_; ++oy) {
    const int64_t y_begin = rows_.begin[oy], y_end = rows_.end[oy];
    for (int64_t ox = 0; ox < out_w_; ++ox) {
      const int64_t x_begin = cols_.begin[ox], x_end = cols_.end[ox];
      float* __restrict sum = row_buffer_.data();
      std::fill(sum, sum + D, 0.0f);
      bool ok = true;
      for (int64_t y = y_begin; y < y_end; ++y) {
        for (int64_t x = x_begin; x < x_end; ++x) {
          const float* __restrict p = patch(y, x);
          for (size_t d = 0; d < D; ++d) sum[d] += p[d];
          ok = ok && valid_at(y, x);
        }
      }
      const auto count = static_cast<float>((y_end - y_begin) * (x_end - x_begin));
      float* __restrict o =
          out +
          (static_cast<size_t>(oy) * static_cast<size_t>(out_w_) + static_cast<size_t>(ox)) * D;
      for (size_t d = 0; d < D; ++d) o[d] = sum[d] / count;
      if (out_valid != nullptr) out_valid[oy * out_w_ + ox] = ok ? 1 : 0;
    }
  }
}

}  // namespace giftprep::teacher_features

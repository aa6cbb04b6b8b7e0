// Area downsampling of a binary mask to a coarse grid (the soft fraction of covered
// pixels per cell). Bins follow PyTorch's adaptive_avg_pool2d (= F.interpolate mode "area"): output
// cell (i, j) averages input rows [floor(i·H/h), ceil((i+1)·H/h)) and the same for columns, so an
// evenly dividing grid is the plain block mean and an uneven one (128 -> 7) has overlapping bins.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace giftprep::goal_masks {

// `mask` is [H, W] with 0 / non-zero; returns [h, w] fractions in [0, 1].
std::vector<float> AreaFractions(const uint8_t* mask, size_t height, size_t width,
                                 size_t grid_height, size_t grid_width);

// round(255 · fraction), the stored u8 of a soft mask.
uint8_t SoftU8(float fraction);

}  // namespace giftprep::goal_masks

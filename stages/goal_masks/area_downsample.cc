#include "stages/goal_masks/area_downsample.h"

#include <algorithm>
#include <cmath>

namespace giftprep::goal_masks {

std::vector<float> AreaFractions(const uint8_t* mask, size_t height, size_t width,
                                 size_t grid_height, size_t grid_width) {
  // Column sums per row band would be faster for large grids; masks are small (<= 512²) and
  // this is far from the replay's render cost.
  std::vector<float> out(grid_height * grid_width, 0.0f);
  for (size_t i = 0; i < grid_height; ++i) {
    const size_t y0 = i * height / grid_height;
    const size_t y1 = ((i + 1) * height + grid_height - 1) / grid_height;
    for (size_t j = 0; j < grid_width; ++j) {
      const size_t x0 = j * width / grid_width;
      const size_t x1 = ((j + 1) * width + grid_width - 1) / grid_width;
      size_t covered = 0;
      for (size_t y = y0; y < y1; ++y) {
        const uint8_t* row = mask + y * width;
        for (size_t x = x0; x < x1; ++x) covered += row[x] != 0;
      }
      out[i * grid_width + j] = static_cast<float>(static_cast<double>(covered) /
                                                   static_cast<double>((y1 - y0) * (x1 - x0)));
    }
  }
  return out;
}

uint8_t SoftU8(float fraction) {
  return static_cast<uint8_t>(std::lround(std::clamp(fraction, 0.0f, 1.0f) * 255.0f));
}

}  // namespace giftprep::goal_masks

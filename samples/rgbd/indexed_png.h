// 8-bit indexed ("palette", PNG colour type 3) PNG encode/decode with zlib, for SAM2 / DAVIS-style
// instance masks where the stored pixel value is the object id. OpenCV cannot write palette PNGs
// and its reader expands them to colour, so masks go through this file instead.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::samples {

using Palette = std::vector<std::array<uint8_t, 3>>;  // RGB per index, at most 256 entries

// The DAVIS / PASCAL VOC colour map (what SAM2's and DAVIS' tools write): index 0 black,
// 1 (128,0,0), 2 (0,128,0), 3 (128,128,0), ... All 256 colours are distinct.
Palette DavisPalette();

struct IndexedImage {
  int width = 0, height = 0;
  std::vector<uint8_t> indices;  // row-major
  Palette palette;               // empty for a greyscale (colour type 0) file
};

// Encodes a non-interlaced 8-bit palette PNG (IHDR, PLTE, IDAT, IEND; filter 0 per row).
[[nodiscard]] StatusOr<std::string> EncodeIndexedPng(const IndexedImage& image);

// Decodes an 8-bit palette (type 3) or 8-bit greyscale (type 0) non-interlaced PNG, returning the
// raw indices (not the palette colours). `what` names the file in errors.
[[nodiscard]] StatusOr<IndexedImage> DecodeIndexedPng(std::string_view bytes,
                                                      const std::string& what);

}  // namespace giftprep::samples

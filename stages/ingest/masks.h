// Instance masks of an RGB-D episode folder in the four formats schemas/rgbd_episode accepts,
// each read into one uint16 id image per frame (0 = background, else the object's `id`):
//   palette_png     masks/%06d.png, 8-bit palette or greyscale PNG, pixel index = id (+
//   labels.json) per_object_png  masks/<object name>/%06d.png, non-zero = the object; a missing
//   file = not
//                   visible; overlaps: later objects (episode.json order) win, counted
//   coco_rle        masks/masks.json, COCO RLE per frame and object (compressed string or counts)
//   npy             masks/%06d.npy, uint16 (<u2) [H, W]
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::ingest {

struct MaskObject {
  std::string name;
  int id = 0;
};

class MaskReader {
 public:
  virtual ~MaskReader() = default;
  // Fills `ids` [height * width] for frame `frame`. Errors name the file and the frame.
  [[nodiscard]] virtual Status Read(int64_t frame, std::vector<uint16_t>& ids) = 0;
  // Pixels claimed by more than one object (per_object_png), so far.
  virtual int64_t overlaps() const { return 0; }
  // The files the reader will read (for the fingerprint).
  virtual std::vector<std::filesystem::path> Files() const = 0;
};

// `masks` is episode.json's `masks` object; `field` names it in errors ("<folder>/episode.json:
// masks"). Checks that the format's files exist for every frame where the format requires it.
[[nodiscard]] StatusOr<std::unique_ptr<MaskReader>> OpenMaskReader(
    const std::filesystem::path& folder, const nlohmann::json& masks,
    const std::vector<MaskObject>& objects, int64_t frames, int width, int height,
    const std::string& field);

// COCO RLE (pycocotools): the compressed string form to run lengths (column-major, background
// first). Exposed for tests.
[[nodiscard]] StatusOr<std::vector<uint32_t>> DecodeCocoRleString(const std::string& counts);

}  // namespace giftprep::ingest

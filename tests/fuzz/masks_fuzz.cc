// Instance masks of an RGB-D episode folder (stages/ingest/masks.h) in every format: palette or
// greyscale PNG (+ labels.json), per-object PNG folders, COCO RLE (masks.json) and .npy.
//
// The input packs files (tests/fuzz/fuzz_support.h, SplitFiles): the first, spec.json, is
// {"masks": <episode.json's masks object>, "width": W, "height": H, "frames": T} (W, H clamped
// to 1..64, T to 1..3); the others are the folder's files ("=== masks/000000.png", ...). The
// objects are fixed: cup (id 1), plate (2), lid (300).
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "stages/ingest/masks.h"
#include "tests/fuzz/fuzz_support.h"

namespace ingest = giftprep::ingest;
using nlohmann::json;

namespace {

int64_t IntOr(const json& spec, const char* key, int64_t fallback, int64_t lo, int64_t hi) {
  const json& v = spec.is_object() && spec.contains(key) ? spec[key] : json();
  return std::clamp<int64_t>(v.is_number_integer() ? v.get<int64_t>() : fallback, lo, hi);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const auto files =
      giftprep::fuzz::SplitFiles({reinterpret_cast<const char*>(data), size}, "spec.json");
  if (files.empty() || files[0].first != "spec.json") return 0;
  const json spec = json::parse(files[0].second, nullptr, false);
  if (spec.is_discarded()) return 0;
  const json masks = spec.is_object() && spec.contains("masks") ? spec["masks"] : json::object();
  const int64_t width = IntOr(spec, "width", 4, 1, 64);
  const int64_t height = IntOr(spec, "height", 3, 1, 64);
  const int64_t frames = IntOr(spec, "frames", 1, 1, 3);

  const std::filesystem::path dir = giftprep::fuzz::ScratchDir("masks");
  for (size_t i = 1; i < files.size(); ++i) {
    (void)giftprep::fuzz::WriteBytes(dir / files[i].first, files[i].second);
  }
  const std::vector<ingest::MaskObject> objects = {{"cup", 1}, {"plate", 2}, {"lid", 300}};
  auto reader = ingest::OpenMaskReader(dir, masks, objects, frames, static_cast<int>(width),
                                       static_cast<int>(height), "episode.json: masks");
  if (!reader.ok()) return 0;
  (void)(*reader)->Files();
  for (int64_t t = 0; t < frames; ++t) {
    std::vector<uint16_t> ids;
    if (!(*reader)->Read(t, ids).ok()) continue;
    if (ids.size() != static_cast<size_t>(width * height)) std::abort();
    for (const uint16_t id : ids) {
      if (id != 0 && id != 1 && id != 2 && id != 300) std::abort();  // only the objects' ids
    }
  }
  return 0;
}

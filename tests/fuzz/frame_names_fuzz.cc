// episode.json's frame_name_format (stages/ingest/frame_names.h): parsed, then names formed for
// the smallest and largest frame numbers.
#include <cstdint>
#include <limits>
#include <string_view>

#include "stages/ingest/frame_names.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view format(reinterpret_cast<const char*>(data), size);
  auto pattern = giftprep::ingest::ParseFrameNamePattern(format);
  if (!pattern.ok()) return 0;
  for (const int64_t frame :
       {int64_t{0}, int64_t{7}, int64_t{999999}, std::numeric_limits<int64_t>::max()}) {
    const std::string name = pattern->Name(frame);
    // A name never leaves the episode's folder.
    if (name.find('/') != std::string::npos || name == "." || name == ".." ||
        name.find('\0') != std::string::npos) {
      __builtin_trap();
    }
  }
  return 0;
}

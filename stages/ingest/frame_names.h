// Frame file names of an RGB-D episode folder, from episode.json's `frame_name_format`.
//
// The format is data, so it never reaches printf: it is parsed into literal text around one
// integer conversion — `%d`, `%Nd` or `%0Nd` (N ≤ 12) — with `%%` for a literal percent sign.
// Anything else (`%s`, `%n`, two conversions, a width beyond 12) is refused, and so is a name that
// could leave the episode's folder (a `/` or `\` or a NUL; with a number in it, a name is never
// `.` or `..`).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "pipeline/status.h"

namespace giftprep::ingest {

struct FrameNamePattern {
  std::string prefix;  // literal text before the frame number
  std::string suffix;  // and after it
  int width = 0;       // minimum digits
  bool zero_pad = false;

  // "000042.png" for frame 42 of "%06d.png".
  std::string Name(int64_t frame) const;
};

// InvalidInput naming what is wrong with `format` (the caller adds the file and field).
[[nodiscard]] StatusOr<FrameNamePattern> ParseFrameNamePattern(std::string_view format);

}  // namespace giftprep::ingest

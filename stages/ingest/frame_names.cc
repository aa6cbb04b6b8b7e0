#include "stages/ingest/frame_names.h"

#include <cctype>
#include <string>

namespace giftprep::ingest {
namespace {

constexpr int kMaxWidth = 12;

Status Refuse(std::string_view format, const std::string& why) {
  return InvalidInput("\"" + std::string(format) + "\" " + why +
                      " (expected literal text with one %d, %Nd or %0Nd, N <= 12; %% for %)");
}

}  // namespace

std::string FrameNamePattern::Name(int64_t frame) const {
  std::string digits = std::to_string(frame < 0 ? -frame : frame);
  const std::string sign = frame < 0 ? "-" : "";
  const size_t want = width > 0 ? static_cast<size_t>(width) : 0;
  const size_t have = digits.size() + sign.size();
  if (have < want) {
    const std::string pad(want - have, zero_pad ? '0' : ' ');
    digits = zero_pad ? sign + pad + digits : pad + sign + digits;
  } else {
    digits = sign + digits;
  }
  return prefix + digits + suffix;
}

StatusOr<FrameNamePattern> ParseFrameNamePattern(std::string_view format) {
  FrameNamePattern p;
  bool converted = false;
  for (size_t i = 0; i < format.size(); ++i) {
    const char c = format[i];
    if (c == '/' || c == '\\' || c == '\0') {
      return Refuse(format, "would name a file outside the episode's folder");
    }
    std::string& text = converted ? p.suffix : p.prefix;
    if (c != '%') {
      text += c;
      continue;
    }
    if (i + 1 < format.size() && format[i + 1] == '%') {
      text += '%';
      ++i;
      continue;
    }
    if (converted) return Refuse(format, "has more than one conversion");
    size_t j = i + 1;
    if (j < format.size() && format[j] == '0') {
      p.zero_pad = true;
      ++j;
    }
    int width = 0;
    while (j < format.size() && std::isdigit(static_cast<unsigned char>(format[j]))) {
      width = width * 10 + (format[j] - '0');
      if (width > kMaxWidth) return Refuse(format, "has a width above 12");
      ++j;
    }
    if (j >= format.size() || format[j] != 'd') {
      return Refuse(format, "has a conversion other than an integer");
    }
    p.width = width;
    converted = true;
    i = j;
  }
  if (!converted) return Refuse(format, "has no frame number conversion");
  return p;
}

}  // namespace giftprep::ingest

#include "pipeline/format.h"

#include <charconv>
#include <cmath>
#include <cstdio>

namespace giftprep {

std::string FormatNumber(double value, int significant_digits) {
  if (std::isnan(value)) return "NaN";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  char buf[64];
  if (significant_digits <= 0) {
    const auto result = std::to_chars(buf, buf + sizeof(buf), value);
    return {buf, result.ptr};
  }
  std::snprintf(buf, sizeof(buf), "%.*g", significant_digits, value);
  return buf;
}

}  // namespace giftprep

// Numbers in messages and reports: one formatting for the whole project.
#pragma once

#include <string>

namespace giftprep {

// `value` with `significant_digits` (printf's %g), or the shortest text that reads back as the
// same double when `significant_digits` is 0. NaN and infinities read "NaN", "inf", "-inf".
std::string FormatNumber(double value, int significant_digits = 0);

}  // namespace giftprep

// fp32 <-> fp16 / bf16 conversions, round to nearest even, exact for subnormals, inf and NaN.
// The bulk converters use the CPU's F16C instructions when it has them (checked at run time:
// the build never assumes them).
#pragma once

#include <cstddef>
#include <cstdint>

namespace giftprep {

// The largest finite fp16 value; anything of larger magnitude overflows to inf when stored.
inline constexpr float kHalfMax = 65504.0f;

uint16_t FloatToHalf(float value);
float HalfToFloat(uint16_t bits);
uint16_t FloatToBfloat16(float value);
float Bfloat16ToFloat(uint16_t bits);

// Converts n values. Returns the largest |value| seen (NaN when one is NaN), so callers can check
// the fp16 range in the same pass.
float FloatsToHalves(const float* in, uint16_t* out, size_t n);
void HalvesToFloats(const uint16_t* in, float* out, size_t n);
void FloatsToBfloat16s(const float* in, uint16_t* out, size_t n);

}  // namespace giftprep

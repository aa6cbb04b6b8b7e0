// Ground truth beside every generated sample (format: schemas/ground_truth/README.md):
// OUT/ground_truth/<task>.json plus per-demo, per-view goal masks as .npy files.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "samples/sim/demo.h"
#include "samples/sim/scene.h"

namespace giftprep::samples {

inline constexpr int kGroundTruthSchemaVersion = 1;

// Writes `<out_dir>/ground_truth/<task>.json` and `<out_dir>/ground_truth/<task>/...npy`.
[[nodiscard]] Status WriteGroundTruth(const std::string& out_dir, const Scene& scene, uint64_t seed,
                                      const std::vector<DemoRecord>& demos);

// Writes `bytes` to `path` (parents created) under a temporary name renamed into place.
[[nodiscard]] Status WriteFileAtomically(const std::string& path, const std::string& bytes);

// Writes a uint8 array as a NumPy .npy file (format 1.0, C order).
[[nodiscard]] Status WriteNpyU8(const std::string& path, const std::vector<uint8_t>& data,
                                const std::vector<int64_t>& shape);

}  // namespace giftprep::samples

// Test-only stages that exercise the engine before the real ones exist. Not part of the shipped
// CLI. Their outputs are deterministic functions of their inputs, so tests can recompute them.
//
// Fault injection through the environment (never through config, which would enter fingerprints):
//   GIFTPREP_TEST_FAIL=stage:glob[,stage:glob]  the stage fails for matching episodes
//   GIFTPREP_TEST_SLEEP_MS=N                    every stage run sleeps N ms (crash tests)
//   GIFTPREP_TEST_CODE_VERSION=stage:N          overrides a stage's code version
//   GIFTPREP_TEST_LAYOUT=bench                  six per-episode stages s1..s6 and a dataset stage
#pragma once

#include "pipeline/registry.h"

namespace giftprep::testing {

// Default layout: alpha (reads the source; config alpha.factor) -> beta (config beta.offset)
// -> gamma, and the dataset stage `summary` over gamma.
[[nodiscard]] Status RegisterTestStages(Registry& registry);

}  // namespace giftprep::testing

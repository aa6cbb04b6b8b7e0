// The `giftprep` command line. The shipped binary and the tests' engine binary share this code and
// differ only in the stages they register.
#pragma once

#include "pipeline/registry.h"

namespace giftprep {

// Runs the CLI over `registry` (finalized here). Returns the process exit code:
// 0 ok, 1 some item failed, 2 bad input or usage, 3 workspace locked.
int RunCli(int argc, char** argv, Registry& registry);

}  // namespace giftprep

// `giftprep-testcli`: the real CLI over the test stages, for end-to-end engine tests and
// benchmarks.
#include "tests/support/test_stages.h"
#include "tools/giftprep/cli.h"

int main(int argc, char** argv) {
  giftprep::Registry registry;
  if (giftprep::Status s = giftprep::testing::RegisterTestStages(registry); !s.ok()) return 1;
  return giftprep::RunCli(argc, argv, registry);
}

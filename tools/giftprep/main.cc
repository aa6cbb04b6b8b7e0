#include "stages/builtin.h"
#include "tools/giftprep/cli.h"

int main(int argc, char** argv) {
  giftprep::Registry registry;
  if (giftprep::Status s = giftprep::RegisterBuiltinStages(registry); !s.ok()) {
    return giftprep::ExitCodeFor(s);
  }
  return giftprep::RunCli(argc, argv, registry);
}

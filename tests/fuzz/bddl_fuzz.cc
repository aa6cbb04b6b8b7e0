// BDDL task definitions (stages/replay/bddl.h) on arbitrary text.
#include <cstdint>
#include <string_view>

#include "stages/replay/bddl.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  auto task = giftprep::replay::ParseBddl(text, "fuzz.bddl");
  if (task.ok()) {
    for (const auto& interest : task->objects_of_interest) {
      if (interest.kind.empty()) __builtin_trap();  // ParseBddl promises every entry resolved
    }
  }
  return 0;
}

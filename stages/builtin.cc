#include "stages/builtin.h"

namespace giftprep {

Status RegisterBuiltinStages(Registry& /*registry*/) {
  // No production stage has landed yet (issues C–G); the engine is exercised by the test stages
  // in tests/pipeline/.
  return Status::Ok();
}

}  // namespace giftprep

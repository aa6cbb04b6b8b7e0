#include "stages/builtin.h"

#include "stages/affordance/affordance_stage.h"
#include "stages/cache/cache_stage.h"
#include "stages/goal_masks/goal_masks_stage.h"
#include "stages/replay/replay_stage.h"
#include "stages/replay/sim_source.h"
#include "stages/teacher_features/teacher_features_stage.h"

namespace giftprep {

Status RegisterBuiltinStages(Registry& registry) {
  registry.AddSourceAdapter(replay::MakeSimHdf5SourceAdapter());
  GP_RETURN_IF_ERROR(registry.AddStage(replay::MakeReplayStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(goal_masks::MakeGoalMasksStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(affordance::MakeAffordanceStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(affordance::MakeAffordanceStatsStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(teacher_features::MakeTeacherFeaturesStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(cache::MakeCacheStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(cache::MakeCacheIndexStage()));
  return Status::Ok();
}

}  // namespace giftprep

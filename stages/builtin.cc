#include "stages/builtin.h"

#include "stages/affordance/affordance_stage.h"
#include "stages/cache/cache_stage.h"
#include "stages/goal_masks/goal_masks_stage.h"
#include "stages/ingest/ingest_stage.h"
#include "stages/object_poses/pose_stage.h"
#include "stages/replay/replay_stage.h"
#include "stages/replay/robocasa_source.h"
#include "stages/replay/sim_source.h"
#include "stages/report/report_stage.h"
#include "stages/teacher_features/teacher_features_stage.h"

namespace giftprep {

Status RegisterBuiltinStages(Registry& registry) {
  registry.AddSourceAdapter(replay::MakeSimHdf5SourceAdapter());
  registry.AddSourceAdapter(replay::MakeRoboCasaLeRobotSourceAdapter());
  registry.AddSourceAdapter(ingest::MakeRgbdSourceAdapter());
  GP_RETURN_IF_ERROR(registry.AddStage(replay::MakeReplayStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(ingest::MakeIngestStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(object_poses::MakeObjectPosesStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(goal_masks::MakeGoalMasksStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(affordance::MakeAffordanceStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(affordance::MakeAffordanceStatsStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(teacher_features::MakeTeacherFeaturesStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(cache::MakeCacheStage()));
  GP_RETURN_IF_ERROR(registry.AddStage(cache::MakeCacheIndexStage()));
  // Last: the report picks up the optional upstream stages registered before it.
  GP_RETURN_IF_ERROR(registry.AddStage(report::MakeReportEpisodeStage(registry)));
  GP_RETURN_IF_ERROR(registry.AddStage(report::MakeReportStage(registry)));
  return Status::Ok();
}

}  // namespace giftprep

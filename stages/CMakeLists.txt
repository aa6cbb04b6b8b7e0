add_subdirectory(episode)
add_subdirectory(replay)
add_subdirectory(ingest)
add_subdirectory(object_poses)
add_subdirectory(goal_masks)
add_subdirectory(affordance)
add_subdirectory(teacher_features)
add_subdirectory(cache)
add_subdirectory(report)
add_subdirectory(lerobot_export)

giftprep_library(giftprep_stages
  SOURCES builtin.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_replay giftprep_goal_masks giftprep_affordance
    giftprep_teacher_features giftprep_cache giftprep_ingest giftprep_object_poses giftprep_report)

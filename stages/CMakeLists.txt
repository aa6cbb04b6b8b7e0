add_subdirectory(replay)
add_subdirectory(goal_masks)
add_subdirectory(affordance)
add_subdirectory(teacher_features)
add_subdirectory(cache)

giftprep_library(giftprep_stages
  SOURCES builtin.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_replay giftprep_goal_masks giftprep_affordance
    giftprep_teacher_features giftprep_cache)

add_subdirectory(replay)
add_subdirectory(goal_masks)
add_subdirectory(affordance)

giftprep_library(giftprep_stages
  SOURCES builtin.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_replay giftprep_goal_masks giftprep_affordance)

# goal_masks stage: union of the instruction-relevant entities' masks per view.
giftprep_library(giftprep_goal_masks
  SOURCES area_downsample.cc goal_masks_doc.cc goal_masks_options.cc goal_masks_stage.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS giftprep_episode nlohmann_json::nlohmann_json)

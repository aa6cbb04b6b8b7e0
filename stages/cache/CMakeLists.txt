# cache + cache_index stages: the sharded training cache and its index.
giftprep_library(giftprep_cache
  SOURCES cache_file.cc cache_options.cc cache_stage.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS giftprep_episode giftprep_affordance giftprep_goal_masks giftprep_teacher_features
    nlohmann_json::nlohmann_json)

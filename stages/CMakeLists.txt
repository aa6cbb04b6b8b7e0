add_subdirectory(replay)

giftprep_library(giftprep_stages
  SOURCES builtin.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_replay)

giftprep_library(giftprep_stages
  SOURCES builtin.cc
  PUBLIC_DEPS giftprep_pipeline)

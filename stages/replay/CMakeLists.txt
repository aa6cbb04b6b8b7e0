# Replay stage (issue C): simulation demos to episode artifacts. So far: the BDDL reader.
giftprep_library(giftprep_replay
  SOURCES bddl.cc
  PUBLIC_DEPS giftprep_pipeline)

# The episode artifact's typed document (episode.json), shared by the sources that write it and
# the stages that read it.
giftprep_library(giftprep_episode
  SOURCES episode_doc.cc
  PUBLIC_DEPS giftprep_pipeline nlohmann_json::nlohmann_json)

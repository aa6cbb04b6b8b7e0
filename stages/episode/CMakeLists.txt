# The episode artifact's typed document (episode.json) and pose layout, shared by the sources that
# write it and the stages that read it.
find_package(Eigen3 REQUIRED)
giftprep_library(giftprep_episode
  SOURCES episode_doc.cc pose.cc
  PUBLIC_DEPS giftprep_pipeline nlohmann_json::nlohmann_json Eigen3::Eigen)

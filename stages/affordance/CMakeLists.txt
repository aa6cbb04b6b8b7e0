# affordance stage: 20-D object-centric tokens per slot, and dataset statistics.
find_package(Eigen3 REQUIRED)
giftprep_library(giftprep_affordance
  SOURCES tokens.cc annotate.cc affordance_doc.cc affordance_options.cc affordance_stage.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_episode Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)

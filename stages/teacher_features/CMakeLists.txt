# teacher_features stage: geometry-teacher features resampled to the student grid.
find_package(Eigen3 REQUIRED)
giftprep_library(giftprep_teacher_features
  SOURCES
    builtin_teacher.cc external_teacher.cc precomputed_teacher.cc resample.cc
    features_doc.cc teacher_features_options.cc teacher_features_stage.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_episode
  PRIVATE_DEPS nlohmann_json::nlohmann_json Eigen3::Eigen Threads::Threads)

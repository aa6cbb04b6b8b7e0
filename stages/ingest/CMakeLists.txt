# ingest stage + rgbd_episode source kind: RGB-D episode folders into episode artifacts.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
find_package(PNG REQUIRED)
find_package(Eigen3 REQUIRED)
giftprep_library(giftprep_ingest
  SOURCES ingest_options.cc ingest_stage.cc masks.cc frame_names.cc folder_paths.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS giftprep_episode nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs PNG::PNG
    Eigen3::Eigen)

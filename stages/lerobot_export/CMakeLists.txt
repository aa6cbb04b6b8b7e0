# LeRobot export: Parquet tables through Apache Arrow's C++ library (from the pyarrow wheel), MP4
# videos through FFmpeg's libraries (Debian's), the LeRobot v3.0 dataset writer, and the
# workspace's GIFT targets as such a dataset. Arrow's and FFmpeg's headers stay inside this
# library.
include(${PROJECT_SOURCE_DIR}/tools/cmake/arrow_from_venv.cmake)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFMPEG REQUIRED IMPORTED_TARGET libavformat libavcodec libswscale libavutil)
# Parquet tables alone (Arrow stays private here): replay reads RoboCasa365's actions with it.
giftprep_library(giftprep_parquet_table
  SOURCES parquet_table.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS Arrow::parquet)

giftprep_library(giftprep_lerobot_export
  SOURCES lerobot_dataset.cc feature_stats.cc mp4_writer.cc dataset_videos.cc
    workspace_export.cc augment_dataset.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_parquet_table nlohmann_json::nlohmann_json
  PRIVATE_DEPS Arrow::parquet PkgConfig::FFMPEG giftprep_episode giftprep_cache)

# Video frames decoded back to RGB (RoboCasa's and LeRobot's mp4s), alone: replay links it without
# Arrow or the dataset writer.
giftprep_library(giftprep_video_reader
  SOURCES mp4_reader.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS PkgConfig::FFMPEG)

# LeRobot export: Parquet tables through Apache Arrow's C++ library (from the pyarrow wheel), MP4
# videos through FFmpeg's libraries (Debian's), the LeRobot v3.0 dataset writer, and the
# workspace's GIFT targets as such a dataset. Arrow's and FFmpeg's headers stay inside this
# library.
include(${PROJECT_SOURCE_DIR}/tools/cmake/arrow_from_venv.cmake)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFMPEG REQUIRED IMPORTED_TARGET libavformat libavcodec libswscale libavutil)
giftprep_library(giftprep_lerobot_export
  SOURCES parquet_table.cc lerobot_dataset.cc feature_stats.cc mp4_writer.cc dataset_videos.cc
    workspace_export.cc augment_dataset.cc
  PUBLIC_DEPS giftprep_pipeline nlohmann_json::nlohmann_json
  PRIVATE_DEPS Arrow::parquet PkgConfig::FFMPEG giftprep_episode giftprep_cache)

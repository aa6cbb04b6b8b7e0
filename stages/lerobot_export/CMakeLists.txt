# LeRobot export: Parquet tables through Apache Arrow's C++ library (from the pyarrow wheel), the
# LeRobot v3.0 dataset writer, and the workspace's GIFT targets as such a dataset.
# Arrow's headers stay inside this library.
include(${PROJECT_SOURCE_DIR}/tools/cmake/arrow_from_venv.cmake)
giftprep_library(giftprep_lerobot_export
  SOURCES parquet_table.cc lerobot_dataset.cc feature_stats.cc workspace_export.cc
  PUBLIC_DEPS giftprep_pipeline nlohmann_json::nlohmann_json
  PRIVATE_DEPS Arrow::parquet giftprep_episode giftprep_cache)

# Replay stage (issue C): simulation demos to episode artifacts.
# HDF5, MuJoCo and tinyxml2 stay private to this library.
find_package(HDF5 REQUIRED COMPONENTS C)
giftprep_find_mujoco()
find_package(tinyxml2 REQUIRED)

giftprep_library(giftprep_replay
  SOURCES bddl.cc hdf5_source.cc model_loader.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS hdf5::hdf5 mujoco::mujoco tinyxml2::tinyxml2 nlohmann_json::nlohmann_json)

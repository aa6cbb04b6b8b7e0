# Replay stage (issue C): simulation demos to episode artifacts.
# HDF5, MuJoCo, OSMesa and tinyxml2 stay private to these libraries.
find_package(HDF5 REQUIRED COMPONENTS C)
giftprep_find_mujoco()
find_package(tinyxml2 REQUIRED)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)

# The headless renderer on its own: the sample generator reuses it.
giftprep_library(giftprep_render
  SOURCES render.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS mujoco::mujoco PkgConfig::OSMESA)

giftprep_library(giftprep_replay
  SOURCES bddl.cc hdf5_source.cc model_loader.cc entities.cc frame_filter.cc sim_source.cc
          replay_stage.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS giftprep_render hdf5::hdf5 mujoco::mujoco tinyxml2::tinyxml2
               nlohmann_json::nlohmann_json)

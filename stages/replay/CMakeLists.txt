# Replay stage: simulation demos to episode artifacts.
# HDF5, MuJoCo, EGL / OSMesa and tinyxml2 stay private to these libraries.
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(tinyxml2 REQUIRED)
# EGL and OSMesa are opened at run time (gl_context.h): only their headers are needed here.
find_path(GIFTPREP_EGL_INCLUDE EGL/egl.h REQUIRED DOC "EGL headers (Debian libegl-dev)")
find_path(GIFTPREP_OSMESA_INCLUDE GL/osmesa.h REQUIRED DOC "OSMesa headers (Debian libosmesa6-dev)")

# The headless renderer on its own: the sample generator reuses it.
giftprep_library(giftprep_render
  SOURCES render.cc gl_context.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS mujoco::mujoco Threads::Threads ${CMAKE_DL_LIBS})
target_include_directories(giftprep_render PRIVATE ${GIFTPREP_EGL_INCLUDE} ${GIFTPREP_OSMESA_INCLUDE})

# The BDDL parser alone: it needs nothing of MuJoCo or HDF5 (the fuzz target links only this).
giftprep_library(giftprep_bddl SOURCES bddl.cc PUBLIC_DEPS giftprep_pipeline)

# The HDF5 demo readers alone (HDF5 stays private here): the fuzz target links them without MuJoCo.
# RoboCasa's ep_meta reader is with them: both RoboCasa layouts carry it.
giftprep_library(giftprep_hdf5_source
  SOURCES hdf5_source.cc robocasa_meta.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_bddl
  PRIVATE_DEPS hdf5::hdf5 nlohmann_json::nlohmann_json)

# RoboCasa365's per-episode files (model.xml.gz, states.npz): zlib and minizip stay private here.
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MINIZIP REQUIRED IMPORTED_TARGET minizip)
giftprep_library(giftprep_robocasa_files
  SOURCES robocasa_files.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_hdf5_source
  PRIVATE_DEPS ZLIB::ZLIB PkgConfig::MINIZIP)

giftprep_library(giftprep_replay
  SOURCES demo_reader.cc model_loader.cc entities.cc frame_filter.cc sim_source.cc
          replay_options.cc replay_steps.cc replay_stage.cc robocasa_source.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_bddl giftprep_hdf5_source giftprep_robocasa_files
  PRIVATE_DEPS giftprep_episode giftprep_render giftprep_video_reader giftprep_parquet_table
               mujoco::mujoco
               tinyxml2::tinyxml2 nlohmann_json::nlohmann_json)

# Simulation half of the sample world: MuJoCo scenes, scripted demos, headless renderer and
# writers of the LIBERO / robomimic / robosuite HDF5 layouts. MuJoCo and HDF5 stay private.
find_package(HDF5 REQUIRED COMPONENTS C)
# The headless renderer is the replay stage's (stages/replay/render.h, library giftprep_render).

giftprep_library(giftprep_samples_sim
  SOURCES mjcf_load.cc scene.cc demo.cc hdf5_writer.cc ground_truth.cc rgbd_export.cc generator.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_render
  PRIVATE_DEPS giftprep_samples_rgbd mujoco::mujoco hdf5::hdf5 nlohmann_json::nlohmann_json)

add_executable(giftprep-samples main.cc)
target_compile_options(giftprep-samples PRIVATE ${GIFTPREP_WARNINGS})
target_link_libraries(giftprep-samples PRIVATE giftprep_samples_sim)
set_target_properties(giftprep-samples PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

if(GIFTPREP_BUILD_TESTS)
  set(sim_test_deps giftprep_samples_sim giftprep_render mujoco::mujoco hdf5::hdf5
      nlohmann_json::nlohmann_json)
  giftprep_test(samples/sim_scene SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_scene_test.cc
    DEPS ${sim_test_deps})
  giftprep_test(samples/sim_demo SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_demo_test.cc
    DEPS ${sim_test_deps})
  giftprep_test(samples/sim_render SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_render_test.cc
    DEPS ${sim_test_deps})
  giftprep_test(samples/sim_hdf5 SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_hdf5_test.cc
    DEPS ${sim_test_deps})
  find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)  # imported targets are folder-scoped
  giftprep_test(samples/sim_rgbd SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_rgbd_test.cc
    DEPS ${sim_test_deps} giftprep_samples_rgbd opencv_core opencv_imgcodecs)
  # carry_occlude on the real robosuite meshes of ../shared/datasets; runs the CLI for bad input.
  giftprep_test(samples/sim_carry SOURCES ${PROJECT_SOURCE_DIR}/tests/samples/sim_carry_test.cc
    DEPS ${sim_test_deps} giftprep_samples_rgbd giftprep_test_support opencv_core opencv_imgcodecs)
  add_dependencies(test_samples_sim_carry giftprep-samples)
endif()

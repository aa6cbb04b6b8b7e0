# "Real-robot" RGB-D episode writer and D435-like depth noise.
# Layout: schemas/rgbd_episode/README.md. OpenCV and zlib stay private to this library.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(ZLIB REQUIRED)

giftprep_library(giftprep_samples_rgbd
  SOURCES depth_noise.cc episode_writer.cc indexed_png.cc mesh.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS opencv_core opencv_imgproc opencv_imgcodecs ZLIB::ZLIB nlohmann_json::nlohmann_json)

if(GIFTPREP_BUILD_TESTS)
  set(rgbd_test_dir ${PROJECT_SOURCE_DIR}/tests/samples)
  giftprep_test(samples/rgbd_noise SOURCES ${rgbd_test_dir}/rgbd_noise_test.cc
    DEPS giftprep_samples_rgbd)
  giftprep_test(samples/rgbd_writer SOURCES ${rgbd_test_dir}/rgbd_writer_test.cc
    DEPS giftprep_samples_rgbd opencv_core opencv_imgcodecs nlohmann_json::nlohmann_json)
  giftprep_test(samples/rgbd_mesh SOURCES ${rgbd_test_dir}/rgbd_mesh_test.cc
    DEPS giftprep_samples_rgbd)
endif()

# object_poses estimator: poses from masked depth, model-based (mesh) or model-free,
# smoothed over the episode. PCL (cloud_ops.cc), Ceres (smoother.cc), assimp (mesh_model.cc) and
# OpenCV (observation.cc) stay private to this library; its headers speak Eigen.
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d)
find_package(PCL REQUIRED COMPONENTS common filters kdtree search features)
find_package(Ceres REQUIRED)
find_package(assimp REQUIRED)

# PCL_LIBRARIES are imported targets carrying PCL's include folders (PCL_INCLUDE_DIRS lists
# /usr/include itself, which breaks #include_next in libstdc++ when added with -isystem).
giftprep_library(giftprep_object_poses_core
  SOURCES cloud_ops.cc estimator.cc geometry.cc grasp_consistency.cc mesh_model.cc observation.cc
          registration.cc smoother.cc visibility.cc
  PUBLIC_DEPS giftprep_pipeline Eigen3::Eigen
  PRIVATE_DEPS ${PCL_LIBRARIES} Ceres::ceres assimp::assimp opencv_core opencv_imgproc
               opencv_calib3d)

# The stage around the estimator: reads an episode artifact (replay or ingest), writes poses.
giftprep_library(giftprep_object_poses
  SOURCES object_poses_options.cc pose_stage.cc
  PUBLIC_DEPS giftprep_pipeline giftprep_object_poses_core
  PRIVATE_DEPS giftprep_episode nlohmann_json::nlohmann_json)

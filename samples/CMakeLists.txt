# The sample world (issue B): the simulation generator (sim/) and the RGB-D "real robot"
# writer (rgbd/).
add_subdirectory(sim)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/rgbd/CMakeLists.txt)
  add_subdirectory(rgbd)
endif()

# The sample world (issue B): the simulation generator and the RGB-D "real robot" writer.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/sim/CMakeLists.txt)
  add_subdirectory(sim)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/rgbd/CMakeLists.txt)
  add_subdirectory(rgbd)
endif()

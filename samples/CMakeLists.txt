# The sample world: the RGB-D "real robot" writer (rgbd/) and the simulation generator
# (sim/), which renders RGB-D episodes through it and so comes second.
add_subdirectory(rgbd)
add_subdirectory(sim)

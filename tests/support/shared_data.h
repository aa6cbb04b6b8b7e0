// Where tests find the third-party data of ../shared/datasets (read in place, never copied):
// beside the project root that GIFTPREP_SOURCE_DIR names (ctest sets it), else the current folder.
#pragma once

#include <cstdlib>
#include <filesystem>

namespace giftprep::test_data {

inline std::filesystem::path SharedDatasetsDir() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return std::filesystem::path(src ? src : ".") / ".." / "shared" / "datasets";
}

// robosuite 1.4's models/assets folder (the Lift demo's), which carry_occlude's meshes come from.
inline std::filesystem::path RobosuiteMeshAssets() {
  return SharedDatasetsDir() / "robosuite-lift" / "assets";
}

}  // namespace giftprep::test_data

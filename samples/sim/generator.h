// The sample-world generator: for each task, scripted demos -> LIBERO, robomimic and robosuite
// HDF5 files plus ground truth and RGB-D episode folders, deterministic for a seed.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "samples/sim/demo.h"
#include "samples/sim/rgbd_export.h"
#include "samples/sim/scene.h"

namespace giftprep::samples {

struct GeneratorOptions {
  std::string out_dir;
  uint64_t seed = 0;
  std::vector<std::string> tasks = AllTasks();
  int demos_per_task = 4;  // the last one is a scripted failure when there are two or more
  bool render = true;
  // RGB-D episode folders OUT/rgbd/<task>/demo_<i>/ (schemas/rgbd_episode/README.md).
  bool rgbd = true;
  int rgbd_demos = -1;  // the first N demos of each task get an episode; < 0 = all
  RgbdExportOptions rgbd_options;
};

struct TaskOutput {
  Scene scene;  // the scene of demo 0 (task-level attributes)
  std::vector<DemoRecord> demos;
};

// Seed of demo `index` of a task's scenes.
uint64_t DemoSeed(uint64_t seed, int index);

[[nodiscard]] StatusOr<std::vector<TaskOutput>> Generate(const GeneratorOptions& options);

}  // namespace giftprep::samples

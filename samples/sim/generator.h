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
  std::vector<std::string> tasks = AllTasks();  // any of KnownTasks()
  int demos_per_task = 4;  // the last one is a scripted failure when there are two or more
  SceneOptions scene;      // carry_occlude's mesh folder
  bool render = true;
  // RGB-D episode folders OUT/rgbd/<task>/demo_<i>/ (schemas/rgbd_episode/README.md).
  bool rgbd = true;
  int rgbd_demos = -1;  // the first N demos of each task get an episode; < 0 = all
  // The base export options of every demo; RgbdOptionsForDemo adds the per-task ones.
  RgbdExportOptions rgbd_options;
};

// The harder observations of the sample world's RGB-D episodes, by task and demo (also in
// schemas/rgbd_episode/README.md, "Sample world"):
//   carry_occlude, every demo: depth holes beside occluders, a 3 px band at probability 0.5
//                  (kHoleOccluderBand), on top of the D435-like noise;
//   carry_occlude demo_1: masks also eroded by 2 px per object (SAM2-like under-segmentation).
//                  With --demos 2 that is the scripted failure (it still carries the hand
//                  across the static objects, then sets it down beside its goal).
//   pick_place, open_drawer, bimanual_insert: `base` unchanged (their episodes, which the pose
//                  accuracy tests measure, are those of earlier sample worlds).
RgbdExportOptions RgbdOptionsForDemo(const RgbdExportOptions& base, const std::string& task,
                                     int index);

struct TaskOutput {
  Scene scene;  // the scene of demo 0 (task-level attributes)
  std::vector<DemoRecord> demos;
};

// Seed of demo `index` of a task's scenes.
uint64_t DemoSeed(uint64_t seed, int index);

[[nodiscard]] StatusOr<std::vector<TaskOutput>> Generate(const GeneratorOptions& options);

}  // namespace giftprep::samples

#include "samples/sim/generator.h"

#include <algorithm>

#include "samples/sim/ground_truth.h"
#include "samples/sim/hdf5_writer.h"

namespace giftprep::samples {

uint64_t DemoSeed(uint64_t seed, int index) {
  return seed * 1000003ull + static_cast<uint64_t>(index);
}

RgbdExportOptions RgbdOptionsForDemo(const RgbdExportOptions& base, const std::string& task,
                                     int index) {
  RgbdExportOptions o = base;
  if (task != "carry_occlude") return o;
  o.occluder_band_px = 3;
  o.occluder_band_probability = 0.5;
  if (index == 1) o.mask_erosion_px = 2;
  return o;
}

StatusOr<std::vector<TaskOutput>> Generate(const GeneratorOptions& options) {
  if (options.out_dir.empty()) return InvalidInput("giftprep-samples: output directory is empty");
  if (options.demos_per_task < 1) return InvalidInput("--demos must be at least 1");
  if (options.tasks.empty()) return InvalidInput("--tasks: no task named");
  for (const std::string& task : options.tasks) {  // validate all before writing anything
    const Status st = BuildScene(task, 0, options.scene).status();
    if (st.ok()) continue;
    // An unknown name is a --tasks error; a known task's own error (a missing mesh) names its file.
    const auto& known = KnownTasks();
    const bool is_known = std::find(known.begin(), known.end(), task) != known.end();
    return is_known ? st : st.WithContext("--tasks");
  }
  std::vector<TaskOutput> outputs;
  for (const std::string& task : options.tasks) {
    TaskOutput out;
    for (int i = 0; i < options.demos_per_task; ++i) {
      GP_ASSIGN_OR_RETURN(Scene scene, BuildScene(task, DemoSeed(options.seed, i), options.scene));
      DemoOptions demo_options;
      demo_options.index = i;
      demo_options.scripted_failure =
          options.demos_per_task >= 2 && i == options.demos_per_task - 1;
      demo_options.render = options.render;
      StatusOr<DemoRecord> demo = RunDemo(scene, demo_options);
      if (!demo.ok()) {
        return demo.status().WithContext("task " + task + " demo_" + std::to_string(i));
      }
      if (options.rgbd && (options.rgbd_demos < 0 || i < options.rgbd_demos)) {
        const std::string dir = options.out_dir + "/rgbd/" + task + "/demo_" + std::to_string(i);
        GP_RETURN_IF_ERROR(WriteRgbdDemoEpisode(dir, scene, *demo,
                                                RgbdEpisodeSeed(options.seed, task, i),
                                                RgbdOptionsForDemo(options.rgbd_options, task, i)));
      }
      if (i == 0) out.scene = scene;
      out.demos.push_back(std::move(demo).value());
    }
    const std::string& dir = options.out_dir;
    GP_RETURN_IF_ERROR(
        WriteLiberoHdf5(dir + "/libero/" + task + "_demo.hdf5", out.scene, out.demos));
    GP_RETURN_IF_ERROR(
        WriteRobomimicHdf5(dir + "/robomimic/" + task + ".hdf5", out.scene, out.demos));
    GP_RETURN_IF_ERROR(
        WriteRobosuiteHdf5(dir + "/robosuite/" + task + "/demo.hdf5", out.scene, out.demos));
    GP_RETURN_IF_ERROR(WriteGroundTruth(dir, out.scene, options.seed, out.demos));
    GP_RETURN_IF_ERROR(WriteFileAtomically(dir + "/libero/bddl_files/" + out.scene.bddl_file_name,
                                           out.scene.bddl));
    outputs.push_back(std::move(out));
  }
  return outputs;
}

}  // namespace giftprep::samples

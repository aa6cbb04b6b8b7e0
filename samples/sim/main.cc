// giftprep-samples OUT [--seed N] [--tasks a,b,c] [--demos N] [--no-images] [--no-rgbd]
//                      [--rgbd-demos N] [--rgbd-size WxH] [--mesh-assets DIR]
// Generates the sample world (see samples/sim/generator.h): HDF5 demos, ground truth and RGB-D
// episode folders OUT/rgbd/<task>/demo_<i>/. --mesh-assets is robosuite's models/assets folder,
// read by carry_occlude only; default ../shared/datasets/robosuite-lift/assets from the current
// directory, else from the project root above the binary's folder (build/).
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>

#include "samples/sim/generator.h"

namespace {

int Usage(const char* why) {
  std::fprintf(stderr,
               "giftprep-samples: %s\nusage: giftprep-samples OUT [--seed N] [--tasks "
               "pick_place,open_drawer,bimanual_insert; also carry_occlude] [--demos N]\n"
               "       [--no-images] [--no-rgbd] [--rgbd-demos N (first N demos per task; "
               "default all)]\n"
               "       [--rgbd-size WxH (default 320x240)] [--mesh-assets DIR (robosuite "
               "models/assets, for carry_occlude)]\n",
               why);
  return 2;
}

// The default mesh folder: ../shared/datasets/... from the current directory (the project root,
// where the README's commands run), else from the project root above build/giftprep-samples.
std::string DefaultMeshAssets(const char* argv0) {
  namespace fs = std::filesystem;
  const std::string rel = giftprep::samples::SceneOptions().mesh_assets_dir;
  std::error_code ec;
  if (fs::is_directory(rel, ec)) return rel;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) exe = fs::absolute(argv0, ec);
  const fs::path beside = exe.parent_path().parent_path() / rel;
  return fs::is_directory(beside, ec) ? beside.lexically_normal().string() : rel;
}

}  // namespace

int main(int argc, char** argv) {
  using giftprep::samples::GeneratorOptions;
  GeneratorOptions options;
  bool mesh_assets_given = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    if (arg == "--rgbd-size") {
      const char* v = value();
      int w = 0, h = 0;
      char tail = 0;
      if (v == nullptr || std::sscanf(v, "%dx%d%c", &w, &h, &tail) != 2 || w <= 0 || h <= 0 ||
          w > 4096 || h > 4096) {
        return Usage("--rgbd-size needs WxH, e.g. 320x240");
      }
      options.rgbd_options.width = w;
      options.rgbd_options.height = h;
    } else if (arg == "--mesh-assets") {
      const char* v = value();
      if (v == nullptr || *v == '\0') return Usage("--mesh-assets needs a folder");
      options.scene.mesh_assets_dir = v;
      mesh_assets_given = true;
    } else if (arg == "--seed" || arg == "--demos" || arg == "--tasks" || arg == "--rgbd-demos") {
      const char* v = value();
      if (v == nullptr) return Usage((arg + " needs a value").c_str());
      if (arg == "--tasks") {
        options.tasks.clear();
        std::stringstream ss(v);
        for (std::string t; std::getline(ss, t, ',');) {
          if (!t.empty()) options.tasks.push_back(t);
        }
        continue;
      }
      char* end = nullptr;
      const unsigned long long n = std::strtoull(v, &end, 10);
      if (end == v || *end != '\0') return Usage((arg + ": not a number: " + v).c_str());
      if (arg == "--seed")
        options.seed = n;
      else if (arg == "--rgbd-demos")
        options.rgbd_demos = static_cast<int>(n);
      else
        options.demos_per_task = static_cast<int>(n);
    } else if (arg == "--no-images") {
      options.render = false;
    } else if (arg == "--no-rgbd") {
      options.rgbd = false;
    } else if (!arg.empty() && arg[0] == '-') {
      return Usage(("unknown option " + arg).c_str());
    } else if (options.out_dir.empty()) {
      options.out_dir = arg;
    } else {
      return Usage("more than one output directory");
    }
  }
  if (options.out_dir.empty()) return Usage("missing OUT");
  if (!mesh_assets_given) options.scene.mesh_assets_dir = DefaultMeshAssets(argv[0]);
  auto result = giftprep::samples::Generate(options);
  if (!result.ok()) {
    std::fprintf(stderr, "giftprep-samples: %s\n", result.status().message().c_str());
    return giftprep::ExitCodeFor(result.status());
  }
  for (const auto& task : *result) {
    int ok = 0;
    size_t frames = 0;
    for (const auto& d : task.demos) {
      ok += d.success;
      frames += d.num_frames;
    }
    std::printf("%s: %zu demos (%d successful), %zu frames\n", task.scene.task.c_str(),
                task.demos.size(), ok, frames);
  }
  return 0;
}

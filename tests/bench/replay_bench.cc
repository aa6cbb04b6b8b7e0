// Replay benchmark (issue C): frames per second of the replay stage (replay + RGB + depth +
// segmentation, two cameras, OSMesa) on the robosuite Lift demo at 128² and 256², next to a bare
// loop over the same states that only calls mj_forward, mjr_render and mjr_readPixels for the same
// passes (the limit on this machine); and the replay stage's peak RSS for 1 and for 3 episodes.
//
//   giftprep-replay-bench [SHARED_DATASETS_DIR] [GIFTPREP_BINARY]
//
// The stage is timed through the real CLI (`giftprep make replay -j 1 --force`, one process per
// run), so its figure includes process start, HDF5 reads, model compilation and the artifact
// writes; the bare loop excludes its setup. Each measurement is the best of 2 runs.
#include <fcntl.h>
#include <mujoco/mujoco.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "stages/replay/hdf5_source.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/render.h"

namespace fs = std::filesystem;
using namespace giftprep;
using namespace giftprep::replay;

namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

[[noreturn]] void Die(const std::string& what) {
  std::fprintf(stderr, "replay_bench: %s\n", what.c_str());
  std::exit(1);
}

const std::vector<std::string> kCameras = {"agentview", "robot0_eye_in_hand"};
const std::vector<std::string> kDemos = {"demo_1", "demo_2", "demo_3"};

// Frames per second of the bare loop over every state of the three demos.
double BareLoopFps(const fs::path& lift, int size, size_t* frames_out) {
  const std::string file = (lift / "demo.hdf5").string();
  ModelLoadOptions opt;
  opt.asset_roots = {(lift / "assets").string()};
  opt.missing_assets = "drop_geoms";
  double seconds = 0;
  size_t frames = 0;
  for (const auto& demo : kDemos) {
    auto xml = ReadModelXml(file, demo);
    auto states = ReadDemoStates(file, demo);
    if (!xml.ok() || !states.ok()) Die("cannot read " + file);
    auto model = LoadModel(*xml, opt, file);
    if (!model.ok()) Die(model.status().message());
    mjModel* m = model->mutable_model();
    m->vis.global.offwidth = size;
    m->vis.global.offheight = size;
    RenderSettings settings;
    settings.geom_groups = {false, true, true, false, false, false};
    settings.draw_sites = false;
    auto renderer = Renderer::Create(m, settings);
    if (!renderer.ok()) Die(renderer.status().message());
    mjData* d = mj_makeData(m);
    const double start = Now();
    for (size_t t = 0; t < states->rows; ++t) {
      const double* s = states->data.data() + t * states->cols;
      d->time = s[0];
      mju_copy(d->qpos, s + 1, m->nq);
      mju_copy(d->qvel, s + 1 + m->nq, m->nv);
      mj_forward(m, d);
      for (const auto& cam : kCameras) {
        if (!(*renderer)->RenderRaw(m, d, {cam, true, true, true}).ok()) Die("render failed");
      }
    }
    seconds += Now() - start;
    frames += states->rows;
    mj_deleteData(d);
  }
  *frames_out = frames;
  return static_cast<double>(frames) / seconds;
}

struct ChildRun {
  double seconds = 0;
  long max_rss_kib = 0;
  int status = -1;
};

ChildRun Run(const std::vector<std::string>& argv) {
  const double start = Now();
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    const int devnull = open("/dev/null", O_WRONLY);
    dup2(devnull, 1);
    dup2(devnull, 2);
    execv(args[0], args.data());
    _exit(127);
  }
  ChildRun r;
  struct rusage usage {};
  wait4(pid, &r.status, 0, &usage);
  r.seconds = Now() - start;
  r.max_rss_kib = usage.ru_maxrss;
  return r;
}

void WriteConfig(const fs::path& ws, const fs::path& lift, int size) {
  fs::create_directories(ws);
  std::ofstream(ws / "giftprep.yaml")
      << "version: 1\nsources:\n  - name: lift\n    kind: sim_hdf5\n    path: "
      << (lift / "demo.hdf5").string() << "\n    asset_roots: [" << (lift / "assets").string()
      << "]\n    missing_assets: drop_geoms\n    entities: [cube]\nreplay:\n  cameras: [agentview, "
         "robot0_eye_in_hand]\n  width: "
      << size << "\n  height: " << size << "\n  compare_stored_images: false\n";
}

}  // namespace

int main(int argc, char** argv) {
  const fs::path shared =
      fs::absolute(argc > 1 ? fs::path(argv[1]) : fs::path("../shared/datasets"));
  const fs::path binary = fs::absolute(argc > 2 ? fs::path(argv[2]) : fs::path("build/giftprep"));
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  const fs::path lift = shared / "robosuite-lift";
  if (!fs::exists(lift / "demo.hdf5")) Die("no " + (lift / "demo.hdf5").string());
  const fs::path tmp =
      fs::temp_directory_path() / ("giftprep-replay-bench-" + std::to_string(getpid()));
  std::printf(
      "replay benchmark: robosuite Lift, 3 demos, cameras agentview + robot0_eye_in_hand, "
      "RGB + depth + segmentation, OSMesa, 1 thread\n");
  std::printf("%-6s %8s %12s %12s %8s\n", "size", "frames", "bare fps", "stage fps", "ratio");
  for (int size : {128, 256}) {
    size_t frames = 0;
    double bare = 0;
    for (int rep = 0; rep < 2; ++rep) bare = std::max(bare, BareLoopFps(lift, size, &frames));
    const fs::path ws = tmp / ("ws" + std::to_string(size));
    WriteConfig(ws, lift, size);
    double best = 1e30;
    for (int rep = 0; rep < 2; ++rep) {
      ChildRun r =
          Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force"});
      if (r.status != 0) Die("giftprep make failed in " + ws.string());
      best = std::min(best, r.seconds);
    }
    const double stage = static_cast<double>(frames) / best;
    std::printf("%-6s %8zu %12.1f %12.1f %8.3f\n", (std::to_string(size) + "²").c_str(), frames,
                bare, stage, stage / bare);
  }
  // Peak RSS of one make over 1 episode and over 3 (the artifact is streamed frame by frame).
  const fs::path ws = tmp / "rss";
  WriteConfig(ws, lift, 256);
  ChildRun one = Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force",
                      "-e", "lift/robosuite-lift/demo_1"});
  ChildRun three =
      Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force"});
  std::printf("peak RSS at 256², -j 1: 1 episode %.1f MiB, 3 episodes %.1f MiB (ratio %.2f)\n",
              one.max_rss_kib / 1024.0, three.max_rss_kib / 1024.0,
              static_cast<double>(three.max_rss_kib) / static_cast<double>(one.max_rss_kib));
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return 0;
}

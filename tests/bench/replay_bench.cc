// Replay benchmark: frames per second and per CPU-second of the replay stage (replay + RGB + depth
// + segmentation, two cameras) on the robosuite Lift demo at 128² and 224², next to a bare loop
// over the same states that only calls mj_forward, mjr_render and mjr_readPixels for the same
// passes (the limit on this machine); and the replay stage's peak RSS for 1 and for 3 episodes.
//
//   giftprep-replay-bench [--backend auto|egl|osmesa] [--rss] [SHARED_DATASETS_DIR]
//   [GIFTPREP_BINARY]
//
// One GL backend per process (stages/replay/gl_context.h): tests/bench/replay_bench.sh runs this
// once per backend, in one run. The stage is timed through the real CLI (`giftprep make replay
// -j 1 --force`, one process per run, with the same backend), so its figure includes process
// start, HDF5 reads, model compilation and the artifact writes; the bare loop excludes its setup.
// CPU time is user + system of every thread (the GL thread and llvmpipe's rasteriser threads
// included), so frames per CPU-second is what a core-limited Slurm job gets.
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

double CpuSeconds(const struct rusage& u) {
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}
double SelfCpuSeconds() {
  struct rusage u {};
  getrusage(RUSAGE_SELF, &u);
  return CpuSeconds(u);
}

struct Rate {
  double fps = 0;      // frames per wall-clock second
  double cpu_fps = 0;  // frames per CPU-second
};

[[noreturn]] void Die(const std::string& what) {
  std::fprintf(stderr, "replay_bench: %s\n", what.c_str());
  std::exit(1);
}

const std::vector<std::string> kCameras = {"agentview", "robot0_eye_in_hand"};
const std::vector<std::string> kDemos = {"demo_1", "demo_2", "demo_3"};

// The bare loop over every state of the three demos.
Rate BareLoop(const fs::path& lift, int size, RenderBackend backend, size_t* frames_out,
              std::string* renderer_name) {
  const std::string file = (lift / "demo.hdf5").string();
  ModelLoadOptions opt;
  opt.asset_roots = {(lift / "assets").string()};
  opt.missing_assets = "drop_geoms";
  double seconds = 0, cpu = 0;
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
    settings.backend = backend;
    auto renderer = Renderer::Create(m, settings);
    if (!renderer.ok()) Die(renderer.status().message());
    *renderer_name = (*renderer)->gl_context().backend + " / " +
                     (*renderer)->gl_context().platform + " / " +
                     (*renderer)->gl_context().gl_renderer;
    mjData* d = mj_makeData(m);
    const double start = Now();
    const double cpu_start = SelfCpuSeconds();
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
    cpu += SelfCpuSeconds() - cpu_start;
    frames += states->rows;
    mj_deleteData(d);
  }
  *frames_out = frames;
  return {static_cast<double>(frames) / seconds, static_cast<double>(frames) / cpu};
}

struct ChildRun {
  double seconds = 0;
  double cpu_seconds = 0;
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
  r.cpu_seconds = CpuSeconds(usage);
  r.max_rss_kib = usage.ru_maxrss;
  return r;
}

void WriteConfig(const fs::path& ws, const fs::path& lift, int size, RenderBackend backend) {
  fs::create_directories(ws);
  std::ofstream(ws / "giftprep.yaml")
      << "version: 1\nsources:\n  - name: lift\n    kind: sim_hdf5\n    path: "
      << (lift / "demo.hdf5").string() << "\n    asset_roots: [" << (lift / "assets").string()
      << "]\n    missing_assets: drop_geoms\n    entities: [cube]\nreplay:\n  cameras: [agentview, "
         "robot0_eye_in_hand]\n  width: "
      << size << "\n  height: " << size
      << "\n  compare_stored_images: false\n  render: {backend: " << RenderBackendName(backend)
      << "}\n";
}

}  // namespace

int main(int argc, char** argv) {
  RenderBackend backend = RenderBackend::kAuto;
  bool rss = false;
  std::vector<std::string> positional;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--backend" && i + 1 < argc) {
      auto b = ParseRenderBackend(argv[++i]);
      if (!b.ok()) Die(b.status().message());
      backend = *b;
    } else if (a == "--rss") {
      rss = true;
    } else {
      positional.push_back(a);
    }
  }
  const fs::path shared = fs::absolute(positional.size() > 0 ? fs::path(positional[0])
                                                             : fs::path("../shared/datasets"));
  const fs::path binary =
      fs::absolute(positional.size() > 1 ? fs::path(positional[1]) : fs::path("build/giftprep"));
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  const fs::path lift = shared / "robosuite-lift";
  if (!fs::exists(lift / "demo.hdf5")) Die("no " + (lift / "demo.hdf5").string());
  const fs::path tmp =
      fs::temp_directory_path() / ("giftprep-replay-bench-" + std::to_string(getpid()));
  std::string renderer_name;
  struct Row {
    int size;
    size_t frames;
    Rate bare, stage;
  };
  std::vector<Row> rows;
  for (int size : {128, 224}) {
    Row row{size, 0, {}, {}};
    row.bare = BareLoop(lift, size, backend, &row.frames, &renderer_name);
    const fs::path ws = tmp / ("ws" + std::to_string(size));
    WriteConfig(ws, lift, size, backend);
    ChildRun r = Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force"});
    if (r.status != 0) Die("giftprep make failed in " + ws.string());
    row.stage = {static_cast<double>(row.frames) / r.seconds,
                 static_cast<double>(row.frames) / r.cpu_seconds};
    rows.push_back(row);
  }
  std::printf(
      "replay benchmark: robosuite Lift, 3 demos, cameras agentview + robot0_eye_in_hand, "
      "RGB + depth + segmentation, 1 thread; renderer %s\n",
      renderer_name.c_str());
  std::printf("%-8s %-6s %7s %10s %12s %10s %12s\n", "backend", "size", "frames", "bare fps",
              "bare fps/cpu", "stage fps", "stage fps/cpu");
  for (const Row& row : rows) {
    std::printf("%-8s %-6s %7zu %10.1f %12.1f %10.1f %12.1f\n",
                std::string(RenderBackendName(backend)).c_str(),
                (std::to_string(row.size) + "²").c_str(), row.frames, row.bare.fps,
                row.bare.cpu_fps, row.stage.fps, row.stage.cpu_fps);
  }
  if (rss) {
    // Peak RSS of one make over 1 episode and over 3 (the artifact is streamed frame by frame).
    const fs::path ws = tmp / "rss";
    WriteConfig(ws, lift, 224, backend);
    ChildRun one = Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force",
                        "-e", "lift/robosuite-lift/demo_1"});
    ChildRun three =
        Run({binary.string(), "-w", ws.string(), "make", "replay", "-j", "1", "--force"});
    std::printf("peak RSS at 224², -j 1: 1 episode %.1f MiB, 3 episodes %.1f MiB (ratio %.2f)\n",
                one.max_rss_kib / 1024.0, three.max_rss_kib / 1024.0,
                static_cast<double>(three.max_rss_kib) / static_cast<double>(one.max_rss_kib));
  }
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return 0;
}

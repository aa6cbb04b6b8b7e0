// Resampling throughput: two views of 37x37x2048 fp32 teacher features per
// frame, resampled to 8x8 and 16x16 (bilinear, align_corners) and stored fp16, in GB/s of teacher
// input, next to (a) writing the same output bytes with a plain sequential write (the limit) and
// (b) torch F.interpolate plus a numpy fp16 cast on the same data (/usr/bin/python3).
//
//   giftprep-teacher-bench [--frames N] [--dir DIR] [--source-dir REPO]
//
// Ours is the stage's path (resample, fp16, SafetensorsStreamWriter pwrite, one fsync);
// (a) is write(2) of the same bytes into the same folder and one fsync. Eight distinct input frames
// are cycled (180 MB) so the input is not cache-resident, as a teacher's reply would not be.
#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "pipeline/half.h"
#include "pipeline/tensor_file.h"
#include "stages/teacher_features/resample.h"

namespace {

using Clock = std::chrono::steady_clock;
using giftprep::teacher_features::ResampleMode;
using giftprep::teacher_features::Resampler;

constexpr int64_t kViews = 2, kGrid = 37, kDim = 2048;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

void WriteAll(int fd, const void* data, size_t bytes) {
  const char* p = static_cast<const char*>(data);
  while (bytes > 0) {
    const ssize_t n = ::write(fd, p, bytes);
    if (n <= 0) {
      std::perror("write");
      std::exit(1);
    }
    p += n;
    bytes -= static_cast<size_t>(n);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 200;
  std::string dir = "/tmp";
  std::string source_dir = ".";
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--frames") frames = std::atoi(argv[i + 1]);
    if (a == "--dir") dir = argv[i + 1];
    if (a == "--source-dir") source_dir = argv[i + 1];
  }
  setvbuf(stdout, nullptr, _IOLBF, 0);
  const size_t per_view_in = static_cast<size_t>(kGrid * kGrid * kDim);
  const size_t in_bytes = kViews * per_view_in * sizeof(float);
  std::vector<std::vector<float>> inputs(8, std::vector<float>(kViews * per_view_in));
  std::mt19937 rng(1);
  std::normal_distribution<float> dist(0.0f, 2.0f);
  for (auto& in : inputs)
    for (float& x : in) x = dist(rng);
  std::printf("teacher input per frame: %d views x %lldx%lldx%lld fp32 = %.1f MB; %d frames\n",
              static_cast<int>(kViews), static_cast<long long>(kGrid),
              static_cast<long long>(kGrid), static_cast<long long>(kDim), in_bytes / 1e6, frames);
  std::printf("%-6s %12s %12s %12s %10s %10s %14s\n", "grid", "ours GB/s", "(a) GB/s", "(b) GB/s",
              "ours/(a)", "ours/(b)", "compute GB/s");
  for (int64_t g : {8, 16}) {
    const size_t per_view_out = static_cast<size_t>(g * g * kDim);
    const size_t out_values = kViews * per_view_out;
    const Resampler resampler(ResampleMode::kBilinearAlignCorners, kGrid, kGrid, g, g, kDim);
    std::vector<float> resampled(out_values);
    std::vector<uint8_t> valid(static_cast<size_t>(kViews * g * g));
    std::vector<uint16_t> halves(out_values);
    const std::string path = dir + "/giftprep-teacher-bench.bin";
    double ours = 1e30, limit = 1e30, compute = 1e30;
    for (int rep = 0; rep < 3; ++rep) {  // best of 3: this machine is noisy
      {
        // As the teacher_features stage does it: resample, convert, pwrite into a safetensors
        // stream writer, one fsync at Finish.
        const auto t0 = Clock::now();
        auto writer = giftprep::SafetensorsStreamWriter::Create(
            path, {{"features", giftprep::DType::kF16, {frames, kViews, g, g, kDim}},
                   {"valid", giftprep::DType::kU8, {frames, kViews, g, g}}});
        if (!writer.ok()) {
          std::fprintf(stderr, "%s\n", writer.status().message().c_str());
          return 1;
        }
        for (int f = 0; f < frames; ++f) {
          const std::vector<float>& in = inputs[static_cast<size_t>(f) % inputs.size()];
          for (int64_t v = 0; v < kViews; ++v) {
            resampler.Run(in.data() + v * per_view_in, nullptr, resampled.data() + v * per_view_out,
                          valid.data() + v * g * g);
          }
          giftprep::FloatsToHalves(resampled.data(), halves.data(), out_values);
          const auto ff = static_cast<uint64_t>(f);
          if (!(*writer)
                   ->Write("features", ff * out_values * 2, halves.data(), out_values * 2)
                   .ok() ||
              !(*writer)->Write("valid", ff * valid.size(), valid.data(), valid.size()).ok())
            return 1;
        }
        if (!(*writer)->Finish().ok()) return 1;
        ours = std::min(ours, Seconds(t0, Clock::now()));
      }
      {
        const auto t0 = Clock::now();
        for (int f = 0; f < frames; ++f) {
          const std::vector<float>& in = inputs[static_cast<size_t>(f) % inputs.size()];
          for (int64_t v = 0; v < kViews; ++v) {
            resampler.Run(in.data() + v * per_view_in, nullptr, resampled.data() + v * per_view_out,
                          valid.data() + v * g * g);
          }
          giftprep::FloatsToHalves(resampled.data(), halves.data(), out_values);
        }
        compute = std::min(compute, Seconds(t0, Clock::now()));
      }
      {
        const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        const auto t0 = Clock::now();
        for (int f = 0; f < frames; ++f) {
          WriteAll(fd, halves.data(), out_values * 2);
          WriteAll(fd, valid.data(), valid.size());
        }
        ::fsync(fd);
        limit = std::min(limit, Seconds(t0, Clock::now()));
        ::close(fd);
      }
    }
    std::filesystem::remove(path);
    // (b): torch on the same sizes, timed inside Python (interpreter start excluded).
    const std::string cmd = "/usr/bin/python3 " + source_dir +
                            "/tests/bench/teacher_bench_torch.py " + std::to_string(g) + " " +
                            std::to_string(frames);
    double torch_s = -1;
    if (FILE* p = ::popen(cmd.c_str(), "r")) {
      if (std::fscanf(p, "%lf", &torch_s) != 1) torch_s = -1;
      ::pclose(p);
    }
    const double total_in = static_cast<double>(in_bytes) * frames / 1e9;
    const double ours_gbs = total_in / ours, limit_gbs = total_in / limit;
    const double torch_gbs = torch_s > 0 ? total_in / torch_s : 0;
    std::printf("%lldx%-4lld %12.2f %12.2f %12.2f %10.2f %10.2f %14.2f\n",
                static_cast<long long>(g), static_cast<long long>(g), ours_gbs, limit_gbs,
                torch_gbs, ours_gbs / limit_gbs, torch_gbs > 0 ? ours_gbs / torch_gbs : 0.0,
                total_in / compute);
  }
  return 0;
}

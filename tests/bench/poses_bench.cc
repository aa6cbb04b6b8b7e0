// giftprep-poses-bench [--world DIR] [--dump DIR] [--smooth-frames N]
//
// Benchmark of the object_poses estimator; prints figures, is not a test.
//  1. Per-frame registration time per object with a warm start, on the sample RGB-D episodes
//     (generated with giftprep-samples unless --world names a generated sample world; with the
//     carry_occlude task, which reads ../shared's robosuite meshes): every
//     model-based object, every frame from the second on, starting from the previous frame's
//     true pose; at most cleanup.max_points (5,000) observed points. Accuracy of that single
//     registration against the truth, with and without the silhouette (free-space) term.
//  2. Smoothing time of a synthetic 3,000-frame track (rest, grasp and carry, rest; noisy
//     measurements with gaps and outliers), before/after errors.
//  3. --dump DIR: the same frames for tests/bench/poses_open3d.py (Open3D point-to-plane ICP):
//     DIR/index.json, one model cloud (points + normals) and one observed cloud per frame as .npy.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "stages/object_poses/estimator.h"
#include "stages/object_poses/geometry.h"
#include "stages/object_poses/observation.h"
#include "stages/object_poses/registration.h"
#include "stages/object_poses/smoother.h"
#include "tests/stages/object_poses/sample_episode.h"
#include "tests/support/process.h"

namespace {

namespace fs = std::filesystem;
namespace op = giftprep::object_poses;
using giftprep::testing::SampleEpisode;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

constexpr double kDeg = 180.0 / std::numbers::pi;

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  return i + 1 < v.size() ? v[i] + (pos - i) * (v[i + 1] - v[i]) : v[i];
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? std::nan("") : s / v.size();
}

// NumPy format 1.0, little-endian float32, C order.
void WriteNpy(const fs::path& path, const std::vector<float>& data, size_t rows, size_t cols) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" +
                       std::to_string(rows) + ", " + std::to_string(cols) + "), }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::ofstream out(path, std::ios::binary);
  out.write("\x93NUMPY\x01\x00", 8);
  const uint16_t len = static_cast<uint16_t>(header.size());
  out.put(static_cast<char>(len & 0xff));
  out.put(static_cast<char>(len >> 8));
  out << header;
  out.write(reinterpret_cast<const char*>(data.data()),
            static_cast<std::streamsize>(data.size() * sizeof(float)));
}

json Matrix(const Eigen::Isometry3d& t) {
  json m = json::array();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) m.push_back(t.matrix()(r, c));
  }
  return m;
}

json SymmetryJson(const op::Symmetry& s) {
  const char* kind = s.kind == op::Symmetry::Kind::kNone         ? "none"
                     : s.kind == op::Symmetry::Kind::kContinuous ? "continuous"
                                                                 : "discrete";
  return {{"type", kind}, {"axis", {s.axis.x(), s.axis.y(), s.axis.z()}}, {"order", s.order}};
}

struct Accuracy {
  std::vector<double> translation_m, rotation_rad, ms, iterations;
};

void PrintAccuracy(const char* what, const Accuracy& a) {
  std::printf(
      "  %-40s n %4zu | time median %5.2f p95 %5.2f mean %5.2f ms, iterations median %.0f"
      " | t median %.2f p95 %.2f mm | r median %.2f p95 %.2f deg\n",
      what, a.ms.size(), Percentile(a.ms, 0.5), Percentile(a.ms, 0.95), Mean(a.ms),
      Percentile(a.iterations, 0.5), 1e3 * Percentile(a.translation_m, 0.5),
      1e3 * Percentile(a.translation_m, 0.95), kDeg * Percentile(a.rotation_rad, 0.5),
      kDeg * Percentile(a.rotation_rad, 0.95));
}

void RegistrationBench(const fs::path& world, const fs::path& dump) {
  const op::EstimatorOptions options;
  op::EstimatorOptions::Icp plain = options.icp;
  plain.silhouette_weight = 0;
  Accuracy ours, ours_plain;
  std::vector<double> cleanup_ms, points;
  json index = {{"icp",
                 {{"max_correspondence_m", options.icp.max_correspondence_m},
                  {"max_iterations", options.icp.max_iterations},
                  {"loss_scale_m", options.icp.loss_scale_m}}},
                {"frames", json::array()},
                {"models", json::object()}};
  if (!dump.empty()) fs::create_directories(dump);
  int model_count = 0, frame_count = 0;
  for (const char* task : {"pick_place", "open_drawer", "bimanual_insert", "carry_occlude"}) {
    if (!fs::is_directory(world / "rgbd" / task)) continue;
    for (const fs::path& dir : fs::directory_iterator(world / "rgbd" / task)) {
      auto ep = giftprep::testing::LoadSampleEpisode(dir);
      if (!ep.ok()) {
        std::fprintf(stderr, "%s\n", ep.status().message().c_str());
        std::exit(1);
      }
      const auto rays = op::ComputePixelRays(ep->camera);
      const op::EpisodeInput input = ep->Input(true);
      const Eigen::Vector3d camera = ep->world_from_cam.translation();
      for (const op::ObjectSpec& spec : ep->objects) {
        auto mesh = op::LoadMeshModel(*spec.mesh);
        if (!mesh.ok()) std::exit(1);
        const op::ModelIndex model(op::BuildModelCloud(*mesh, options.model));
        const std::string model_key =
            (dir.parent_path().filename() / dir.filename()).string() + "/" + spec.name;
        std::string model_file;
        if (!dump.empty()) {
          model_file = "model_" + std::to_string(model_count++) + ".npy";
          std::vector<float> data;
          for (size_t i = 0; i < model.cloud().points.size(); ++i) {
            for (int c = 0; c < 3; ++c) data.push_back(model.cloud().points[i][c]);
            for (int c = 0; c < 3; ++c) data.push_back(model.cloud().normals[i][c]);
          }
          WriteNpy(dump / model_file, data, model.cloud().points.size(), 6);
          index["models"][model_key] = {{"file", model_file},
                                        {"symmetry", SymmetryJson(spec.symmetry)}};
        }
        for (int k = 1; k < ep->num_frames(); ++k) {
          op::CleanupCounts counts;
          const auto t0 = Clock::now();
          const op::PointCloud cloud = op::CleanObservation(
              ep->camera, *rays, input.frames[k], spec.instance_id, options.cleanup, &counts);
          const op::Silhouette silhouette =
              op::BuildSilhouette(ep->camera, input.frames[k], spec.instance_id, 40);
          const auto t1 = Clock::now();
          if (counts.points < options.min_visible_points) continue;
          cleanup_ms.push_back(Ms(t0, t1));
          points.push_back(counts.points);
          const Eigen::Isometry3d start = ep->truth[k - 1].at(spec.name);
          const Eigen::Isometry3d& truth = ep->truth[k].at(spec.name);
          const auto run = [&](const op::EstimatorOptions::Icp& icp, const op::Silhouette* s,
                               Accuracy& acc) {
            const auto a = Clock::now();
            const op::RegistrationResult fit = op::RegisterPointToPlane(
                model, cloud.points, camera, start, icp, icp.max_iterations, s);
            acc.ms.push_back(Ms(a, Clock::now()));
            acc.iterations.push_back(fit.iterations);
            acc.translation_m.push_back(
                (fit.world_from_object.translation() - truth.translation()).norm());
            acc.rotation_rad.push_back(op::RotationErrorModuloSymmetry(
                fit.world_from_object.linear(), truth.linear(), spec.symmetry));
            return fit;
          };
          const op::RegistrationResult fit =
              run(options.icp, op::MaskFollowsEdge(silhouette) ? &silhouette : nullptr, ours);
          const op::RegistrationResult fit_plain = run(plain, nullptr, ours_plain);
          if (!dump.empty()) {
            const std::string file = "obs_" + std::to_string(frame_count++) + ".npy";
            std::vector<float> data;
            for (const auto& p : cloud.points) data.insert(data.end(), {p.x(), p.y(), p.z()});
            WriteNpy(dump / file, data, cloud.points.size(), 3);
            index["frames"].push_back(
                {{"model", model_key},
                 {"observed", file},
                 {"frame", k},
                 {"initial_world_from_object", Matrix(start)},
                 {"truth_world_from_object", Matrix(truth)},
                 {"ours_world_from_object", Matrix(fit.world_from_object)},
                 {"ours_ms", ours.ms.back()},
                 {"ours_plain_world_from_object", Matrix(fit_plain.world_from_object)},
                 {"ours_plain_ms", ours_plain.ms.back()}});
          }
        }
      }
    }
  }
  std::printf(
      "registration with a warm start (the previous frame's true pose), %zu object-frames,"
      " observed points median %.0f max %.0f (cap %d):\n",
      ours.ms.size(), Percentile(points, 0.5), Percentile(points, 1.0), options.cleanup.max_points);
  PrintAccuracy("ours: point-to-plane + silhouette term", ours);
  PrintAccuracy("ours: point-to-plane only", ours_plain);
  std::printf(
      "  clean-up per object-frame (mask, depth, voxel, outliers, silhouette map): median"
      " %.2f ms p95 %.2f ms\n",
      Percentile(cleanup_ms, 0.5), Percentile(cleanup_ms, 0.95));
  std::printf("  per-frame registration target <= 30 ms at <= 5k points: %s (p95 %.2f ms)\n",
              Percentile(ours.ms, 0.95) <= 30 ? "met" : "NOT met", Percentile(ours.ms, 0.95));
  if (!dump.empty()) {
    std::ofstream(dump / "index.json") << index.dump(1);
    std::printf("  dumped %d frames and %d models to %s\n", frame_count, model_count,
                dump.string().c_str());
  }
}

// A synthetic track: still, carried by a gripper along a smooth arc, still again; measurements
// with 1 mm / 0.5° noise, 5% of frames missing, 2% gross outliers.
void SmoothingBench(int n) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0, 1);
  std::uniform_real_distribution<double> u(0, 1);
  const op::EstimatorOptions options;
  std::vector<Eigen::Isometry3d> truth(n), ee(n);
  const int grasp = n / 3, release = 2 * n / 3;
  Eigen::Isometry3d ee_from_object = Eigen::Isometry3d::Identity();
  ee_from_object.translation() = Eigen::Vector3d(0, 0, 0.02);
  for (int k = 0; k < n; ++k) {
    const double s = std::clamp(double(k - grasp) / (release - grasp), 0.0, 1.0);
    const double phase = 0.5 - 0.5 * std::cos(std::numbers::pi * s);  // smooth start and stop
    Eigen::Isometry3d e = Eigen::Isometry3d::Identity();
    e.linear() = Eigen::AngleAxisd(1.2 * phase, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    e.translation() = Eigen::Vector3d(0.4 * std::cos(phase), 0.4 * std::sin(phase),
                                      0.85 + 0.1 * std::sin(std::numbers::pi * phase));
    ee[k] = e;
    truth[k] = e * ee_from_object;
  }
  std::vector<op::SmootherFrame> frames(n);
  std::vector<double> raw_t;
  Eigen::Matrix<double, 6, 6> info = Eigen::Matrix<double, 6, 6>::Zero();
  info.diagonal() << 1 / std::pow(0.5 / kDeg, 2), 1 / std::pow(0.5 / kDeg, 2),
      1 / std::pow(0.5 / kDeg, 2), 1e6, 1e6, 1e6;
  const Eigen::Matrix<double, 6, 6> sqrt_info =
      op::MeasurementSqrtInformation(info, options.smoothing);
  for (int k = 0; k < n; ++k) {
    op::SmootherFrame& f = frames[k];
    if (u(rng) >= 0.05 || k == 0 || k == n - 1) {
      Eigen::Isometry3d m = truth[k];
      const double scale = u(rng) < 0.02 ? 30.0 : 1.0;  // outliers
      m.translation() += scale * 0.001 * Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
      m.linear() = m.linear() * op::ExpSo3(scale * (0.5 / kDeg) *
                                           Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
      f.measurement = op::TrackMeasurement{m, sqrt_info};
      f.initial = m;
      raw_t.push_back((m.translation() - truth[k].translation()).norm());
    } else {
      f.initial = k > 0 ? frames[k - 1].initial : truth[k];
    }
    if (k + 1 < n && k >= grasp && k < release) f.latch_to_next = std::make_pair(ee[k], ee[k + 1]);
  }
  std::vector<double> times;
  std::vector<Eigen::Isometry3d> out;
  op::SmootherReport report;
  for (int rep = 0; rep < 5; ++rep) {
    const auto t0 = Clock::now();
    auto r = op::SmoothTrack(frames, options.smoothing, &report);
    times.push_back(Ms(t0, Clock::now()));
    if (!r.ok()) {
      std::fprintf(stderr, "%s\n", r.status().message().c_str());
      std::exit(1);
    }
    out = *r;
  }
  std::vector<double> t_err, r_err;
  for (int k = 0; k < n; ++k) {
    t_err.push_back((out[k].translation() - truth[k].translation()).norm());
    r_err.push_back(op::RotationAngle(out[k].linear(), truth[k].linear()));
  }
  std::printf(
      "smoothing a %d-frame track (Ceres, SPARSE_NORMAL_CHOLESKY on SuiteSparse, %d "
      "iterations): median %.1f ms, min %.1f ms over 5 runs (target <= 500 ms: %s)\n",
      n, report.iterations, Percentile(times, 0.5), Percentile(times, 0.0),
      Percentile(times, 0.5) <= 500 ? "met" : "NOT met");
  std::printf(
      "  translation error: measurements median %.2f p95 %.2f mm -> smoothed median %.2f "
      "p95 %.2f mm; rotation smoothed median %.2f p95 %.2f deg\n",
      1e3 * Percentile(raw_t, 0.5), 1e3 * Percentile(raw_t, 0.95), 1e3 * Percentile(t_err, 0.5),
      1e3 * Percentile(t_err, 0.95), kDeg * Percentile(r_err, 0.5), kDeg * Percentile(r_err, 0.95));
}

fs::path SelfDir() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n <= 0) return fs::current_path();
  buf[n] = 0;
  return fs::path(buf).parent_path();
}

}  // namespace

int main(int argc, char** argv) {
  fs::path world, dump;
  int smooth_frames = 3000;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--world" && i + 1 < argc) {
      world = argv[++i];
    } else if (a == "--dump" && i + 1 < argc) {
      dump = argv[++i];
    } else if (a == "--smooth-frames" && i + 1 < argc) {
      smooth_frames = std::max(3, std::atoi(argv[++i]));
    } else {
      std::fprintf(stderr,
                   "usage: giftprep-poses-bench [--world DIR] [--dump DIR] [--smooth-frames N]\n");
      return 2;
    }
  }
  std::unique_ptr<giftprep::testing::TempDir> temp;
  if (world.empty()) {
    temp = std::make_unique<giftprep::testing::TempDir>();
    world = temp->path() / "world";
    const auto gen = giftprep::testing::RunCommand(
        {(SelfDir() / "giftprep-samples").string(), world.string(), "--tasks",
         "pick_place,open_drawer,bimanual_insert,carry_occlude", "--demos", "2"});
    if (gen.exit_code != 0) {
      std::fprintf(stderr, "giftprep-samples failed: %s\n", gen.err.c_str());
      return 1;
    }
  }
  RegistrationBench(world, dump);
  SmoothingBench(smooth_frames);
  return 0;
}

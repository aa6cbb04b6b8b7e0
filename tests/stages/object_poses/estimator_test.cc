// object_poses estimator: accuracy on the generated RGB-D samples (D435-like noise,
// gripper occlusion) against their ground truth, model-based and model-free, and bad inputs.
//
// Errors, per object and frame, over every frame of every sample episode:
// - model-based: translation ‖t_est − t_gt‖; rotation = the geodesic angle for the non-symmetric
//   objects (wooden_cabinet_1, large; yellow_block_1, a 6 cm L), modulo the object's symmetry
//   for the others (discrete: minimum
//   over the 2π/order rotations about the axis; continuous: angle between the symmetry axes).
// - model-free: the tracking error of the first-frame centroid point c0 (the estimate's
//   object-frame origin): ‖est(t)·c0 − gt(t)·gt(0)⁻¹·est(0)·c0‖.
#include "stages/object_poses/estimator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "stages/object_poses/geometry.h"
#include "stages/object_poses/grasp_consistency.h"
#include "stages/object_poses/observation.h"
#include "stages/object_poses/registration.h"
#include "stages/object_poses/smoother.h"
#include "stages/object_poses/visibility.h"
#include "tests/stages/object_poses/sample_episode.h"
#include "tests/support/process.h"
#include "tests/support/shared_data.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
namespace op = object_poses;

constexpr double kDeg = 180.0 / std::numbers::pi;

// The sample world, generated once per test binary (GIFTPREP_POSES_SAMPLE_WORLD: an already
// generated one, to iterate quickly).
const fs::path& World() {
  static TempDir dir;
  static const fs::path world = [] {
    if (const char* given = std::getenv("GIFTPREP_POSES_SAMPLE_WORLD")) return fs::path(given);
    const fs::path w = dir.path() / "world";
    CommandResult gen = RunCommand({BinaryPath("giftprep-samples").string(), w.string(), "--tasks",
                                    "pick_place,open_drawer,bimanual_insert", "--demos", "2"});
    EXPECT_EQ(gen.exit_code, 0) << gen.err;
    return w;
  }();
  return world;
}

std::vector<fs::path> EpisodeDirs() {
  std::vector<fs::path> out;
  for (const char* task : {"pick_place", "open_drawer", "bimanual_insert"}) {
    for (int d = 0; d < 2; ++d)
      out.push_back(World() / "rgbd" / task / ("demo_" + std::to_string(d)));
  }
  return out;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - i;
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

struct Errors {
  std::vector<double> translation_m, rotation_rad, rotation_geometric_rad;
  void Append(const Errors& o) {
    translation_m.insert(translation_m.end(), o.translation_m.begin(), o.translation_m.end());
    rotation_rad.insert(rotation_rad.end(), o.rotation_rad.begin(), o.rotation_rad.end());
    rotation_geometric_rad.insert(rotation_geometric_rad.end(), o.rotation_geometric_rad.begin(),
                                  o.rotation_geometric_rad.end());
  }
};

// The rotations about the mesh's centre that map it onto itself, among the 24 that permute the
// object axes (a cube's group): the symmetries the mesh has beyond the declared ones (a cube's
// other faces, a centred cylinder upside down).
std::vector<Eigen::Isometry3d> MeshSymmetries(const fs::path& mesh_path) {
  auto mesh = op::LoadMeshModel(mesh_path);
  EXPECT_TRUE(mesh.ok()) << mesh.status().message();
  const op::ModelIndex model(op::BuildModelCloud(*mesh, op::EstimatorOptions{}.model));
  std::vector<Eigen::Isometry3d> out;
  for (int a = 0; a < 3; ++a) {
    for (const double sa : {1.0, -1.0}) {
      for (int b = 0; b < 3; ++b) {
        if (b == a) continue;
        for (const double sb : {1.0, -1.0}) {
          Eigen::Matrix3d r;
          r.col(0) = sa * Eigen::Vector3d::Unit(a);
          r.col(1) = sb * Eigen::Vector3d::Unit(b);
          r.col(2) = r.col(0).cross(r.col(1));
          Eigen::Isometry3d s = Eigen::Isometry3d::Identity();
          s.linear() = r;
          s.translation() = model.center() - r * model.center();
          if (op::ModelMapsOntoItself(model, s)) out.push_back(s);
        }
      }
    }
  }
  return out;
}

// Rotation errors modulo the declared symmetry (`rotation_rad`) and modulo the declared and the
// mesh's own symmetries (`rotation_geometric_rad`, what depth can observe at best).
Errors ModelBasedErrors(const SampleEpisode& ep, const op::ObjectTrack& track,
                        const op::ObjectSpec& spec) {
  const std::vector<Eigen::Isometry3d> mesh_symmetries = MeshSymmetries(*spec.mesh);
  Errors e;
  for (int k = 0; k < ep.num_frames(); ++k) {
    const Eigen::Isometry3d& gt = ep.truth[k].at(track.name);
    const Eigen::Isometry3d& est = track.world_from_object[k];
    e.translation_m.push_back((est.translation() - gt.translation()).norm());
    e.rotation_rad.push_back(
        op::RotationErrorModuloSymmetry(est.linear(), gt.linear(), spec.symmetry));
    double geometric = e.rotation_rad.back();
    for (const Eigen::Isometry3d& s : mesh_symmetries) {
      geometric = std::min(geometric, op::RotationErrorModuloSymmetry(
                                          est.linear(), (gt * s).linear(), spec.symmetry));
    }
    e.rotation_geometric_rad.push_back(geometric);
  }
  return e;
}

std::vector<double> CentroidTrackingErrors(const SampleEpisode& ep, const op::ObjectTrack& track) {
  std::vector<double> out;
  const Eigen::Vector3d c0 = Eigen::Vector3d::Zero();  // the estimate's object-frame origin
  const Eigen::Isometry3d& gt0 = ep.truth[0].at(track.name);
  const Eigen::Vector3d point_world0 = track.world_from_object[0] * c0;
  for (int k = 0; k < ep.num_frames(); ++k) {
    const Eigen::Vector3d est = track.world_from_object[k] * c0;
    const Eigen::Vector3d want = ep.truth[k].at(track.name) * (gt0.inverse() * point_world0);
    out.push_back((est - want).norm());
  }
  return out;
}

const op::ObjectSpec& Spec(const SampleEpisode& ep, const std::string& name) {
  for (const auto& o : ep.objects) {
    if (o.name == name) return o;
  }
  ADD_FAILURE() << "no object " << name;
  return ep.objects.front();
}

int CountFlag(const op::ObjectTrack& t, op::PoseFlag f) {
  return static_cast<int>(std::count_if(t.quality.begin(), t.quality.end(),
                                        [&](const op::FrameQuality& q) { return q.flag == f; }));
}

// The model-based estimator on every sample episode, run once for the two tests below.
struct ModelBasedRun {
  Errors non_symmetric, symmetric;
  std::map<std::string, Errors> per_non_symmetric_object;
};

const ModelBasedRun& RunModelBased() {
  static const ModelBasedRun run = [] {
    ModelBasedRun r;
    double frames_ms = 0;
    int object_frames = 0;
    for (const fs::path& dir : EpisodeDirs()) {
      auto ep = LoadSampleEpisode(dir);
      EXPECT_TRUE(ep.ok()) << ep.status().message();
      if (!ep.ok()) continue;
      auto result = op::EstimateEpisode(ep->Input(/*with_meshes=*/true), op::EstimatorOptions{});
      EXPECT_TRUE(result.ok()) << result.status().message();
      if (!result.ok()) continue;
      for (const op::ObjectTrack& track : result->objects) {
        const op::ObjectSpec& spec = Spec(*ep, track.name);
        EXPECT_TRUE(track.model_based);
        for (const auto& p : track.world_from_object) {
          EXPECT_TRUE(p.matrix().allFinite()) << track.name;
        }
        const Errors e = ModelBasedErrors(*ep, track, spec);
        const double ms = track.cleanup_ms + track.init_ms + track.track_ms + track.smooth_ms;
        std::printf(
            "  %-24s %-17s ok %2d/%2d interpolated %2d | t med %4.2f p95 %5.2f mm | r med"
            " %5.2f p95 %6.2f deg | geometric r med %4.2f p95 %5.2f deg | %5.1f ms/frame\n",
            (dir.parent_path().filename() / dir.filename()).string().c_str(), track.name.c_str(),
            track.observed_frames, ep->num_frames(), CountFlag(track, op::PoseFlag::kInterpolated),
            1e3 * Percentile(e.translation_m, 0.5), 1e3 * Percentile(e.translation_m, 0.95),
            kDeg * Percentile(e.rotation_rad, 0.5), kDeg * Percentile(e.rotation_rad, 0.95),
            kDeg * Percentile(e.rotation_geometric_rad, 0.5),
            kDeg * Percentile(e.rotation_geometric_rad, 0.95), ms / ep->num_frames());
        if (spec.symmetry.kind == op::Symmetry::Kind::kNone) {
          r.non_symmetric.Append(e);
          r.per_non_symmetric_object[track.name].Append(e);
        } else {
          r.symmetric.Append(e);
        }
        frames_ms += ms;
        object_frames += ep->num_frames();
      }
    }
    const auto report = [](const char* what, const Errors& e) {
      std::printf(
          "%-36s n %4zu | translation median %.2f mm p95 %.2f mm | rotation median %.2f"
          " deg p95 %.2f deg | modulo the mesh's own symmetries: median %.2f deg p95 %.2f"
          " deg\n",
          what, e.translation_m.size(), 1e3 * Percentile(e.translation_m, 0.5),
          1e3 * Percentile(e.translation_m, 0.95), kDeg * Percentile(e.rotation_rad, 0.5),
          kDeg * Percentile(e.rotation_rad, 0.95), kDeg * Percentile(e.rotation_geometric_rad, 0.5),
          kDeg * Percentile(e.rotation_geometric_rad, 0.95));
    };
    for (const auto& [name, e] : r.per_non_symmetric_object) report(name.c_str(), e);
    report("non-symmetric (all)", r.non_symmetric);
    report("symmetric (modulo declared symmetry)", r.symmetric);
    std::printf("estimator time %.1f ms per object-frame (clean-up, init, tracking, smoothing)\n",
                frames_ms / std::max(1, object_frames));
    return r;
  }();
  return run;
}

// The targets, for the non-symmetric sample objects.
TEST(ObjectPosesEstimator, ModelBasedNonSymmetricMeetsTheAccuracyTargets) {
  const ModelBasedRun& run = RunModelBased();
  // Both sample objects without symmetry, each on its own and together: a large cabinet and a
  // small L-shaped block.
  EXPECT_EQ(run.per_non_symmetric_object.size(), 2u);
  std::vector<std::pair<std::string, const Errors*>> groups = {{"all", &run.non_symmetric}};
  for (const auto& [name, e] : run.per_non_symmetric_object) groups.emplace_back(name, &e);
  for (const auto& [name, e] : groups) {
    SCOPED_TRACE(name);
    ASSERT_FALSE(e->translation_m.empty());
    EXPECT_LE(Percentile(e->translation_m, 0.5), 0.002);
    EXPECT_LE(Percentile(e->translation_m, 0.95), 0.005);
    EXPECT_LE(Percentile(e->rotation_rad, 0.5) * kDeg, 1.0);
    EXPECT_LE(Percentile(e->rotation_rad, 0.95) * kDeg, 3.0);
  }
}

// The symmetric objects (the issue sets its targets for non-symmetric ones): translation to the
// same targets; rotation modulo the symmetries depth can observe at best (the samples declare
// fewer than their meshes have: a cube only about z, a centred cylinder without its flip, and no
// depth data tells those apart) to a median of 1 degree and a p95 of 5 degrees, not 3: the small
// cubes and cylinders (4 cm) tilt by 1.5-3 degrees, about 1 mm at their rims, under the D435-like
// noise. The declared-symmetry figure is printed above.
TEST(ObjectPosesEstimator, ModelBasedSymmetricStaysWithinItsBounds) {
  const Errors& symmetric = RunModelBased().symmetric;
  ASSERT_FALSE(symmetric.translation_m.empty());
  EXPECT_LE(Percentile(symmetric.translation_m, 0.5), 0.002);
  EXPECT_LE(Percentile(symmetric.translation_m, 0.95), 0.005);
  EXPECT_LE(Percentile(symmetric.rotation_geometric_rad, 0.5) * kDeg, 1.0);
  EXPECT_LE(Percentile(symmetric.rotation_geometric_rad, 0.95) * kDeg, 5.0);
}

TEST(ObjectPosesEstimator, ModelFreeTracksTheFirstFrameCentroid) {
  std::vector<double> all;
  for (const fs::path& dir : EpisodeDirs()) {
    auto ep = LoadSampleEpisode(dir);
    ASSERT_TRUE(ep.ok()) << ep.status().message();
    auto result = op::EstimateEpisode(ep->Input(/*with_meshes=*/false), op::EstimatorOptions{});
    ASSERT_TRUE(result.ok()) << result.status().message();
    for (const op::ObjectTrack& track : result->objects) {
      EXPECT_FALSE(track.model_based);
      const std::vector<double> e = CentroidTrackingErrors(*ep, track);
      std::printf(
          "  %-32s %-18s ok %3d | centroid tracking med %5.2f p95 %5.2f max %6.2f mm\n",
          dir.parent_path().filename().string().append("/").append(dir.filename().string()).c_str(),
          track.name.c_str(), track.observed_frames, 1e3 * Percentile(e, 0.5),
          1e3 * Percentile(e, 0.95), 1e3 * Percentile(e, 1.0));
      all.insert(all.end(), e.begin(), e.end());
    }
  }
  std::printf("model-free centroid tracking error: n %zu median %.2f mm p95 %.2f mm\n", all.size(),
              1e3 * Percentile(all, 0.5), 1e3 * Percentile(all, 0.95));
  EXPECT_LE(Percentile(all, 0.5), 0.003);
}

// The carry_occlude sample episodes: real robosuite meshes on the table; the gripper carries one,
// turned by 65-85 degrees, in front of the others and sets it down in front of a small box,
// which ends hidden; depth holes beside every occluder, and in demo_1 masks eroded by 2 px.
const fs::path& OcclusionWorld() {
  static TempDir dir;
  static const fs::path world = [] {
    if (const char* given = std::getenv("GIFTPREP_POSES_OCCLUSION_WORLD")) return fs::path(given);
    const fs::path assets = test_data::RobosuiteMeshAssets();
    const fs::path w = dir.path() / "world";
    CommandResult gen =
        RunCommand({BinaryPath("giftprep-samples").string(), w.string(), "--tasks", "carry_occlude",
                    "--demos", "2", "--mesh-assets", assets.string()});
    EXPECT_EQ(gen.exit_code, 0) << gen.err;
    return w;
  }();
  return world;
}

// Per-frame errors of one group of object-frames, split by the frame's flag.
struct FlaggedErrors {
  Errors ok;
  std::vector<double> uncertain_translation_m;  // frames flagged uncertain
  int frames = 0, not_ok = 0, gross_translation_ok = 0, gross_rotation_ok = 0;
  std::vector<double> rotation_sigma_rad;
  void Add(const Errors& one, size_t k, op::PoseFlag flag, double sigma = std::nan("")) {
    ++frames;
    if (std::isfinite(sigma)) rotation_sigma_rad.push_back(sigma);
    if (flag == op::PoseFlag::kUncertain) uncertain_translation_m.push_back(one.translation_m[k]);
    if (flag != op::PoseFlag::kOk) {
      ++not_ok;
      return;
    }
    const double t = one.translation_m[k], r = one.rotation_geometric_rad[k];
    ok.translation_m.push_back(t);
    ok.rotation_rad.push_back(r);
    gross_translation_ok += t > 0.010;
    gross_rotation_ok += r * kDeg > 5.0;
  }
  void Print(const std::string& what) const {
    std::printf(
        "  %-34s frames %4d not ok %5.1f%% | ok: t med %5.2f p95 %6.2f mm, r med %5.2f p95 %6.2f"
        " deg, gross %d (t) %d (r), fit rotation sigma med %.2f deg\n",
        what.c_str(), frames, 100.0 * not_ok / std::max(1, frames),
        1e3 * Percentile(ok.translation_m, 0.5), 1e3 * Percentile(ok.translation_m, 0.95),
        kDeg * Percentile(ok.rotation_rad, 0.5), kDeg * Percentile(ok.rotation_rad, 0.95),
        gross_translation_ok, gross_rotation_ok, kDeg * Percentile(rotation_sigma_rad, 0.5));
  }
};

// The condition of an object in a frame, from the truth: carried (a closed gripper within reach
// of it), else occluded (more than 10% of the model's projected area at the true pose behind
// something nearer), else clear.
std::string Condition(const SampleEpisode& ep, const op::ObjectSpec& spec, const op::ModelIndex& m,
                      int k) {
  const Eigen::Isometry3d& truth = ep.truth[k].at(spec.name);
  for (size_t e = 0; e < ep.robot[k].world_from_ee.size(); ++e) {
    if (ep.robot[k].gripper_closure[e] >= 0.3 &&
        (ep.robot[k].world_from_ee[e].translation() - truth * m.center()).norm() < 0.08)
      return "carried";
  }
  const op::FrameObservation frame{ep.depth_m[k].data(), ep.instance[k].data(), ep.world_from_cam};
  const op::ModelVisibility v = op::MeasureVisibility(m.cloud(), m.spacing(), ep.camera, frame,
                                                      spec.instance_id, truth, 0.02);
  return v.occluded_px > 0.1 * v.model_px ? "occluded" : "clear";
}

// Occlusion, holes and eroded masks, over the frames flagged ok (rotation modulo the symmetries
// the mesh has): the pedestal, the Panda base and the carried hand (whose fits, in one stretch of
// the eroded-mask demo, turn up to 6 degrees away from the grasp together: the grasp check flags
// them) meet the targets, median 2 mm / 1 degree and p95 5 mm / 3 degrees, and no frame more than
// 10 mm or 5 degrees off is flagged ok. The 2.5 cm box, a 12 x 12 pixel image, is flagged
// uncertain on nearly every frame it is measured (its fit's rotation sigma is about 4 degrees, as
// large as its error), yet its translation there is still good to 2 mm; any frame of it left ok
// meets the same bounds. The share of frames flagged not ok is printed per object and condition.
// The box, hidden at the end of the successful demo, ends flagged.
TEST(ObjectPosesEstimator, OcclusionFramesFlaggedOkAreAccurateAndGrossOnesAreFlagged) {
  std::map<std::string, FlaggedErrors> per_object, per_condition;
  int episodes = 0, hidden_at_end = 0;
  for (const char* demo : {"demo_0", "demo_1"}) {
    const fs::path dir = OcclusionWorld() / "rgbd" / "carry_occlude" / demo;
    auto ep = LoadSampleEpisode(dir);
    ASSERT_TRUE(ep.ok()) << ep.status().message();
    ++episodes;
    // The gripper closes on the hand's 6.3 cm to a closure of 0.44 of its travel.
    op::EstimatorOptions options;
    options.grasp.closure_threshold = 0.3;
    auto result = op::EstimateEpisode(ep->Input(/*with_meshes=*/true), options);
    ASSERT_TRUE(result.ok()) << result.status().message();
    for (const op::ObjectTrack& track : result->objects) {
      const op::ObjectSpec& spec = Spec(*ep, track.name);
      auto mesh = op::LoadMeshModel(*spec.mesh);
      ASSERT_TRUE(mesh.ok());
      const op::ModelIndex model(op::BuildModelCloud(*mesh, op::EstimatorOptions{}.model));
      const Errors e = ModelBasedErrors(*ep, track, spec);
      for (int k = 0; k < ep->num_frames(); ++k) {
        const op::PoseFlag flag = track.quality[k].flag;
        per_object[track.name].Add(e, k, flag, track.quality[k].rotation_sigma_rad);
        per_condition[Condition(*ep, spec, model, k)].Add(e, k, flag);
      }
      if (track.quality.back().mask_pixels < 10) {
        ++hidden_at_end;
        EXPECT_NE(track.quality.back().flag, op::PoseFlag::kOk)
            << demo << " " << track.name << ": hidden at the end, yet flagged ok";
      }
    }
  }
  ASSERT_EQ(episodes, 2);
  EXPECT_GE(hidden_at_end, 1) << "no object ends hidden";
  std::printf("carry_occlude, frames flagged ok (rotation modulo the mesh's own symmetries):\n");
  for (const auto& [name, f] : per_condition) f.Print("condition " + name);
  const std::set<std::string> tracked = {"pedestal_1", "panda_link0_1", "panda_hand_1"};
  const std::string too_small = "small_box_1";
  EXPECT_EQ(per_object.size(), tracked.size() + 1);
  for (const auto& [name, f] : per_object) {
    f.Print(name);
    SCOPED_TRACE(name);
    ASSERT_TRUE(tracked.count(name) || name == too_small);
    EXPECT_EQ(f.gross_translation_ok, 0);
    EXPECT_EQ(f.gross_rotation_ok, 0);
    if (name == too_small) {
      const size_t measured = f.uncertain_translation_m.size() + f.ok.translation_m.size();
      EXPECT_GE(f.uncertain_translation_m.size(), 50u);
      EXPECT_GE(f.uncertain_translation_m.size(), 0.9 * measured);
      EXPECT_LE(Percentile(f.uncertain_translation_m, 0.5), 0.002);
      if (f.ok.translation_m.empty()) continue;
    }
    ASSERT_GT(f.ok.translation_m.size(), 0u);
    EXPECT_LE(Percentile(f.ok.translation_m, 0.5), 0.002);
    EXPECT_LE(Percentile(f.ok.translation_m, 0.95), 0.005);
    EXPECT_LE(Percentile(f.ok.rotation_rad, 0.5) * kDeg, 1.0);
    EXPECT_LE(Percentile(f.ok.rotation_rad, 0.95) * kDeg, 3.0);
  }
  EXPECT_TRUE(per_condition.count("occluded")) << "the data has no occluded frame";
  EXPECT_TRUE(per_condition.count("carried")) << "the data has no carried frame";
}

// The rotation most samples agree on, whatever a minority says: seven fits within a degree of
// the truth and three turned 40 degrees away (their chordal mean is 11 degrees off).
TEST(ObjectPosesEstimator, MedianRotationIgnoresAMinorityTurnedAway) {
  const Eigen::Matrix3d truth =
      Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, -0.5, 1).normalized()).toRotationMatrix();
  std::vector<Eigen::Matrix3d> samples;
  for (int i = 0; i < 7; ++i) {
    const Eigen::Vector3d axis(std::cos(i), std::sin(i), 0.3 * i - 1);
    samples.push_back(truth * Eigen::AngleAxisd(0.8 / kDeg, axis.normalized()).toRotationMatrix());
  }
  for (int i = 0; i < 3; ++i) {
    samples.push_back(truth *
                      Eigen::AngleAxisd(40 / kDeg, Eigen::Vector3d::UnitX()).toRotationMatrix());
  }
  const Eigen::Matrix3d median = op::MedianRotation(samples);
  EXPECT_LT(kDeg * Eigen::AngleAxisd(truth.transpose() * median).angle(), 1.0);
  EXPECT_NEAR(median.determinant(), 1.0, 1e-9);
  EXPECT_TRUE(op::MedianRotation({}).isIdentity());
}

// The grasp check on plain fits of a held stretch (40 frames, the fits within half a degree
// and a millimetre of the grasp): a run in the middle that turns away together (up to 6 degrees)
// leaves it; a run that ends the stretch turned 12 degrees, and agrees within itself, is a slip
// and is kept; too few fits, or no majority, leave nothing to check against.
TEST(ObjectPosesEstimator, GraspConsistencyFlagsADriftAndKeepsASlip) {
  Eigen::Isometry3d grasp = Eigen::Isometry3d::Identity();
  grasp.linear() = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  grasp.translation() = Eigen::Vector3d(0, 0.01, 0.09);
  const Eigen::Vector3d center(0.01, 0, 0.02);
  const auto turned = [&](int k, double deg) {
    const Eigen::Vector3d wobble(std::cos(k), std::sin(k), 0.5);
    Eigen::Isometry3d p = grasp;
    p.linear() = p.linear() * Eigen::AngleAxisd(0.5 / kDeg, wobble.normalized()) *
                 Eigen::AngleAxisd(deg / kDeg, Eigen::Vector3d::UnitY());
    p.translation() += 0.001 * wobble.normalized();
    return p;
  };
  const auto check = [&](const std::vector<op::HeldFit>& fits) {
    return op::CheckGraspConsistency(fits, center, op::Symmetry::None(), 0.05, 0.005);
  };
  std::vector<op::HeldFit> drift, slip;
  for (int k = 0; k < 40; ++k) {
    const double drift_deg = k >= 15 && k < 25 ? 6.0 * std::sin((k - 14) * 0.3) : 0.0;
    drift.push_back({turned(k, drift_deg), 0.01});
    slip.push_back({turned(k, k >= 30 ? 12.0 : 0.0), 0.01});
  }
  const op::GraspConsistency d = check(drift);
  ASSERT_TRUE(d.has_consensus);
  EXPECT_LT(op::RotationErrorModuloSymmetry(d.grasp.linear(), grasp.linear(), {}) * kDeg, 0.5);
  int left = 0;
  for (int k = 0; k < 40; ++k) {
    left += d.leaves[k];
    if (k < 15 || k >= 25) {
      EXPECT_FALSE(d.leaves[k]) << k;
    }
  }
  EXPECT_GE(left, 6);
  const op::GraspConsistency s = check(slip);
  ASSERT_TRUE(s.has_consensus);
  for (int k = 0; k < 40; ++k) EXPECT_FALSE(s.leaves[k]) << k;
  EXPECT_FALSE(check(std::vector<op::HeldFit>(drift.begin(), drift.begin() + 9)).has_consensus);
  std::vector<op::HeldFit> split = drift;  // half of it turned 20 degrees: no majority
  for (int k = 0; k < 20; ++k) split[k].ee_from_object = turned(k, 20);
  EXPECT_FALSE(check(split).has_consensus);
}

// The evidence of a frame about a pose, on a synthetic view: a 10 cm square plate facing the
// camera 1 m away, with depth and mask drawn by hand.
TEST(ObjectPosesEstimator, VisibilityClassifiesEveryCoveredPixel) {
  op::CameraModel camera{.width = 100, .height = 100, .fx = 100, .fy = 100, .cx = 49.5, .cy = 49.5};
  op::PointCloud plate;  // the plate's front face, normals towards the camera (-z)
  for (double x = -0.05; x <= 0.05; x += 0.002) {
    for (double y = -0.05; y <= 0.05; y += 0.002) {
      plate.points.emplace_back(x, y, 0);
      plate.normals.emplace_back(0, 0, -1);
    }
  }
  Eigen::Isometry3d world_from_plate = Eigen::Isometry3d::Identity();
  world_from_plate.translation() = Eigen::Vector3d(0, 0, 1);
  std::vector<float> depth(100 * 100, 2.0f);  // a wall 2 m away
  std::vector<uint16_t> mask(100 * 100, 0);
  // The plate covers about u, v in [45, 54]: its left half is seen, its right half hidden by
  // something 0.5 m away, except the right half's bottom rows, which are a hole.
  for (int v = 45; v <= 54; ++v) {
    for (int u = 45; u <= 54; ++u) {
      const size_t i = static_cast<size_t>(v) * 100 + u;
      if (u < 50) {
        depth[i] = 1.0f;
        mask[i] = 7;
      } else {
        depth[i] = v >= 52 ? 0.0f : 0.5f;
      }
    }
  }
  const op::FrameObservation frame{depth.data(), mask.data(), Eigen::Isometry3d::Identity()};
  const op::ModelVisibility at_truth =
      op::MeasureVisibility(plate, 0.002, camera, frame, 7, world_from_plate, 0.02);
  EXPECT_EQ(at_truth.mask_px, 50);
  EXPECT_EQ(at_truth.seen_px, 50);
  EXPECT_EQ(at_truth.mask_covered_px, 50);
  EXPECT_EQ(at_truth.free_space_px, 0);
  EXPECT_GT(at_truth.occluded_px, 20);
  EXPECT_GT(at_truth.unknown_px, 10);  // the hole, and the rim
  EXPECT_NEAR(at_truth.visible_fraction(), 0.45, 0.1);
  // Slid 10 cm to the left, the plate lies over the wall, which the camera sees behind it: free
  // space, and the mask is left uncovered.
  Eigen::Isometry3d slid = world_from_plate;
  slid.translation().x() -= 0.1;
  const op::ModelVisibility off = op::MeasureVisibility(plate, 0.002, camera, frame, 7, slid, 0.02);
  EXPECT_GT(off.free_space_fraction(), 0.3);
  EXPECT_LT(off.mask_covered_fraction(), 0.2);
  // No pose can show more of it than its mask: the bound at the truth.
  EXPECT_NEAR(op::VisibleFractionBound(plate, 0.002, camera, frame, 7, world_from_plate),
              50.0 / at_truth.model_px, 1e-9);
}

// A ball in front of a wall whose mask stops 3 px short of its right edge, where the depth has
// holes (a grazing surface): the shadow fill gives those pixels the wall behind, so the free-space
// term sees through the ball's right rim and pulls it left, against what the depth says. From
// the true pose, the registration keeps the pose the depth prefers (with the term alone obeyed,
// the ball moves 1 mm).
TEST(ObjectPosesEstimator, FreeSpaceTermDoesNotPullAgainstTheDepth) {
  constexpr int kSize = 160;
  constexpr double kRadiusM = 0.04, kWallM = 1.0;
  const op::CameraModel camera{
      .width = kSize, .height = kSize, .fx = 200, .fy = 200, .cx = 79.5, .cy = 79.5};
  const Eigen::Vector3d center(0, 0, 0.6);
  op::PointCloud ball;  // a Fibonacci sphere, outward normals
  constexpr int kSamples = 6000;
  for (int i = 0; i < kSamples; ++i) {
    const double z = 1 - 2 * (i + 0.5) / kSamples, r = std::sqrt(1 - z * z);
    const double phi = i * std::numbers::pi * (3 - std::sqrt(5.0));
    const Eigen::Vector3f n(r * std::cos(phi), r * std::sin(phi), z);
    ball.points.push_back(kRadiusM * n);
    ball.normals.push_back(n);
  }
  const op::ModelIndex model(std::move(ball));
  std::vector<float> depth(kSize * kSize, kWallM);
  std::vector<uint16_t> mask(kSize * kSize, 0);
  std::vector<int> right_edge(kSize, -1);  // per row, the ball's rightmost pixel
  for (int v = 0; v < kSize; ++v) {
    for (int u = 0; u < kSize; ++u) {
      const Eigen::Vector3d ray =
          Eigen::Vector3d((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1).normalized();
      const double b = ray.dot(center), c = center.squaredNorm() - kRadiusM * kRadiusM;
      if (b * b - c < 0) continue;
      depth[v * kSize + u] = static_cast<float>((b - std::sqrt(b * b - c)) * ray.z());
      mask[v * kSize + u] = 3;
      right_edge[v] = u;
    }
  }
  op::Points observed;
  for (int v = 0; v < kSize; ++v) {
    for (int u = std::max(0, right_edge[v] - 2); u <= right_edge[v] && right_edge[v] >= 0; ++u) {
      mask[v * kSize + u] = 0;
      depth[v * kSize + u] = 0;
    }
    for (int u = 0; u < kSize; ++u) {
      if (mask[v * kSize + u] == 0) continue;
      const float z = depth[v * kSize + u];
      observed.emplace_back(z * (u - camera.cx) / camera.fx, z * (v - camera.cy) / camera.fy, z);
    }
  }
  const op::FrameObservation frame{depth.data(), mask.data(), Eigen::Isometry3d::Identity()};
  const op::Silhouette silhouette = op::BuildSilhouette(camera, frame, 3, 40);
  ASSERT_TRUE(op::MaskFollowsEdge(silhouette)) << silhouette.border_continuation;
  Eigen::Isometry3d truth = Eigen::Isometry3d::Identity();
  truth.translation() = center;
  const op::EstimatorOptions options;
  const op::RegistrationResult fit =
      op::RegisterPointToPlane(model, observed, Eigen::Vector3d::Zero(), truth, options.icp,
                               options.icp.max_iterations, &silhouette);
  const double moved_m = (fit.world_from_object.translation() - center).norm();
  EXPECT_LT(moved_m, 0.00025) << "moved " << 1e3 * moved_m << " mm";
  EXPECT_LE(
      fit.depth_score,
      op::EvaluatePose(model, observed, Eigen::Vector3d::Zero(), truth, options.icp).depth_score +
          0.005);
  EXPECT_GT(fit.silhouette_violations, 0);  // the term saw the rim and was overruled
}

// With the default options, the grasp latch holds a carried object's pose through two glitched
// fits (8 degrees off), and the smoothed track still follows a real slip of the object in the
// gripper (12 degrees at once) within three frames: the latch's robust loss gives way to a step
// the measurements agree on.
TEST(ObjectPosesEstimator, SmootherHoldsTheGraspThroughAGlitchAndFollowsASlip) {
  constexpr int kFrames = 80, kSlipFrame = 60;
  const auto rotation = [](double deg, const Eigen::Vector3d& axis) {
    return Eigen::AngleAxisd(deg / kDeg, axis.normalized()).toRotationMatrix();
  };
  Eigen::Isometry3d ee_from_object = Eigen::Isometry3d::Identity();
  ee_from_object.translation() = Eigen::Vector3d(0, 0, 0.1);
  Eigen::Isometry3d slipped = ee_from_object;
  slipped.linear() = rotation(12, Eigen::Vector3d::UnitX());
  const op::EstimatorOptions options;
  Eigen::Matrix<double, 6, 1> information;
  const double sigma_rad = 0.6 / kDeg, sigma_m = 0.0005;  // a typical carried-frame fit
  information << Eigen::Vector3d::Constant(1 / (sigma_rad * sigma_rad)),
      Eigen::Vector3d::Constant(1 / (sigma_m * sigma_m));
  std::vector<Eigen::Isometry3d> ee(kFrames), truth(kFrames);
  std::vector<op::SmootherFrame> frames(kFrames);
  for (int k = 0; k < kFrames; ++k) {
    ee[k] = Eigen::Isometry3d::Identity();
    ee[k].linear() = rotation(1.0 * k, Eigen::Vector3d(0.3, 0.2, 1));  // turning as it carries
    ee[k].translation() = Eigen::Vector3d(0.4 + 0.003 * k, 0.1, 0.2 + 0.002 * k);
  }
  for (int k = 0; k < kFrames; ++k) {
    truth[k] = ee[k] * (k < kSlipFrame ? ee_from_object : slipped);
    Eigen::Isometry3d measured = truth[k];
    if (k >= 30 && k < 32) {  // two glitched fits, the grasp unchanged
      measured.linear() = measured.linear() * rotation(8, Eigen::Vector3d(0, 1, 0.2));
    }
    frames[k].measurement = op::TrackMeasurement{
        measured, op::MeasurementSqrtInformation(information.asDiagonal(), options.smoothing)};
    frames[k].initial = measured;
    if (k + 1 < kFrames) frames[k].latch_to_next = std::make_pair(ee[k], ee[k + 1]);
  }
  auto smoothed = op::SmoothTrack(frames, options.smoothing);
  ASSERT_TRUE(smoothed.ok()) << smoothed.status().message();
  std::vector<double> before_slip_deg;
  for (int k = 0; k < kFrames; ++k) {
    const double error_deg =
        kDeg * Eigen::AngleAxisd((*smoothed)[k].linear().transpose() * truth[k].linear()).angle();
    if (k < 50) before_slip_deg.push_back(error_deg);
    if (k >= kSlipFrame + 3) {
      EXPECT_LT(error_deg, 1.0) << "after the slip, frame " << k;
    }
  }
  EXPECT_LT(*std::max_element(before_slip_deg.begin(), before_slip_deg.end()), 2.5);
}

// A mask missing in a long stretch of frames: those frames are flagged (no_mask, filled by the
// smoother = interpolated), their poses finite and near the truth, never garbage.
TEST(ObjectPosesEstimator, EmptyMaskInManyFramesIsFlaggedAndInterpolated) {
  auto ep = LoadSampleEpisode(World() / "rgbd" / "pick_place" / "demo_0");
  ASSERT_TRUE(ep.ok()) << ep.status().message();
  const op::ObjectSpec& cube = Spec(*ep, "red_cube_1");    // the object that is picked
  const op::ObjectSpec& still = Spec(*ep, "blue_cube_1");  // a distractor that stays put
  const int gap_begin = 15, gap_end = 45;
  for (int k = gap_begin; k < gap_end; ++k) {
    for (uint16_t& id : ep->instance[k]) {
      if (id == cube.instance_id || id == still.instance_id) id = 0;
    }
  }
  // And one object never seen at all.
  op::EpisodeInput input = ep->Input(true);
  input.objects.push_back({"ghost", 200, std::nullopt, op::Symmetry::None()});
  // Progress counts every object-frame, in order, up to objects x frames.
  uint64_t calls = 0, last_done = 0, last_total = 0;
  bool in_order = true;
  auto result =
      op::EstimateEpisode(input, op::EstimatorOptions{}, [&](uint64_t done, uint64_t total) {
        in_order = in_order && done == last_done + 1;
        ++calls, last_done = done, last_total = total;
      });
  ASSERT_TRUE(result.ok()) << result.status().message();
  const uint64_t object_frames = input.objects.size() * input.frames.size();
  EXPECT_TRUE(in_order);
  EXPECT_EQ(calls, object_frames);
  EXPECT_EQ(last_done, object_frames);
  EXPECT_EQ(last_total, object_frames);
  for (const op::ObjectTrack& track : result->objects) {
    if (track.name == "ghost") {
      EXPECT_EQ(track.observed_frames, 0);
      for (const auto& q : track.quality) EXPECT_EQ(q.flag, op::PoseFlag::kNoMask);
      // Never measured: NaN (never a made-up pose), flagged on every frame.
      EXPECT_FALSE(track.world_from_object[0].matrix().allFinite());
      continue;
    }
    for (int k = 0; k < ep->num_frames(); ++k) {
      const op::FrameQuality& q = track.quality[k];
      EXPECT_TRUE(track.world_from_object[k].matrix().allFinite()) << track.name << " frame " << k;
      if (q.flag == op::PoseFlag::kOk) {
        EXPECT_EQ(q.measurement, op::PoseFlag::kOk);
      } else {
        EXPECT_TRUE(q.flag == op::PoseFlag::kInterpolated || q.flag == op::PoseFlag::kUncertain);
        EXPECT_NE(q.measurement, op::PoseFlag::kOk);
      }
    }
    if (track.name != cube.name && track.name != still.name) continue;
    double worst = 0;
    for (int k = gap_begin; k < gap_end; ++k) {
      EXPECT_EQ(track.quality[k].flag, op::PoseFlag::kInterpolated) << track.name << " frame " << k;
      EXPECT_EQ(track.quality[k].measurement, op::PoseFlag::kNoMask)
          << track.name << " frame " << k;
      EXPECT_EQ(track.quality[k].mask_pixels, 0);
      worst = std::max(worst, (track.world_from_object[k].translation() -
                               ep->truth[k].at(track.name).translation())
                                  .norm());
    }
    std::printf("%s: worst translation error over the %d-frame gap %.1f mm\n", track.name.c_str(),
                gap_end - gap_begin, 1e3 * worst);
    // The still object is interpolated between equal poses; the picked one is carried by the
    // gripper (grasp latch) or interpolated between its measurements.
    EXPECT_LE(worst, track.name == still.name ? 0.003 : 0.03) << track.name;
  }
}

// The end effector's distance to the object's surface: the gap to the nearest face from
// outside, 0 while the gripper is closed round it (inside the cube).
TEST(ObjectPosesEstimator, SurfaceDistanceFromTheEndEffector) {
  auto ep = LoadSampleEpisode(World() / "rgbd" / "pick_place" / "demo_0");
  ASSERT_TRUE(ep.ok()) << ep.status().message();
  auto result = op::EstimateEpisode(ep->Input(true), op::EstimatorOptions{});
  ASSERT_TRUE(result.ok()) << result.status().message();
  const op::ObjectTrack* cube = nullptr;
  for (const op::ObjectTrack& t : result->objects) {
    if (t.name == "red_cube_1") cube = &t;
  }
  ASSERT_NE(cube, nullptr);
  ASSERT_EQ(cube->ee_surface_distance_m.size(), static_cast<size_t>(ep->num_frames()));
  const double half = 0.02;  // the 4 cm cube
  int held = 0;
  for (int k = 0; k < ep->num_frames(); ++k) {
    ASSERT_EQ(cube->ee_surface_distance_m[k].size(), 1u);
    const double d = cube->ee_surface_distance_m[k][0];
    ASSERT_TRUE(std::isfinite(d)) << k;
    // From outside, between the distance to the centre less the half-diagonal and less the
    // half-side (plus the estimate's error and the surface sampling).
    const Eigen::Vector3d ee_in_cube =
        ep->truth[k].at("red_cube_1").inverse() * ep->robot[k].world_from_ee[0].translation();
    const double to_centre = ee_in_cube.norm();
    if (ee_in_cube.cwiseAbs().maxCoeff() > half + 0.01) {
      EXPECT_GE(d, to_centre - std::sqrt(3.0) * half - 0.004) << k;
      EXPECT_LE(d, to_centre - half + 0.004) << k;
    } else if (ee_in_cube.cwiseAbs().maxCoeff() < half - 0.005) {
      EXPECT_EQ(d, 0.0) << "inside, frame " << k;
      ++held;
    }
  }
  EXPECT_GT(held, 5);  // the grasp and the carry
}

TEST(ObjectPosesEstimator, AMeshThatFailsToLoadNamesTheFile) {
  TempDir dir;
  const fs::path garbage = dir.path() / "broken_mesh.obj";
  WriteText(garbage, "this is not a mesh\nf 1 2 3\n");
  auto missing = op::LoadMeshModel(dir.path() / "missing.ply");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("mesh fails to load"), std::string::npos);
  EXPECT_NE(missing.status().message().find("missing.ply"), std::string::npos)
      << missing.status().message();
  auto bad = op::LoadMeshModel(garbage);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("broken_mesh.obj"), std::string::npos)
      << bad.status().message();

  // Through the estimator: the object and the file are named.
  auto ep = LoadSampleEpisode(World() / "rgbd" / "open_drawer" / "demo_0");
  ASSERT_TRUE(ep.ok()) << ep.status().message();
  op::EpisodeInput input = ep->Input(true);
  input.objects[0].mesh = garbage;
  auto result = op::EstimateEpisode(input, op::EstimatorOptions{});
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), StatusCode::kInvalidInput);
  EXPECT_NE(result.status().message().find(input.objects[0].name), std::string::npos);
  EXPECT_NE(result.status().message().find("broken_mesh.obj"), std::string::npos)
      << result.status().message();
}

TEST(ObjectPosesEstimator, MeshFormatsLoadWithAssimp) {
  TempDir dir;
  // The same unit square (two triangles) as OBJ, ASCII PLY and ASCII STL.
  WriteText(dir.path() / "sq.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n");
  WriteText(dir.path() / "sq.ply",
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
            "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n");
  WriteText(dir.path() / "sq.stl",
            "solid sq\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\n"
            "endloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 1 0\n"
            "vertex 0 1 0\nendloop\nendfacet\nendsolid sq\n");
  for (const char* name : {"sq.obj", "sq.ply", "sq.stl"}) {
    auto mesh = op::LoadMeshModel(dir.path() / name);
    ASSERT_TRUE(mesh.ok()) << mesh.status().message();
    EXPECT_EQ(mesh->triangles.size(), 2u) << name;
    const op::PointCloud a = op::SampleMeshSurface(*mesh, 0.05, 10000, 7);
    const op::PointCloud b = op::SampleMeshSurface(*mesh, 0.05, 10000, 7);
    EXPECT_NEAR(static_cast<double>(a.points.size()), 400.0, 1.0) << name;  // 1 m² / (5 cm)²
    ASSERT_EQ(a.points.size(), b.points.size());
    for (size_t i = 0; i < a.points.size(); ++i) {
      EXPECT_EQ(a.points[i], b.points[i]) << "deterministic for a seed";
      EXPECT_NEAR(a.points[i].z(), 0, 1e-6);
      EXPECT_NEAR(a.normals[i].z(), 1, 1e-6) << "counter-clockwise = +z";
    }
  }
}

TEST(ObjectPosesEstimator, BadInputsNameTheField) {
  auto ep = LoadSampleEpisode(World() / "rgbd" / "open_drawer" / "demo_0");
  ASSERT_TRUE(ep.ok()) << ep.status().message();
  {
    op::EpisodeInput input = ep->Input(true);
    input.frames[3].world_from_cam.translation().x() = std::nan("");
    auto r = op::EstimateEpisode(input, op::EstimatorOptions{});
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().message(), "frame 3 world_from_cam is not finite");
  }
  {
    op::EpisodeInput input = ep->Input(true);
    input.frames[2].world_from_cam.linear() *= 2;
    auto r = op::EstimateEpisode(input, op::EstimatorOptions{});
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("frame 2 world_from_cam is not a rigid transform"),
              std::string::npos);
  }
  {
    op::EstimatorOptions options;
    options.icp.max_iterations = 0;
    auto r = op::EstimateEpisode(ep->Input(true), options);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().message(), "object_poses.icp.max_iterations: 0 is not in [1, 1000]");
  }
  {
    op::EstimatorOptions options;
    options.cleanup.min_depth_m = 4;
    EXPECT_EQ(options.Validate().message(),
              "object_poses.cleanup.min_depth_m: 4 must be < object_poses.cleanup.max_depth_m (3)");
    options = {};
    options.smoothing.grasp_latch_sigma_m = std::nan("");
    EXPECT_EQ(options.Validate().message(),
              "object_poses.smoothing.grasp_latch_sigma_m: NaN must be finite and > 0");
    options = {};
    options.icp.min_inlier_ratio = 1.5;
    EXPECT_EQ(options.Validate("cfg").message(), "cfg.icp.min_inlier_ratio: 1.5 is not in [0, 1]");
  }
  {
    op::EpisodeInput input = ep->Input(true);
    input.camera.distortion = {0, 0, 0};
    auto r = op::EstimateEpisode(input, op::EstimatorOptions{});
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().message(),
              "camera.distortion: 3 coefficients; OpenCV takes 4, 5, 8, 12 or 14");
  }
  {
    op::EpisodeInput input = ep->Input(true);
    input.robot[5].gripper_closure[0] = 1.5;
    auto r = op::EstimateEpisode(input, op::EstimatorOptions{});
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().message(), "frame 5 robot gripper_closure[0]: 1.5 is not in [0, 1]");
  }
  {
    op::EpisodeInput input = ep->Input(true);
    input.robot.pop_back();
    auto r = op::EstimateEpisode(input, op::EstimatorOptions{});
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("robot has"), std::string::npos) << r.status().message();
  }
  EXPECT_EQ(op::ParseRobustLoss("welsch", "object_poses.icp.loss").status().message(),
            "object_poses.icp.loss: 'welsch' is not one of none, huber, cauchy, tukey");
}

TEST(ObjectPosesEstimator, RotationErrorModuloSymmetry) {
  const Eigen::Matrix3d a = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const auto about_z = [](double angle) {
    return Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  };
  const op::Symmetry none = op::Symmetry::None();
  const op::Symmetry four = op::Symmetry::Discrete(Eigen::Vector3d::UnitZ(), 4);
  const op::Symmetry spin = op::Symmetry::Continuous(Eigen::Vector3d::UnitZ());
  const double quarter = std::numbers::pi / 2;
  EXPECT_NEAR(op::RotationErrorModuloSymmetry(a, a * about_z(quarter), none), quarter, 1e-9);
  EXPECT_NEAR(op::RotationErrorModuloSymmetry(a, a * about_z(quarter), four), 0, 1e-9);
  EXPECT_NEAR(op::RotationErrorModuloSymmetry(a, a * about_z(quarter + 0.01), four), 0.01, 1e-9);
  EXPECT_NEAR(op::RotationErrorModuloSymmetry(a, a * about_z(1.234), spin), 0, 1e-9);
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  EXPECT_NEAR(op::RotationErrorModuloSymmetry(a, a * tilt * about_z(1.0), spin), 0.2, 1e-9);
}

}  // namespace
}  // namespace giftprep::testing

// Temporary debug driver (replaced by the benchmark).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "stages/object_poses/geometry.h"
#include "stages/object_poses/observation.h"
#include "stages/object_poses/registration.h"
#include "tests/stages/object_poses/sample_episode.h"

using namespace giftprep;
namespace op = giftprep::object_poses;

int main(int argc, char** argv) {
  if (argc < 3) return 2;
  auto ep = testing::LoadSampleEpisode(argv[1]);
  if (!ep.ok()) {
    std::fprintf(stderr, "%s\n", ep.status().message().c_str());
    return 1;
  }
  const std::string name = argv[2];
  op::EstimatorOptions options;
  if (std::getenv("SW")) options.icp.silhouette_weight = std::atof(std::getenv("SW"));
  if (std::getenv("HYP")) options.init.hypotheses = std::atoi(std::getenv("HYP"));
  if (std::getenv("LOSS")) options.icp.loss = *op::ParseRobustLoss(std::getenv("LOSS"), "LOSS");
  if (std::getenv("SCALE")) options.icp.loss_scale_m = std::atof(std::getenv("SCALE"));
  if (std::getenv("MAXC")) options.icp.max_correspondence_m = std::atof(std::getenv("MAXC"));
  if (argc > 3 && std::string(argv[3]) == "track") {
    auto input = ep->Input(!std::getenv("FREE"));
    for (auto& o : input.objects) {
      if (o.name == name) { auto keep = o; input.objects = {keep}; break; }
    }
    auto r = op::EstimateEpisode(input, options);
    if (!r.ok()) { std::printf("%s\n", r.status().message().c_str()); return 1; }
    const auto& t = r->objects[0];
    const auto sym = input.objects[0].symmetry;
    std::printf("init %.0f ms track %.0f ms smooth %.0f ms cleanup %.0f ms\n", t.init_ms, t.track_ms, t.smooth_ms, t.cleanup_ms);
    for (int k = 0; k < ep->num_frames(); ++k) {
      const auto& gt = ep->truth[k].at(name);
      const auto& q = t.quality[k];
      const auto& raw = t.world_from_object_raw[k];
      const auto& sm = t.world_from_object[k];
      const Eigen::Vector3d draw = 1e3 * (gt.inverse() * raw).translation();
      const Eigen::Vector3d dsm = 1e3 * (gt.inverse() * sm).translation();
      std::printf("%3d %-12s %-12s pts %4d inl %.2f rmse %.2f held %d | raw dt(obj) %6.2f %6.2f %6.2f dr %6.2f | smooth dt %6.2f %6.2f %6.2f dr %6.2f | gt %.3f %.3f %.3f\n", k,
                  op::PoseFlagName(q.flag), op::PoseFlagName(q.measurement), q.visible_points, q.inlier_ratio, 1e3 * q.rmse_m, q.held,
                  draw.x(), draw.y(), draw.z(), 57.3 * op::RotationErrorModuloSymmetry(raw.linear(), gt.linear(), sym),
                  dsm.x(), dsm.y(), dsm.z(), 57.3 * op::RotationErrorModuloSymmetry(sm.linear(), gt.linear(), sym),
                  gt.translation().x(), gt.translation().y(), gt.translation().z());
    }
    return 0;
  }
  const op::ObjectSpec* spec = nullptr;
  for (const auto& o : ep->objects)
    if (o.name == name) spec = &o;
  auto mesh = op::LoadMeshModel(*spec->mesh);
  op::ModelIndex model(op::BuildModelCloud(*mesh, options.model));
  std::printf("model points %zu radius %.3f\n", model.cloud().points.size(), model.radius());
  auto rays = op::ComputePixelRays(ep->camera);
  const auto input = ep->Input(true);
  const Eigen::Vector3d cam = ep->world_from_cam.translation();
  for (int k = 0; k < ep->num_frames(); k += (argc > 3 ? std::stoi(argv[3]) : 10)) {
    op::CleanupCounts c;
    auto cloud = op::CleanObservation(ep->camera, *rays, input.frames[k], spec->instance_id,
                                      options.cleanup, &c);
    const Eigen::Isometry3d gt = ep->truth[k].at(name);
    const op::Silhouette sil_data = op::BuildSilhouette(ep->camera, input.frames[k], spec->instance_id, 40);
    const op::Silhouette* sil = std::getenv("NO_SIL") ? nullptr : &sil_data;
    auto at_gt = op::RegisterPointToPlane(model, cloud.points, cam, gt, options.icp, 1, sil);
    auto from_gt = op::RegisterPointToPlane(model, cloud.points, cam, gt, options.icp, 30, sil);
    std::printf(
        "frame %d mask %d eroded %d valid %d points %d | at gt: inl %.2f rmse %.2fmm score %.3f | "
        "icp from gt: it %d inl %.2f score %.3f dt %.2fmm dr %.2fdeg\n",
        k, c.mask_pixels, c.eroded, c.valid_depth, c.points, at_gt.inlier_ratio, at_gt.rmse_m * 1e3,
        at_gt.score, from_gt.iterations, from_gt.inlier_ratio, from_gt.score,
        1e3 * (from_gt.world_from_object.translation() - gt.translation()).norm(),
        op::RotationAngle(from_gt.world_from_object.linear(), gt.linear()) * 57.3);
    if (k == 0) {
      for (int axis = 0; axis < 3; ++axis) {
        for (double d = -0.012; d <= 0.0121; d += 0.003) {
          Eigen::Isometry3d p = gt;
          p.translation() += d * Eigen::Vector3d::Unit(axis);
          auto e = op::EvaluatePose(model, cloud.points, cam, p, options.icp, sil);
          auto f = op::RegisterPointToPlane(model, cloud.points, cam, p, options.icp, 30, sil);
          const Eigen::Vector3d dt = 1e3 * (gt.inverse() * f.world_from_object).translation();
          std::printf("  shift axis %d %+.3f: score %.4f inl %.3f rmse %.2fmm corr %d viol %d -> icp dt %.2f %.2f %.2f viol %d it %d\n", axis, d, e.score,
                      e.inlier_ratio, 1e3 * e.rmse_m, e.correspondences, e.silhouette_violations, dt.x(), dt.y(), dt.z(), f.silhouette_violations, f.iterations);
        }
      }
      {
        // Signed point-to-plane residual at gt by model normal direction.
        double sum[6] = {0}; int cnt[6] = {0};
        for (const auto& p : cloud.points) {
          const Eigen::Vector3f q = (gt.inverse() * p.cast<double>()).cast<float>();
          int idx[1]; float d2[1];
          model.tree().Search(q, 1, idx, d2);
          const Eigen::Vector3f n = model.cloud().normals[idx[0]];
          const float r = n.dot(q - model.cloud().points[idx[0]]);
          int a; n.cwiseAbs().maxCoeff(&a);
          const int b = a * 2 + (n[a] > 0);
          sum[b] += r; cnt[b]++;
        }
        for (int b = 0; b < 6; ++b) if (cnt[b]) std::printf("  normal %c%c: n %d mean residual %.2f mm\n", b % 2 ? '+' : '-', "xyz"[b / 2], cnt[b], 1e3 * sum[b] / cnt[b]);
      }
      Eigen::Vector3f lo(1, 1, 1), hi(-1, -1, -1);
      for (const auto& p : cloud.points) {
        const Eigen::Vector3f q = (gt.inverse() * p.cast<double>()).cast<float>();
        lo = lo.cwiseMin(q);
        hi = hi.cwiseMax(q);
      }
      std::printf("  observed in object frame: min %.3f %.3f %.3f max %.3f %.3f %.3f\n", lo.x(), lo.y(), lo.z(), hi.x(), hi.y(), hi.z());
      for (double deg : {5.0, 10.0, 15.0, 20.0, 30.0, 45.0}) {
        for (int axis = 0; axis < 3; ++axis) {
          Eigen::Isometry3d start = gt;
          start.linear() = gt.linear() * Eigen::AngleAxisd(deg / 57.3, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
          for (int its : {6, 15}) {
            auto r = op::RegisterCoarseToFine(model, op::Subsample(cloud.points, 300), cam, start, options.icp, its, sil);
            const Eigen::Vector3d dt = 1e3 * (r.world_from_object.translation() - gt.translation());
            std::printf("  perturb %4.0f deg axis %d its %d: score %.3f dt %.2fmm (%.2f %.2f %.2f) dr %.2fdeg\n", deg, axis, its, r.score,
                        dt.norm(), dt.x(), dt.y(), dt.z(),
                        op::RotationAngle(r.world_from_object.linear(), gt.linear()) * 57.3);
          }
        }
      }
      const auto t0 = std::chrono::steady_clock::now();
      auto init = op::InitializePose(model, cloud.points, cam, options, sil);
      std::printf("  init time %.0f ms\n", std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      std::printf("  init: inl %.2f score %.3f dt %.2fmm dr %.2fdeg\n", init.inlier_ratio, init.score,
                  1e3 * (init.world_from_object.translation() - gt.translation()).norm(),
                  op::RotationAngle(init.world_from_object.linear(), gt.linear()) * 57.3);
    }
  }
  return 0;
}

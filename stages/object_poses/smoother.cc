// The library's only Ceres include (see smoother.h).
#include "stages/object_poses/smoother.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <memory>

namespace giftprep::object_poses {
namespace {

using Matrix6d = Eigen::Matrix<double, 6, 6>;

// Log of the relative rotation a⁻¹·b (body frame of a), as an angle-axis vector.
template <typename T>
Eigen::Matrix<T, 3, 1> RelativeLog(const Eigen::Quaternion<T>& a, const Eigen::Quaternion<T>& b) {
  const Eigen::Quaternion<T> d = a.conjugate() * b;
  const T wxyz[4] = {d.w(), d.x(), d.y(), d.z()};
  Eigen::Matrix<T, 3, 1> aa;
  ceres::QuaternionToAngleAxis(wxyz, aa.data());  // picks the short way round (|angle| <= π)
  return aa;
}

struct MeasurementCost {
  Eigen::Quaterniond q_meas;
  Eigen::Matrix3d meas_from_world;
  Eigen::Vector3d t_meas;
  Matrix6d sqrt_information;

  template <typename T>
  bool operator()(const T* q, const T* t, T* residual) const {
    const Eigen::Map<const Eigen::Quaternion<T>> rotation(q);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> translation(t);
    Eigen::Matrix<T, 6, 1> e;
    e.template head<3>() = RelativeLog<T>(q_meas.cast<T>(), rotation);
    e.template tail<3>() = meas_from_world.cast<T>() * (translation - t_meas.cast<T>());
    Eigen::Map<Eigen::Matrix<T, 6, 1>> out(residual);
    out = sqrt_information.cast<T>() * e;
    return true;
  }
};

// Second differences of translation (world frame) and of rotation (body-frame increments), as
// two costs: each touches only its own parameter blocks, which keeps the automatic derivatives
// small (half the smoothing time on a 3,000-frame track).
struct TranslationVelocityCost {
  double inv_sigma_m;

  template <typename T>
  bool operator()(const T* t0, const T* t1, const T* t2, T* residual) const {
    using V = Eigen::Map<const Eigen::Matrix<T, 3, 1>>;
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = (V(t2) - T(2) * V(t1) + V(t0)) * T(inv_sigma_m);
    return true;
  }
};

struct RotationVelocityCost {
  double inv_sigma_rad;

  template <typename T>
  bool operator()(const T* q0, const T* q1, const T* q2, T* residual) const {
    using Q = Eigen::Map<const Eigen::Quaternion<T>>;
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = (RelativeLog<T>(Q(q1), Q(q2)) - RelativeLog<T>(Q(q0), Q(q1))) * T(inv_sigma_rad);
    return true;
  }
};

// ee_from_object at frame k equals that at frame k+1.
struct GraspLatchCost {
  Eigen::Quaterniond q_ee0, q_ee1;
  Eigen::Matrix3d ee0_from_world, ee1_from_world;
  Eigen::Vector3d t_ee0, t_ee1;
  double inv_sigma_m, inv_sigma_rad;

  template <typename T>
  bool operator()(const T* q0, const T* t0, const T* q1, const T* t1, T* residual) const {
    using Q = Eigen::Map<const Eigen::Quaternion<T>>;
    using V = Eigen::Map<const Eigen::Matrix<T, 3, 1>>;
    const Eigen::Quaternion<T> a0 = q_ee0.conjugate().cast<T>() * Q(q0);
    const Eigen::Quaternion<T> a1 = q_ee1.conjugate().cast<T>() * Q(q1);
    const Eigen::Matrix<T, 3, 1> p0 = ee0_from_world.cast<T>() * (V(t0) - t_ee0.cast<T>());
    const Eigen::Matrix<T, 3, 1> p1 = ee1_from_world.cast<T>() * (V(t1) - t_ee1.cast<T>());
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r_rot(residual), r_t(residual + 3);
    r_rot = RelativeLog<T>(a0, a1) * T(inv_sigma_rad);
    r_t = (p1 - p0) * T(inv_sigma_m);
    return true;
  }
};

}  // namespace

Matrix6d MeasurementSqrtInformation(const Matrix6d& information,
                                    const EstimatorOptions::Smoothing& options) {
  const Matrix6d info = options.measurement_weight * 0.5 * (information + information.transpose());
  const double eps = 1e-9 * std::max(info.trace(), 1.0);
  Matrix6d covariance = (info + eps * Matrix6d::Identity()).inverse();
  for (int i = 0; i < 3; ++i) {
    covariance(i, i) += options.measurement_floor_sigma_rad * options.measurement_floor_sigma_rad;
    covariance(i + 3, i + 3) +=
        options.measurement_floor_sigma_m * options.measurement_floor_sigma_m;
  }
  const Matrix6d floored = covariance.inverse();
  Eigen::LLT<Matrix6d> llt(0.5 * (floored + floored.transpose()));
  if (llt.info() != Eigen::Success) return Matrix6d::Zero();
  return llt.matrixU();
}

StatusOr<std::vector<Eigen::Isometry3d>> SmoothTrack(const std::vector<SmootherFrame>& frames,
                                                     const EstimatorOptions::Smoothing& options,
                                                     SmootherReport* report) {
  const int n = static_cast<int>(frames.size());
  bool any = false;
  for (const auto& f : frames) any |= f.measurement.has_value();
  if (!any) return InvalidInput("smoothing needs at least one measured frame");

  // Storage: Eigen quaternion order (x, y, z, w), then the translation.
  std::vector<std::array<double, 4>> q(n);
  std::vector<std::array<double, 3>> t(n);
  for (int k = 0; k < n; ++k) {
    const Eigen::Quaterniond r(frames[k].initial.linear());
    q[k] = {r.x(), r.y(), r.z(), r.w()};
    const Eigen::Vector3d p = frames[k].initial.translation();
    t[k] = {p.x(), p.y(), p.z()};
  }
  ceres::Problem::Options problem_options;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::EigenQuaternionManifold quaternion_manifold;
  ceres::HuberLoss measurement_loss(options.measurement_loss_scale);
  ceres::HuberLoss latch_loss(3.0);
  ceres::Problem problem(problem_options);
  for (int k = 0; k < n; ++k) {
    problem.AddParameterBlock(q[k].data(), 4, &quaternion_manifold);
    problem.AddParameterBlock(t[k].data(), 3);
  }
  ceres::LossFunction* loss = nullptr;
  if (options.measurement_loss != RobustLoss::kNone) loss = &measurement_loss;
  for (int k = 0; k < n; ++k) {
    if (!frames[k].measurement) continue;
    const TrackMeasurement& m = *frames[k].measurement;
    auto* cost = new MeasurementCost{Eigen::Quaterniond(m.world_from_object.linear()),
                                     m.world_from_object.linear().transpose(),
                                     m.world_from_object.translation(), m.sqrt_information};
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<MeasurementCost, 6, 4, 3>(cost), loss,
                             q[k].data(), t[k].data());
  }
  // Robust too: a re-initialised track or a knocked object jumps, and a quadratic prior would
  // bend the whole track to hide the jump.
  ceres::HuberLoss velocity_loss(3.0);
  for (int k = 1; k + 1 < n; ++k) {
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<TranslationVelocityCost, 3, 3, 3, 3>(
            new TranslationVelocityCost{1 / options.constant_velocity_sigma_m}),
        &velocity_loss, t[k - 1].data(), t[k].data(), t[k + 1].data());
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RotationVelocityCost, 3, 4, 4, 4>(
                                 new RotationVelocityCost{1 / options.constant_velocity_sigma_rad}),
                             &velocity_loss, q[k - 1].data(), q[k].data(), q[k + 1].data());
  }
  for (int k = 0; k + 1 < n; ++k) {
    if (!frames[k].latch_to_next) continue;
    const Eigen::Isometry3d& ee0 = frames[k].latch_to_next->first;
    const Eigen::Isometry3d& ee1 = frames[k].latch_to_next->second;
    auto* cost = new GraspLatchCost{Eigen::Quaterniond(ee0.linear()),
                                    Eigen::Quaterniond(ee1.linear()),
                                    ee0.linear().transpose(),
                                    ee1.linear().transpose(),
                                    ee0.translation(),
                                    ee1.translation(),
                                    1 / options.grasp_latch_sigma_m,
                                    1 / options.grasp_latch_sigma_rad};
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<GraspLatchCost, 6, 4, 3, 4, 3>(cost),
                             &latch_loss, q[k].data(), t[k].data(), q[k + 1].data(),
                             t[k + 1].data());
  }

  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.num_threads = 1;  // episodes run in parallel already
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  solver_options.function_tolerance = 1e-6;
  solver_options.parameter_tolerance = 1e-10;
  std::string why;
  if (!solver_options.IsValid(&why)) return Internal("ceres solver options: " + why);
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);
  if (report != nullptr) {
    report->iterations = static_cast<int>(summary.iterations.size());
    report->initial_cost = summary.initial_cost;
    report->final_cost = summary.final_cost;
    report->converged = summary.termination_type == ceres::CONVERGENCE;
  }
  if (!summary.IsSolutionUsable()) return Internal("smoothing failed: " + summary.message);

  std::vector<Eigen::Isometry3d> out(n);
  for (int k = 0; k < n; ++k) {
    out[k] = Eigen::Isometry3d::Identity();
    out[k].linear() =
        Eigen::Quaterniond(q[k][3], q[k][0], q[k][1], q[k][2]).normalized().toRotationMatrix();
    out[k].translation() = Eigen::Vector3d(t[k][0], t[k][1], t[k][2]);
  }
  return out;
}

}  // namespace giftprep::object_poses

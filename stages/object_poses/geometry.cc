#include "stages/object_poses/geometry.h"

#include <algorithm>
#include <limits>
#include <numbers>

namespace giftprep::object_poses {

Eigen::Matrix3d ExpSo3(const Eigen::Vector3d& omega) {
  const double angle = omega.norm();
  if (angle < 1e-12) {
    Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
    r(0, 1) = -omega.z();
    r(0, 2) = omega.y();
    r(1, 0) = omega.z();
    r(1, 2) = -omega.x();
    r(2, 0) = -omega.y();
    r(2, 1) = omega.x();
    return r;
  }
  return Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix();
}

Eigen::Vector3d LogSo3(const Eigen::Matrix3d& rotation) {
  // Through the quaternion: stable near 0 and π, unlike acos of the trace.
  Eigen::Quaterniond q(rotation);
  if (q.w() < 0) q.coeffs() = -q.coeffs();
  const double s = q.vec().norm();
  if (s < 1e-12) return 2.0 * q.vec();
  return (2.0 * std::atan2(s, q.w()) / s) * q.vec();
}

double RotationAngle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return LogSo3(a.transpose() * b).norm();
}

bool IsValidIsometry(const Eigen::Isometry3d& pose, double tol) {
  if (!pose.matrix().allFinite()) return false;
  const Eigen::Matrix3d r = pose.linear();
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > tol) return false;
  return std::abs(r.determinant() - 1.0) <= tol * 3;
}

Eigen::Isometry3d NanIsometry() {
  Eigen::Isometry3d p;
  p.matrix().setConstant(std::numeric_limits<double>::quiet_NaN());
  return p;
}

Eigen::Isometry3d Interpolate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double s) {
  const Eigen::Quaterniond qa(a.linear()), qb(b.linear());
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = qa.slerp(s, qb).toRotationMatrix();
  out.translation() = (1 - s) * a.translation() + s * b.translation();
  return out;
}

Eigen::Isometry3d ClosestSymmetricEquivalent(const Eigen::Isometry3d& pose,
                                             const Eigen::Isometry3d& reference,
                                             const Symmetry& symmetry) {
  if (symmetry.kind == Symmetry::Kind::kNone) return pose;
  const Eigen::Matrix3d r = pose.linear();
  const Eigen::Vector3d axis = symmetry.axis.normalized();
  Eigen::Isometry3d out = pose;
  if (symmetry.kind == Symmetry::Kind::kDiscrete) {
    double best = std::numeric_limits<double>::infinity();
    for (int k = 0; k < std::max(1, symmetry.order); ++k) {
      const Eigen::Matrix3d rk =
          r * Eigen::AngleAxisd(2 * std::numbers::pi * k / symmetry.order, axis).toRotationMatrix();
      const double angle = RotationAngle(rk, reference.linear());
      if (angle < best) {
        best = angle;
        out.linear() = rk;
      }
    }
    return out;
  }
  // Continuous: the twist about the axis of Rᵀ·R_ref, removed from the difference.
  const Eigen::Quaterniond q(Eigen::Matrix3d(r.transpose() * reference.linear()));
  // Swing-twist decomposition: twist = projection of the quaternion onto the axis.
  Eigen::Quaterniond twist(q.w(), 0, 0, 0);
  twist.vec() = axis * axis.dot(q.vec());
  if (twist.norm() < 1e-12) return pose;
  twist.normalize();
  out.linear() = r * twist.toRotationMatrix();
  return out;
}

std::vector<Eigen::Matrix3d> SampleRotations(int count) {
  constexpr double kPhi = 1.4142135623730950488;  // √2
  constexpr double kPsi = 1.533751168755204288118041;
  std::vector<Eigen::Matrix3d> out;
  out.reserve(count);
  for (int i = 0; i < count; ++i) {
    const double s = i + 0.5;
    const double r = std::sqrt(s / count), big_r = std::sqrt(1.0 - s / count);
    const double alpha = 2 * std::numbers::pi * s / kPhi, beta = 2 * std::numbers::pi * s / kPsi;
    const Eigen::Quaterniond q(big_r * std::cos(beta), r * std::sin(alpha), r * std::cos(alpha),
                               big_r * std::sin(beta));
    out.push_back(q.normalized().toRotationMatrix());
  }
  return out;
}

double RotationErrorModuloSymmetry(const Eigen::Matrix3d& world_from_object_a,
                                   const Eigen::Matrix3d& world_from_object_b,
                                   const Symmetry& symmetry) {
  switch (symmetry.kind) {
    case Symmetry::Kind::kNone:
      return RotationAngle(world_from_object_a, world_from_object_b);
    case Symmetry::Kind::kContinuous: {
      const Eigen::Vector3d axis = symmetry.axis.normalized();
      const Eigen::Vector3d a = world_from_object_a * axis, b = world_from_object_b * axis;
      return std::atan2(a.cross(b).norm(), a.dot(b));
    }
    case Symmetry::Kind::kDiscrete: {
      double best = std::numeric_limits<double>::infinity();
      for (int k = 0; k < std::max(1, symmetry.order); ++k) {
        const Eigen::Matrix3d rk =
            world_from_object_b *
            Eigen::AngleAxisd(2 * std::numbers::pi * k / symmetry.order, symmetry.axis.normalized())
                .toRotationMatrix();
        best = std::min(best, RotationAngle(world_from_object_a, rk));
      }
      return best;
    }
  }
  return 0;
}

Eigen::Vector2d DistortNormalized(const std::vector<double>& k, double x, double y) {
  if (k.empty()) return {x, y};
  const auto c = [&](size_t i) { return i < k.size() ? k[i] : 0.0; };
  const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
  const double radial =
      (1 + c(0) * r2 + c(1) * r4 + c(4) * r6) / (1 + c(5) * r2 + c(6) * r4 + c(7) * r6);
  return {x * radial + 2 * c(2) * x * y + c(3) * (r2 + 2 * x * x) + c(8) * r2 + c(9) * r4,
          y * radial + c(2) * (r2 + 2 * y * y) + 2 * c(3) * x * y + c(10) * r2 + c(11) * r4};
}

namespace {

// The rotation nearest (Frobenius) a 3x3 matrix.
Eigen::Matrix3d ProjectToRotation(const Eigen::Matrix3d& m) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d u = svd.matrixU();
  if ((u * svd.matrixV().transpose()).determinant() < 0) u.col(2) = -u.col(2);
  return u * svd.matrixV().transpose();
}

}  // namespace

Eigen::Matrix3d MedianRotation(const std::vector<Eigen::Matrix3d>& rotations) {
  if (rotations.empty()) return Eigen::Matrix3d::Identity();
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (const Eigen::Matrix3d& r : rotations) sum += r;
  Eigen::Matrix3d median = ProjectToRotation(sum);
  constexpr double kFloorRad = 1e-4;  // a sample at the estimate must not take all the weight
  for (int iteration = 0; iteration < 20; ++iteration) {
    sum.setZero();
    for (const Eigen::Matrix3d& r : rotations) {
      sum += r / std::max(RotationAngle(median, r), kFloorRad);
    }
    median = ProjectToRotation(sum);
  }
  return median;
}

}  // namespace giftprep::object_poses

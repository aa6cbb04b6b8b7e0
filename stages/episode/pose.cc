#include "stages/episode/pose.h"

namespace giftprep::episode {

Eigen::Isometry3d PoseFromXyzWxyz(const double* p) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::Quaterniond(p[3], p[4], p[5], p[6]).normalized().toRotationMatrix();
  pose.translation() = Eigen::Vector3d(p[0], p[1], p[2]);
  return pose;
}

void PoseToXyzWxyz(const Eigen::Isometry3d& pose, double* out) {
  Eigen::Quaterniond q(pose.linear());
  if (q.w() < 0) q.coeffs() *= -1;
  const Eigen::Vector3d t = pose.translation();
  out[0] = t.x();
  out[1] = t.y();
  out[2] = t.z();
  out[3] = q.w();
  out[4] = q.x();
  out[5] = q.y();
  out[6] = q.z();
}

}  // namespace giftprep::episode

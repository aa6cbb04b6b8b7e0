// Small rotation / pose helpers of the object_poses estimator (Eigen only).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <vector>

#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

// so(3) exponential and logarithm (axis-angle vector <-> rotation matrix).
Eigen::Matrix3d ExpSo3(const Eigen::Vector3d& omega);
Eigen::Vector3d LogSo3(const Eigen::Matrix3d& rotation);

// Geodesic angle between two rotations, radians in [0, π].
double RotationAngle(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b);

// Finite with an orthonormal, right-handed rotation (|RᵀR − I| ≤ tol, det ≈ 1).
bool IsValidIsometry(const Eigen::Isometry3d& pose, double tol = 1e-6);

Eigen::Isometry3d NanIsometry();

// Interpolation between two poses: translation linear, rotation by slerp; s in [0, 1].
Eigen::Isometry3d Interpolate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double s);

// The symmetry-equivalent world_from_object (rotated about the object's own symmetry axis) whose
// rotation is closest to `reference`'s. kContinuous: the rotation about the axis that brings
// the orientation closest; kNone: `pose`.
Eigen::Isometry3d ClosestSymmetricEquivalent(const Eigen::Isometry3d& pose,
                                             const Eigen::Isometry3d& reference,
                                             const Symmetry& symmetry);

// The rotation most of `rotations` agree on: their geodesic median, approximated by chordal
// means reweighted by the inverse angle to the current estimate (Weiszfeld's iteration). A
// minority turned away, however far, moves it little. Identity when `rotations` is empty.
Eigen::Matrix3d MedianRotation(const std::vector<Eigen::Matrix3d>& rotations);

// OpenCV's distortion of normalised coordinates (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4; the
// tilt of 14-coefficient models is left out, a sub-pixel effect on the penalty and evidence
// terms that use it). Empty coefficients: (x, y) unchanged.
Eigen::Vector2d DistortNormalized(const std::vector<double>& k, double x, double y);

// Deterministic, near-uniform rotations (super-Fibonacci spirals, Alexa 2022).
std::vector<Eigen::Matrix3d> SampleRotations(int count);

}  // namespace giftprep::object_poses

// Affordance tokens: 6-D rotation layouts and the 20-D token of one slot.
//   u = [role, p(k|a) (3), r6(k|a) (6), p(e(k)|k) (3), r6(e(k)|k) (6), f]
// Object slot k: its pose in the anchor frame (anchor_from_object), the pose of its end
// effector e(k) in the object frame (object_from_ee), f = -1. End-effector slot: anchor_from_ee,
// identity, f = closure. Roles: 0 padding, 1 left end effector, 2 right end effector, 3 anchor,
// 4 other instruction-relevant object.
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <string>

#include "pipeline/status.h"

namespace giftprep::affordance {

enum class Rot6dLayout { kColumns, kColumnsInterleaved, kRows };

[[nodiscard]] StatusOr<Rot6dLayout> ParseRot6dLayout(const std::string& name);
const char* Rot6dLayoutName(Rot6dLayout layout);

// columns (Zhou et al.): col0 then col1; columns_interleaved (HumanEgo): R[:, :2] row-major;
// rows (PyTorch3D, robomimic): row0 then row1.
std::array<double, 6> EncodeRot6d(const Eigen::Matrix3d& rotation, Rot6dLayout layout);
// Gram-Schmidt on the two stored vectors; the third is their cross product.
Eigen::Matrix3d DecodeRot6d(const std::array<double, 6>& v, Rot6dLayout layout);

enum Role : int {
  kPadding = 0,
  kLeftEndEffector = 1,
  kRightEndEffector = 2,
  kAnchor = 3,
  kObject = 4
};

inline constexpr size_t kTokenWidth = 20;
using Token = std::array<float, kTokenWidth>;

// An object slot (role kAnchor or kObject).
Token ObjectToken(int role, const Eigen::Isometry3d& world_from_anchor,
                  const Eigen::Isometry3d& world_from_object,
                  const Eigen::Isometry3d& world_from_ee, Rot6dLayout layout);
// An end-effector slot (role kLeftEndEffector or kRightEndEffector).
Token EndEffectorToken(int role, const Eigen::Isometry3d& world_from_anchor,
                       const Eigen::Isometry3d& world_from_ee, double closure, Rot6dLayout layout);

}  // namespace giftprep::affordance

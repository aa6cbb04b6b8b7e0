// The fits of an object one gripper holds, checked against the grasp most of them agree on: while
// held, ee_from_object stays put, so a run of fits that turns away together (a view that leaves
// one rotation weakly constrained, an eroded mask) shows against the rest of the carry, though
// each frame moves little from the last. A pure function of plain inputs (Eigen only).
#pragma once

#include <Eigen/Geometry>
#include <vector>

#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

// One measured frame of a held stretch, in time order.
struct HeldFit {
  Eigen::Isometry3d ee_from_object = Eigen::Isometry3d::Identity();
  double rotation_sigma_rad = 0;  // the fit's own rotation uncertainty (NaN counts as 0)
};

struct GraspConsistency {
  // False when there is nothing to check against: fewer than kMinFits fits, or fewer than two
  // thirds of them within the bounds of the consensus. `leaves` is then all false.
  bool has_consensus = false;
  Eigen::Isometry3d grasp = Eigen::Isometry3d::Identity();  // the consensus ee_from_object
  std::vector<bool> leaves;  // per fit: farther from `grasp` than the bounds allow

  static constexpr int kMinFits = 10;
};

// The consensus is the median rotation (MedianRotation) with the per-axis median of where the
// fits put `object_center` (object frame). A fit leaves it when its rotation (modulo `symmetry`)
// is farther than max(max_deviation_rad, 3 · its sigma), or the centre farther than
// max_deviation_m. A run of leaving fits that ends the stretch (or starts it) and agrees within
// itself is the object slipping in the gripper (or settling into it), not a drift: it is kept.
GraspConsistency CheckGraspConsistency(const std::vector<HeldFit>& fits,
                                       const Eigen::Vector3d& object_center,
                                       const Symmetry& symmetry, double max_deviation_rad,
                                       double max_deviation_m);

}  // namespace giftprep::object_poses

#include "stages/object_poses/grasp_consistency.h"

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "stages/object_poses/geometry.h"

namespace giftprep::object_poses {
namespace {

// The median rotation and the per-axis median of the object's centre.
Eigen::Isometry3d ConsensusGrasp(const std::vector<HeldFit>& fits,
                                 const Eigen::Vector3d& object_center) {
  std::vector<Eigen::Matrix3d> rotations;
  std::vector<double> x;
  std::vector<double> y;
  std::vector<double> z;
  for (const HeldFit& f : fits) {
    rotations.emplace_back(f.ee_from_object.linear());
    const Eigen::Vector3d c = f.ee_from_object * object_center;
    x.push_back(c.x());
    y.push_back(c.y());
    z.push_back(c.z());
  }
  const auto median = [](std::vector<double>& v) {
    const auto middle = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
    std::nth_element(v.begin(), middle, v.end());
    return *middle;
  };
  Eigen::Isometry3d grasp = Eigen::Isometry3d::Identity();
  grasp.linear() = MedianRotation(rotations);
  grasp.translation() =
      Eigen::Vector3d(median(x), median(y), median(z)) - grasp.linear() * object_center;
  return grasp;
}

struct Bounds {
  const Eigen::Vector3d& object_center;
  const Symmetry& symmetry;
  double max_deviation_rad, max_deviation_m;

  bool Leaves(const HeldFit& f, const Eigen::Isometry3d& grasp) const {
    const double sigma = std::isfinite(f.rotation_sigma_rad) ? f.rotation_sigma_rad : 0;
    const double rotation_rad =
        RotationErrorModuloSymmetry(f.ee_from_object.linear(), grasp.linear(), symmetry);
    const double translation_m = (f.ee_from_object * object_center - grasp * object_center).norm();
    return rotation_rad > std::max(max_deviation_rad, 3 * sigma) || translation_m > max_deviation_m;
  }
};

// Marks in `leaves` the fits outside the bounds of `grasp`; returns whether at least two thirds
// of them are within.
bool MostWithin(const std::vector<HeldFit>& fits, const Bounds& bounds,
                const Eigen::Isometry3d& grasp, std::vector<bool>& leaves) {
  leaves.assign(fits.size(), false);
  size_t within = 0;
  for (size_t i = 0; i < fits.size(); ++i) {
    leaves[i] = bounds.Leaves(fits[i], grasp);
    within += !leaves[i];
  }
  return 3 * within >= 2 * fits.size();
}

// Whether `fits` (at least `min_fits` of them) agree on a grasp: most within the bounds of their
// consensus.
bool Agree(const std::vector<HeldFit>& fits, const Bounds& bounds, size_t min_fits) {
  std::vector<bool> leaves;
  return fits.size() >= min_fits &&
         MostWithin(fits, bounds, ConsensusGrasp(fits, bounds.object_center), leaves);
}

// Keeps (clears `leaves` of) the run of leaving fits [begin, end) when they agree among
// themselves: a slip, or the object settling, rather than a drift.
void KeepIfAGraspOfItsOwn(const std::vector<HeldFit>& fits, size_t begin, size_t end,
                          const Bounds& bounds, std::vector<bool>& leaves) {
  const std::vector<HeldFit> run(fits.begin() + static_cast<std::ptrdiff_t>(begin),
                                 fits.begin() + static_cast<std::ptrdiff_t>(end));
  if (!Agree(run, bounds, GraspConsistency::kMinFits / 2)) return;
  for (size_t i = begin; i < end; ++i) leaves[i] = false;
}

}  // namespace

GraspConsistency CheckGraspConsistency(const std::vector<HeldFit>& fits,
                                       const Eigen::Vector3d& object_center,
                                       const Symmetry& symmetry, double max_deviation_rad,
                                       double max_deviation_m) {
  GraspConsistency out;
  out.leaves.assign(fits.size(), false);
  if (static_cast<int>(fits.size()) < GraspConsistency::kMinFits) return out;
  const Bounds bounds{object_center, symmetry, max_deviation_rad, max_deviation_m};
  out.grasp = ConsensusGrasp(fits, object_center);
  if (!MostWithin(fits, bounds, out.grasp, out.leaves)) {
    out.leaves.assign(fits.size(), false);
    return out;
  }
  out.has_consensus = true;
  size_t head = 0;
  size_t tail = fits.size();
  while (head < fits.size() && out.leaves[head]) ++head;
  while (tail > 0 && out.leaves[tail - 1]) --tail;
  if (head > 0) KeepIfAGraspOfItsOwn(fits, 0, head, bounds, out.leaves);
  if (tail < fits.size()) KeepIfAGraspOfItsOwn(fits, tail, fits.size(), bounds, out.leaves);
  return out;
}

}  // namespace giftprep::object_poses

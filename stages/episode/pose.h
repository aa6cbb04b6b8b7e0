// Poses as the episode artifact stores them: 7 doubles, x y z qw qx qy qz (metres; MuJoCo's
// quaternion order), e.g. frames.safetensors world_from_entity [T,E,7].
#pragma once

#include <Eigen/Geometry>

namespace giftprep::episode {

// The pose in `p[0..6]`; the quaternion is normalised.
Eigen::Isometry3d PoseFromXyzWxyz(const double* p);
// Writes `pose` to `out[0..6]` with qw >= 0 (one of the two equal quaternions).
void PoseToXyzWxyz(const Eigen::Isometry3d& pose, double* out);

}  // namespace giftprep::episode

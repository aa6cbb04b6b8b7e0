// Which source frames an episode keeps: the success decision for a demo and the
// OpenVLA no-op filter. Plain functions over the source's arrays, so they are tested without
// MuJoCo or HDF5.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::replay {

// Where a demo's success flag comes from (`replay.success_from`):
//   rewards:   success iff the reward of the last frame is > 0 (robosuite / LIBERO sparse reward
//              is the task predicate; a demo that ends unsuccessful ends with reward 0);
//   dones:     success iff any `dones` flag is set (LIBERO marks the frame the task completed);
//   none:      unknown;
//   auto:      rewards, else dones, else unknown, whichever the demo has.
struct SuccessEvidence {
  std::vector<double> rewards;  // empty when absent
  std::vector<double> dones;    // empty when absent
};

struct SuccessDecision {
  std::optional<bool> success;  // nullopt: unknown
  std::string from;             // "rewards" | "dones" | "none"
};

// `mode` is one of auto | rewards | dones | none; naming evidence the demo lacks is an
// error (NotFound naming what is missing).
[[nodiscard]] StatusOr<SuccessDecision> DecideSuccess(const SuccessEvidence& evidence,
                                                      const std::string& mode);

// OpenVLA's no-op rule (openvla/experiments/robot/libero/regenerate_libero_dataset.py), per arm
// of `arm_width` values [motion..., gripper]: frame t is a no-op when the norm of every arm's
// motion part is below `threshold` and every arm's gripper value equals that of the last KEPT
// frame (the first frame: motion below threshold alone). Returns the kept source row indices.
// `actions` is row-major [rows, width]; width must be a multiple of arm_width.
[[nodiscard]] StatusOr<std::vector<int64_t>> KeepNonNoopFrames(const std::vector<double>& actions,
                                                               size_t rows, size_t width,
                                                               size_t arm_width, double threshold);

// Which frames an episode keeps, and why it keeps none.
struct FrameSelectionOptions {
  std::string success_from = "auto";
  bool drop_unsuccessful = false;
  bool drop_noops = false;
  double noop_threshold = 1e-4;
};
struct FrameSelection {
  SuccessDecision success;
  std::vector<int64_t> kept;  // source rows
  std::string excluded;       // non-empty: why no frame is kept
};
// An unsuccessful demo keeps no frame with `drop_unsuccessful`; else the non-no-op frames with
// `drop_noops` (7 action values per arm), else every frame. `label` and `actions_field` name the
// demo and its actions in errors.
[[nodiscard]] StatusOr<FrameSelection> SelectFrames(const SuccessEvidence& evidence,
                                                    const std::vector<double>& actions, size_t rows,
                                                    size_t width,
                                                    const FrameSelectionOptions& options,
                                                    const std::string& label,
                                                    const std::string& actions_field);

}  // namespace giftprep::replay

#include "stages/replay/frame_filter.h"

#include <cmath>

namespace giftprep::replay {

StatusOr<SuccessDecision> DecideSuccess(const SuccessEvidence& evidence, const std::string& mode) {
  const bool has_rewards = !evidence.rewards.empty();
  const bool has_dones = !evidence.dones.empty();
  auto from_rewards = [&]() { return SuccessDecision{evidence.rewards.back() > 0, "rewards"}; };
  auto from_dones = [&]() {
    bool any = false;
    for (double d : evidence.dones) any = any || d != 0;
    return SuccessDecision{any, "dones"};
  };
  if (mode == "rewards") {
    if (!has_rewards) return NotFound("the demo has no `rewards` dataset");
    return from_rewards();
  }
  if (mode == "dones") {
    if (!has_dones) return NotFound("the demo has no `dones` dataset");
    return from_dones();
  }
  if (mode == "none") return SuccessDecision{std::nullopt, "none"};
  if (mode != "auto") return InvalidInput("unknown success mode '" + mode + "'");
  if (has_rewards) return from_rewards();
  if (has_dones) return from_dones();
  return SuccessDecision{std::nullopt, "none"};
}

StatusOr<std::vector<int64_t>> KeepNonNoopFrames(const std::vector<double>& actions, size_t rows,
                                                 size_t width, size_t arm_width, double threshold) {
  if (arm_width < 2 || width == 0 || width % arm_width != 0) {
    return InvalidInput("actions have " + std::to_string(width) +
                        " columns, not a multiple of the per-arm width " +
                        std::to_string(arm_width) + " [motion..., gripper]");
  }
  if (actions.size() != rows * width) return InvalidInput("actions size does not match its shape");
  const size_t arms = width / arm_width;
  std::vector<int64_t> kept;
  const double* last_kept = nullptr;
  for (size_t t = 0; t < rows; ++t) {
    const double* a = actions.data() + t * width;
    bool noop = true;
    for (size_t k = 0; k < arms && noop; ++k) {
      const double* arm = a + k * arm_width;
      double norm2 = 0;
      for (size_t i = 0; i + 1 < arm_width; ++i) norm2 += arm[i] * arm[i];
      noop = std::sqrt(norm2) < threshold;
      // Exact comparison on purpose: OpenVLA compares the gripper commands with ==.
      if (noop && last_kept != nullptr)
        noop = arm[arm_width - 1] == last_kept[k * arm_width + arm_width - 1];
    }
    if (!noop) {
      kept.push_back(static_cast<int64_t>(t));
      last_kept = a;
    }
  }
  return kept;
}

StatusOr<FrameSelection> SelectFrames(const SuccessEvidence& evidence,
                                      const std::vector<double>& actions, size_t rows, size_t width,
                                      const FrameSelectionOptions& options,
                                      const std::string& label, const std::string& actions_field) {
  auto decided = DecideSuccess(evidence, options.success_from);
  if (!decided.ok()) return decided.status().WithContext(label + ": replay.success_from");
  FrameSelection out;
  out.success = *decided;
  if (options.drop_unsuccessful && out.success.success.has_value() && !*out.success.success) {
    out.excluded = "unsuccessful (" + out.success.from + ")";
  } else if (options.drop_noops) {
    auto kept = KeepNonNoopFrames(actions, rows, width, 7, options.noop_threshold);
    if (!kept.ok()) return kept.status().WithContext(actions_field);
    out.kept = *std::move(kept);
  } else {
    for (size_t t = 0; t < rows; ++t) out.kept.push_back(static_cast<int64_t>(t));
  }
  return out;
}

}  // namespace giftprep::replay

// goal_masks.json (schemas/goal_masks): what the goal_masks stage wrote for one episode, and the
// names of the tensors in goal_masks.safetensors. The stage fills a GoalMasksDoc and writes it
// with ToJson; the cache and the report read it with ParseGoalMasksDoc, which checks every field
// and names the file and the key of the first bad one.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::goal_masks {

inline constexpr char kGoalMasksSchema[] = "giftprep.goal_masks";
inline constexpr int kGoalMasksSchemaVersion = 1;
inline constexpr char kGoalMasksDocFile[] = "goal_masks.json";
inline constexpr char kGoalMasksTensorFile[] = "goal_masks.safetensors";

// Tensors per view, all u8: `<view>/full` [T,H,W] 0/1 at image resolution, `<view>/grid`
// [T,h,w] round(255 * covered fraction), `<view>/grid_binary` [T,h,w] 0/1 (only with a binary
// threshold).
std::string FullMaskTensor(std::string_view view);
std::string GridTensor(std::string_view view);
std::string GridBinaryTensor(std::string_view view);

struct RelevantEntity {
  std::string name;
  int instance_id = 0;
};

struct GoalMasksView {
  int64_t empty_frames = 0;           // frames where no relevant pixel shows
  std::vector<double> area_fraction;  // [T] covered fraction of the full mask
};

struct GoalMasksDoc {
  std::string episode_id;
  std::vector<std::string> views;  // in episode.json camera order
  int64_t grid_height = 0;
  int64_t grid_width = 0;
  std::optional<double> binary_threshold;  // unset: no grid_binary tensors
  std::vector<RelevantEntity> relevant_entities;
  // Known once every frame is masked; not part of the tensor file's metadata.
  int64_t frames = 0;
  std::map<std::string, GoalMasksView> per_view;
};

// The fields known before masking (no `frames`, no `per_view`): the tensor file's metadata.
nlohmann::json HeaderJson(const GoalMasksDoc& doc);
nlohmann::json ToJson(const GoalMasksDoc& doc);
nlohmann::json ToJson(const std::vector<RelevantEntity>& entities);
// `where` names the document in errors (its path).
[[nodiscard]] StatusOr<GoalMasksDoc> ParseGoalMasksDoc(const nlohmann::json& j,
                                                       const std::string& where);
[[nodiscard]] StatusOr<GoalMasksDoc> ReadGoalMasksDoc(const std::filesystem::path& path);

}  // namespace giftprep::goal_masks

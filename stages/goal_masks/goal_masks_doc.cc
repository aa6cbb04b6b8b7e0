#include "stages/goal_masks/goal_masks_doc.h"

#include <set>

#include "pipeline/json_file.h"

namespace giftprep::goal_masks {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Bounds on the grid read from a file, so that shapes computed from it cannot overflow.
constexpr int64_t kMaxGridSide = 1 << 14;

void ReadPerView(JsonFields& f, GoalMasksDoc& d) {
  JsonFields per_view = f.Object("per_view");
  for (const std::string& view : d.views) {
    JsonFields v = per_view.Object(view);
    GoalMasksView record{v.Get<int64_t>("empty_frames"),
                         v.Get<std::vector<double>>("area_fraction")};
    if (record.empty_frames < 0 || record.empty_frames > d.frames) {
      v.Fail("empty_frames", std::to_string(record.empty_frames) + " is outside [0, frames]");
    }
    if (static_cast<int64_t>(record.area_fraction.size()) != d.frames) {
      v.Fail("area_fraction", "has " + std::to_string(record.area_fraction.size()) +
                                  " values, frames is " + std::to_string(d.frames));
    }
    d.per_view[view] = std::move(record);
  }
}

}  // namespace

json ToJson(const std::vector<RelevantEntity>& entities) {
  json out = json::array();
  for (const RelevantEntity& e : entities) {
    out.push_back({{"name", e.name}, {"instance_id", e.instance_id}});
  }
  return out;
}

std::string FullMaskTensor(std::string_view view) { return std::string(view) + "/full"; }
std::string GridTensor(std::string_view view) { return std::string(view) + "/grid"; }
std::string GridBinaryTensor(std::string_view view) { return std::string(view) + "/grid_binary"; }

json HeaderJson(const GoalMasksDoc& d) {
  const json conventions = {
      {"full", "u8 [T,H,W], 1 where the pixel shows an instruction-relevant entity (upright)"},
      {"grid", "u8 [T,h,w] = round(255 * covered fraction), bins of adaptive_avg_pool2d"},
      {"grid_binary", "u8 [T,h,w], 1 where the fraction >= binary_threshold (when > 0)"},
      {"views", "in episode.json camera order"}};
  return {{"schema", kGoalMasksSchema},
          {"schema_version", kGoalMasksSchemaVersion},
          {"episode_id", d.episode_id},
          {"views", d.views},
          {"grid", {d.grid_height, d.grid_width}},
          {"binary_threshold", d.binary_threshold ? json(*d.binary_threshold) : json(nullptr)},
          {"relevant_entities", ToJson(d.relevant_entities)},
          {"conventions", conventions}};
}

json ToJson(const GoalMasksDoc& d) {
  json out = HeaderJson(d);
  json per_view = json::object();
  for (const auto& [view, v] : d.per_view) {
    per_view[view] = {{"empty_frames", v.empty_frames}, {"area_fraction", v.area_fraction}};
  }
  out["per_view"] = per_view;
  out["frames"] = d.frames;
  return out;
}

StatusOr<GoalMasksDoc> ParseGoalMasksDoc(const json& j, const std::string& where) {
  GP_RETURN_IF_ERROR(CheckSchema(j, where, kGoalMasksSchema, kGoalMasksSchemaVersion));
  JsonFields f(j, where);
  GoalMasksDoc d;
  d.episode_id = f.Get<std::string>("episode_id");
  d.views = f.Get<std::vector<std::string>>("views");
  if (std::set<std::string>(d.views.begin(), d.views.end()).size() != d.views.size()) {
    f.Fail("views", "names a view twice");
  }
  const auto [grid_height, grid_width] = f.GridSize("grid", kMaxGridSide);
  d.grid_height = grid_height;
  d.grid_width = grid_width;
  d.binary_threshold = f.Optional<double>("binary_threshold");
  for (JsonFields& e : f.Objects("relevant_entities")) {
    d.relevant_entities.push_back({e.Get<std::string>("name"), e.Get<int>("instance_id")});
  }
  d.frames = f.Get<int64_t>("frames");
  if (d.frames < 0) f.Fail("frames", "must be >= 0");
  if (f.status().ok()) ReadPerView(f, d);
  GP_RETURN_IF_ERROR(f.status());
  return d;
}

StatusOr<GoalMasksDoc> ReadGoalMasksDoc(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(const json j, ReadJsonFile(path));
  return ParseGoalMasksDoc(j, path.string());
}

}  // namespace giftprep::goal_masks

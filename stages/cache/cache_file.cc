#include "stages/cache/cache_file.h"

#include <cstdio>
#include <string_view>

#include "pipeline/hash.h"
#include "pipeline/json_file.h"
#include "stages/affordance/tokens.h"

namespace giftprep::cache {
namespace {

using nlohmann::json;

// Header values that hold JSON; the others are plain strings.
constexpr std::string_view kJsonKeys[] = {"schema_version", "frames",    "views",
                                          "geometry_grid",  "goal_grid", "metadata"};
// Bounds on sizes read from a file, so that shapes computed from them cannot overflow.
constexpr int64_t kMaxGridSide = 1 << 14;
constexpr int64_t kMaxDim = 1 << 16;
constexpr int64_t kMaxSlots = 1024;

json HeaderObject(const std::map<std::string, std::string>& metadata) {
  json out = json::object();
  for (const auto& [key, value] : metadata) {
    bool is_json = false;
    for (std::string_view k : kJsonKeys) is_json = is_json || key == k;
    json parsed = is_json ? json::parse(value, nullptr, false) : json(value);
    out[key] = parsed.is_discarded() ? json(value) : parsed;
  }
  return out;
}

// The keys of the "metadata" document the tensors' shapes depend on.
void ReadMetadataDoc(JsonFields f, CacheFileHeader& h) {
  JsonFields teacher = f.Object("teacher");
  h.dim = teacher.IntInRange("dim", 1, kMaxDim);
  JsonFields affordance = f.Object("affordance");
  h.slots = affordance.IntInRange("slots", 1, kMaxSlots);
  JsonFields goal = f.Object("goal");
  h.goal_binary = goal.Optional<double>("binary_threshold").has_value();
  JsonFields upstream = f.Object("upstream");
  for (const char* stage : {"episode", "goal_masks", "affordance", "teacher_features"}) {
    h.upstream[stage] = upstream.Get<std::string>(stage);
  }
}

}  // namespace

std::string CacheFilePath(const std::string& episode_id, int64_t shards) {
  const uint64_t h = std::stoull(HashBytes(episode_id).substr(0, 16), nullptr, 16);
  char shard[32];
  std::snprintf(shard, sizeof(shard), "shard-%05llu/",
                static_cast<unsigned long long>(h % static_cast<uint64_t>(shards)));
  return shard + episode_id + ".safetensors";
}

std::vector<TensorSpec> CacheTensorSpecs(const CacheFileHeader& h) {
  const int64_t T = h.frames;
  const auto V = static_cast<int64_t>(h.views.size());
  const int64_t hm = h.goal_grid_height;
  const int64_t wm = h.goal_grid_width;
  const int64_t gh = h.geometry_grid_height;
  const int64_t gw = h.geometry_grid_width;
  const auto width = static_cast<int64_t>(affordance::kTokenWidth);
  std::vector<TensorSpec> specs = {{"frame_index", DType::kI64, {T}},
                                   {"goal/mask", DType::kU8, {T, V, hm, wm}},
                                   {"affordance/tokens", DType::kF32, {T, h.slots, width}},
                                   {"affordance/valid", DType::kU8, {T, h.slots}},
                                   {"geometry/features", h.geometry_dtype, {T, V, gh, gw, h.dim}},
                                   {"geometry/valid", DType::kU8, {T, V, gh, gw}}};
  if (h.goal_binary) specs.push_back({"goal/mask_binary", DType::kU8, {T, V, hm, wm}});
  return specs;
}

StatusOr<CacheFileHeader> ParseCacheFileHeader(const std::map<std::string, std::string>& metadata,
                                               const std::string& where) {
  const json object = HeaderObject(metadata);
  const std::string label = where + ": __metadata__";
  GP_RETURN_IF_ERROR(CheckSchema(object, label, kCacheSchema, kCacheSchemaVersion));
  JsonFields f(object, label);
  CacheFileHeader h;
  h.episode_id = f.Get<std::string>("episode_id");
  h.frames = f.Get<int64_t>("frames");
  if (h.frames < 0) f.Fail("frames", "must be >= 0");
  h.views = f.Get<std::vector<std::string>>("views");
  h.teacher_id = f.Get<std::string>("teacher_id");
  const auto geometry_grid = f.GridSize("geometry_grid", kMaxGridSide);
  h.geometry_grid_height = geometry_grid[0];
  h.geometry_grid_width = geometry_grid[1];
  const auto goal_grid = f.GridSize("goal_grid", kMaxGridSide);
  h.goal_grid_height = goal_grid[0];
  h.goal_grid_width = goal_grid[1];
  const auto dtype = f.Get<std::string>("geometry_dtype");
  if (dtype == "BF16") {
    h.geometry_dtype = DType::kBF16;
  } else if (dtype != "F16" && f.status().ok()) {
    f.Fail("geometry_dtype", "'" + dtype + "' is neither F16 nor BF16");
  }
  h.resample = f.Get<std::string>("resample");
  h.rotation_layout = f.Get<std::string>("rotation_layout");
  h.source_digest = f.Get<std::string>("source_digest");
  ReadMetadataDoc(f.Object("metadata"), h);
  GP_RETURN_IF_ERROR(f.status());
  return h;
}

DatasetShape DatasetShape::Of(const CacheFileHeader& h) {
  return {h.views,
          h.teacher_id,
          {h.geometry_grid_height, h.geometry_grid_width},
          {h.goal_grid_height, h.goal_grid_width},
          h.dim,
          h.slots};
}

json ToJson(const DatasetShape& s) {
  return {{"views", s.views},
          {"teacher_id", s.teacher_id},
          {"geometry_grid", s.geometry_grid},
          {"goal_grid", s.goal_grid},
          {"dim", s.dim},
          {"slots", s.slots}};
}

json ToJson(const CacheIndexDoc& index) {
  json out = {{"schema", kCacheIndexSchema}, {"schema_version", kCacheIndexSchemaVersion}};
  if (index.shape) out.update(ToJson(*index.shape));
  json episodes = json::array();
  uint64_t frames = 0;
  uint64_t bytes = 0;
  for (const CacheIndexEntry& e : index.episodes) {
    episodes.push_back({{"episode_id", e.episode_id},
                        {"path", e.path},
                        {"frames", e.frames},
                        {"bytes", e.bytes},
                        {"digest", e.digest}});
    frames += e.frames;
    bytes += e.bytes;
  }
  json failed = json::array();
  for (const CacheIndexFailure& f : index.failed) {
    failed.push_back({{"episode_id", f.episode_id}, {"error", f.error}});
  }
  out["totals"] = {{"episodes", index.episodes.size()}, {"frames", frames}, {"bytes", bytes}};
  out["episodes"] = std::move(episodes);
  out["failed"] = std::move(failed);
  out["skipped"] = index.skipped;
  return out;
}

StatusOr<CacheIndexDoc> ParseCacheIndex(const json& j, const std::string& where) {
  GP_RETURN_IF_ERROR(CheckSchema(j, where, kCacheIndexSchema, kCacheIndexSchemaVersion));
  JsonFields f(j, where);
  CacheIndexDoc d;
  for (JsonFields& e : f.Objects("episodes")) {
    d.episodes.push_back({e.Get<std::string>("episode_id"), e.Get<std::string>("path"),
                          e.Get<uint64_t>("frames"), e.Get<uint64_t>("bytes"),
                          e.Get<std::string>("digest")});
  }
  for (JsonFields& e : f.Objects("failed")) {
    d.failed.push_back({e.Get<std::string>("episode_id"), e.Get<std::string>("error")});
  }
  d.skipped = f.Get<std::vector<std::string>>("skipped");
  JsonFields totals = f.Object("totals");
  d.total_frames = totals.Get<uint64_t>("frames");
  d.total_bytes = totals.Get<uint64_t>("bytes");
  if (!d.episodes.empty()) {
    DatasetShape s;
    s.views = f.Get<std::vector<std::string>>("views");
    s.teacher_id = f.Get<std::string>("teacher_id");
    s.geometry_grid = f.GridSize("geometry_grid", kMaxGridSide);
    s.goal_grid = f.GridSize("goal_grid", kMaxGridSide);
    s.dim = f.IntInRange("dim", 1, kMaxDim);
    s.slots = f.IntInRange("slots", 1, kMaxSlots);
    d.shape = std::move(s);
  }
  GP_RETURN_IF_ERROR(f.status());
  return d;
}

}  // namespace giftprep::cache

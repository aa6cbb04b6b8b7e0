// The training cache's files (schemas/cache): one episode's cache file (where it lives, its
// tensors and its header, the safetensors __metadata__) and the dataset's cache/index.json. The
// cache stages write them; the report and the Python reader read them. The parsers check every
// key and name the file and the key of the first bad one.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "pipeline/tensor_file.h"

namespace giftprep::cache {

inline constexpr char kCacheSchema[] = "giftprep.cache";
inline constexpr int kCacheSchemaVersion = 1;

// "shard-NNNNN/<episode id>.safetensors": the shard is the first 64 bits of XXH3-128(id) modulo
// `shards`, so an episode never moves when others come or go.
std::string CacheFilePath(const std::string& episode_id, int64_t shards);

// What a cache file's header says about its tensors.
struct CacheFileHeader {
  std::string episode_id;
  int64_t frames = 0;              // T
  std::vector<std::string> views;  // V, primary first
  std::string teacher_id;
  int64_t geometry_grid_height = 0;
  int64_t geometry_grid_width = 0;
  int64_t goal_grid_height = 0;
  int64_t goal_grid_width = 0;
  DType geometry_dtype = DType::kF16;
  std::string resample;
  std::string rotation_layout;
  std::string source_digest;
  int64_t slots = 0;         // K, from metadata.affordance.slots
  int64_t dim = 0;           // D, from metadata.teacher.dim
  bool goal_binary = false;  // metadata.goal.binary_threshold is set: goal/mask_binary exists
  // metadata.upstream: the digest of each upstream output the file was made from ("episode",
  // "goal_masks", "affordance", "teacher_features").
  std::map<std::string, std::string> upstream;
};

// The tensors a file with this header holds: frame_index [T] i64, goal/mask [T,V,hm,wm] u8
// (+ goal/mask_binary), affordance/tokens [T,K,20] f32, affordance/valid [T,K] u8,
// geometry/features [T,V,h,w,D] F16/BF16 and geometry/valid [T,V,h,w] u8.
std::vector<TensorSpec> CacheTensorSpecs(const CacheFileHeader& header);

// `where` names the file in errors.
[[nodiscard]] StatusOr<CacheFileHeader> ParseCacheFileHeader(
    const std::map<std::string, std::string>& metadata, const std::string& where);

inline constexpr char kCacheIndexSchema[] = "giftprep.cache_index";
inline constexpr int kCacheIndexSchemaVersion = 1;
inline constexpr char kCacheIndexFile[] = "index.json";

// What every episode file of a dataset must agree on.
struct DatasetShape {
  std::vector<std::string> views;
  std::string teacher_id;
  std::array<int64_t, 2> geometry_grid{};
  std::array<int64_t, 2> goal_grid{};
  int64_t dim = 0;
  int64_t slots = 0;
  bool operator==(const DatasetShape&) const = default;
  static DatasetShape Of(const CacheFileHeader& header);
};
nlohmann::json ToJson(const DatasetShape& shape);

struct CacheIndexEntry {
  std::string episode_id;
  std::string path;  // below the cache folder: "shard-NNNNN/<id>.safetensors"
  uint64_t frames = 0;
  uint64_t bytes = 0;
  std::string digest;  // XXH3-128 of the file, as the cache stage committed it
};

struct CacheIndexFailure {
  std::string episode_id;
  std::string error;
};

struct CacheIndexDoc {
  std::optional<DatasetShape> shape;  // unset when no episode has a cache file
  std::vector<CacheIndexEntry> episodes;
  std::vector<CacheIndexFailure> failed;
  std::vector<std::string> skipped;  // excluded by the filters, or without an episode artifact
  // As the file states them (ToJson writes the entries' sums; a reader compares).
  uint64_t total_frames = 0;
  uint64_t total_bytes = 0;
};

nlohmann::json ToJson(const CacheIndexDoc& index);
[[nodiscard]] StatusOr<CacheIndexDoc> ParseCacheIndex(const nlohmann::json& j,
                                                      const std::string& where);

}  // namespace giftprep::cache

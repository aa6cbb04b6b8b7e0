// The training cache (schemas/cache): per episode, one safetensors file in a
// shard folder holding everything a data loader needs (`cache` stage), and the dataset's
// `cache/index.json` (`cache_index` stage). Re-annotating an episode rewrites only its file
// (staged, then renamed over the old one) and its index entry.
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/stage.h"

namespace giftprep::cache {

inline constexpr int kCacheCodeVersion = 1;

// "shard-NNNNN/<episode id>.safetensors": the shard is the first 64 bits of XXH3-128(id) modulo
// `shards`, so an episode never moves when others come or go.
std::string CacheFilePath(const std::string& episode_id, int64_t shards);

std::unique_ptr<Stage> MakeCacheStage();
std::unique_ptr<Stage> MakeCacheIndexStage();

}  // namespace giftprep::cache

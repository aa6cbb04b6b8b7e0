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
#include "stages/cache/cache_file.h"

namespace giftprep::cache {

inline constexpr int kCacheCodeVersion = 1;


std::unique_ptr<Stage> MakeCacheStage();
std::unique_ptr<Stage> MakeCacheIndexStage();

}  // namespace giftprep::cache

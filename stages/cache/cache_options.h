// The `cache:` section of giftprep.yaml: how many shard folders the episode files spread over.
// Each field is declared once in cache_options.cc (pipeline/options.h): schema, defaults and parse
// come from there.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>

#include "pipeline/status.h"

namespace giftprep::cache {

struct CacheOptions {
  int64_t shards = 64;  // an episode's shard is XXH3(id) mod shards
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json CacheOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them (one field, no rule
// relates two).
[[nodiscard]] StatusOr<CacheOptions> ParseCacheOptions(const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json CacheOptionsJson(const CacheOptions& options);

}  // namespace giftprep::cache

#include "stages/cache/cache_options.h"

#include "pipeline/options.h"

namespace giftprep::cache {
namespace {

using nlohmann::json;
using options::FieldTable;

FieldTable<CacheOptions> MakeTable() {
  FieldTable<CacheOptions> t("cache", "The training cache (schemas/cache).");
  t.Field("shards", &CacheOptions::shards,
          {.doc = "Shard folders; an episode's is XXH3(id) mod shards.", .min = 1, .max = 99999});
  return t;
}

const FieldTable<CacheOptions>& Table() {
  static const FieldTable<CacheOptions> kTable = MakeTable();
  return kTable;
}

}  // namespace

json CacheOptionsSchema() { return Table().Schema(); }

StatusOr<CacheOptions> ParseCacheOptions(const json& section) { return Table().Parse(section); }

json CacheOptionsJson(const CacheOptions& options) { return Table().ToJson(options); }

}  // namespace giftprep::cache

// cache options: the default resolves as before (it enters fingerprints), parses back to the
// struct's default, and the range names its field.
#include "stages/cache/cache_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::cache {
namespace {

using nlohmann::json;

TEST(CacheOptions, DefaultsParseAndTheRangeNamesTheField) {
  const json defaults = SchemaDefaults(CacheOptionsSchema());
  EXPECT_EQ(defaults.dump(), R"({"shards":64})");
  auto o = ParseCacheOptions(defaults);
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->shards, CacheOptions{}.shards);
  EXPECT_EQ(ParseCacheOptions(json::parse(R"({"shards": 7})"))->shards, 7);
  EXPECT_EQ(ParseCacheOptions(json::parse(R"({"shards": 0})")).status().message(),
            "cache.shards: 0 is not in [1, 99999]");
}

}  // namespace
}  // namespace giftprep::cache

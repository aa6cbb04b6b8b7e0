// A cache file's header: parsed from the safetensors __metadata__ strings, with errors naming
// the file and the key, and the tensors it implies; the cache index, written and read back.
#include "stages/cache/cache_file.h"

#include <gtest/gtest.h>

#include <map>
#include <string>

namespace giftprep::cache {
namespace {

using nlohmann::json;

json MetadataDoc() {
  return {{"teacher", {{"dim", 64}}},
          {"affordance", {{"slots", 6}}},
          {"goal", {{"binary_threshold", 0.5}}},
          {"upstream",
           {{"episode", "e1"},
            {"goal_masks", "g1"},
            {"affordance", "a1"},
            {"teacher_features", "t1"}}}};
}

std::map<std::string, std::string> SampleHeader() {
  return {{"schema", "giftprep.cache"},
          {"schema_version", "1"},
          {"episode_id", "world/pick_0"},
          {"frames", "7"},
          {"views", R"(["agentview","wrist"])"},
          {"teacher_id", "123"},  // a plain string, even where it would parse as JSON
          {"geometry_grid", "[16,16]"},
          {"goal_grid", "[8,8]"},
          {"geometry_dtype", "BF16"},
          {"resample", "bilinear"},
          {"rotation_layout", "columns"},
          {"source_digest", "abc"},
          {"metadata", MetadataDoc().dump()}};
}

void ExpectError(const std::map<std::string, std::string>& md, const std::string& part) {
  auto h = ParseCacheFileHeader(md, "cache/x.safetensors");
  ASSERT_FALSE(h.ok()) << "accepted";
  EXPECT_NE(h.status().message().find("cache/x.safetensors: __metadata__: " + part),
            std::string::npos)
      << h.status().message();
}

TEST(CacheFileHeader, ParsesEveryKey) {
  auto h = ParseCacheFileHeader(SampleHeader(), "x.safetensors");
  ASSERT_TRUE(h.ok()) << h.status().message();
  EXPECT_EQ(h->frames, 7);
  EXPECT_EQ(h->views, (std::vector<std::string>{"agentview", "wrist"}));
  EXPECT_EQ(h->teacher_id, "123");
  EXPECT_EQ(h->geometry_dtype, DType::kBF16);
  EXPECT_EQ(h->dim, 64);
  EXPECT_EQ(h->slots, 6);
  EXPECT_TRUE(h->goal_binary);
  EXPECT_EQ(h->upstream.at("teacher_features"), "t1");
}

TEST(CacheFileHeader, TensorsFollowTheHeader) {
  auto h = ParseCacheFileHeader(SampleHeader(), "x.safetensors");
  ASSERT_TRUE(h.ok()) << h.status().message();
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const TensorSpec& s : CacheTensorSpecs(*h)) shapes[s.name] = s.shape;
  EXPECT_EQ(shapes.size(), 7U);
  EXPECT_EQ(shapes["geometry/features"], (std::vector<int64_t>{7, 2, 16, 16, 64}));
  EXPECT_EQ(shapes["affordance/tokens"], (std::vector<int64_t>{7, 6, 20}));
  EXPECT_EQ(shapes["goal/mask_binary"], (std::vector<int64_t>{7, 2, 8, 8}));
  h->goal_binary = false;
  EXPECT_EQ(CacheTensorSpecs(*h).size(), 6U);
}

TEST(CacheFileHeader, BadKeysAreNamed) {
  auto md = SampleHeader();
  md.erase("goal_grid");
  ExpectError(md, "goal_grid: required key is missing");
  md = SampleHeader();
  md["frames"] = "seven";
  ExpectError(md, "frames: expected an integer");
  md = SampleHeader();
  md["geometry_dtype"] = "F32";
  ExpectError(md, "geometry_dtype: 'F32' is neither F16 nor BF16");
  md = SampleHeader();
  md["geometry_grid"] = "[16]";
  ExpectError(md, "geometry_grid: [16] is not [h, w]");
  md = SampleHeader();
  md["metadata"] = "{not json";
  ExpectError(md, "metadata: expected an object");
  json doc = MetadataDoc();
  doc["affordance"]["slots"] = 0;
  md = SampleHeader();
  md["metadata"] = doc.dump();
  ExpectError(md, "metadata.affordance.slots: 0 is not 1..1024");
  doc = MetadataDoc();
  doc["upstream"].erase("episode");
  md["metadata"] = doc.dump();
  ExpectError(md, "metadata.upstream.episode: required key is missing");
  md = SampleHeader();
  md["schema"] = "giftprep.goal_masks";
  ExpectError(md, "schema: 'giftprep.goal_masks' is not giftprep.cache");
}

CacheIndexDoc SampleIndex() {
  CacheIndexDoc d;
  d.shape = DatasetShape{{"agentview"}, "builtin-v1", {16, 16}, {8, 8}, 64, 5};
  d.episodes = {{"a/x/demo_0", "shard-00001/a/x/demo_0.safetensors", 10, 1000, "d0"},
                {"a/x/demo_1", "shard-00003/a/x/demo_1.safetensors", 12, 1100, "d1"}};
  d.failed = {{"a/x/demo_2", "replay: boom"}};
  d.skipped = {"a/x/demo_3"};
  return d;
}

TEST(CacheIndex, WhatIsWrittenReadsBackTheSameWithTotals) {
  const json written = ToJson(SampleIndex());
  EXPECT_EQ(written["totals"], json({{"episodes", 2}, {"frames", 22}, {"bytes", 2100}}));
  EXPECT_EQ(written["geometry_grid"], json({16, 16}));
  auto read = ParseCacheIndex(written, "index.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_EQ(ToJson(*read), written);
  EXPECT_EQ(read->total_frames, 22U);
  ASSERT_TRUE(read->shape.has_value());
  EXPECT_EQ(*read->shape, *SampleIndex().shape);
}

TEST(CacheIndex, AnEmptyIndexHasNoShape) {
  CacheIndexDoc d;
  d.skipped = {"a/x/demo_3"};
  const json written = ToJson(d);
  EXPECT_FALSE(written.contains("views"));
  auto read = ParseCacheIndex(written, "index.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_FALSE(read->shape.has_value());
}

TEST(CacheIndex, BadFieldsNameTheirKey) {
  auto expect = [](const json& j, const std::string& part) {
    auto read = ParseCacheIndex(j, "cache/index.json");
    ASSERT_FALSE(read.ok()) << j.dump();
    EXPECT_NE(read.status().message().find("cache/index.json: " + part), std::string::npos)
        << read.status().message();
  };
  json j = ToJson(SampleIndex());
  j["episodes"][1]["frames"] = -3;
  expect(j, "episodes[1].frames: the integer -3 is out of range");
  j = ToJson(SampleIndex());
  j["episodes"][0].erase("digest");
  expect(j, "episodes[0].digest: required key is missing");
  j = ToJson(SampleIndex());
  j.erase("goal_grid");
  expect(j, "goal_grid: required key is missing");
  j = ToJson(SampleIndex());
  j["schema"] = "giftprep.cache";
  expect(j, "schema: 'giftprep.cache' is not giftprep.cache_index");
}

TEST(CacheFilePath, ShardsByTheEpisodeId) {
  const std::string p = CacheFilePath("demos/lift/demo_1", 16);
  EXPECT_EQ(p.rfind("shard-000", 0), 0U) << p;
  EXPECT_TRUE(p.ends_with("/demos/lift/demo_1.safetensors")) << p;
  EXPECT_EQ(CacheFilePath("demos/lift/demo_1", 16), p);
}

}  // namespace
}  // namespace giftprep::cache

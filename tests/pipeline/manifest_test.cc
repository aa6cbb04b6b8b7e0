#include "pipeline/manifest.h"

#include <gtest/gtest.h>

#include "tests/support/process.h"

namespace giftprep {
namespace {

FingerprintParts Parts() {
  FingerprintParts p;
  p.stage = "affordance";
  p.code_version = 2;
  p.schema_version = "episode/1";
  p.config = {{"affordance.slots", "4"}, {"affordance.layout", "\"columns\""}};
  p.upstream = {{"replay", "aaaa"}};
  p.source_digest = "ssss";
  return p;
}

TEST(Fingerprint, EveryPartMatters) {
  const std::string base = Parts().Fingerprint();
  EXPECT_EQ(base, Parts().Fingerprint());
  auto changed = [&](auto mutate) {
    FingerprintParts p = Parts();
    mutate(p);
    return p.Fingerprint() != base;
  };
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.stage = "cache"; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.code_version = 3; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.schema_version = "episode/2"; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.config["affordance.slots"] = "5"; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.upstream["replay"] = "bbbb"; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.source_digest = "tttt"; }));
  EXPECT_TRUE(changed([](FingerprintParts& p) { p.episodes_digest = "eeee"; }));
}

TEST(ExplainPartsChange, NamesEachChange) {
  FingerprintParts now = Parts();
  now.config["affordance.slots"] = "5";
  now.code_version = 3;
  now.upstream["replay"] = "cccc";
  now.source_digest = "zzzz";
  const auto reasons = ExplainPartsChange(Parts(), now);
  EXPECT_EQ(reasons, (std::vector<std::string>{"code version 2→3", "config affordance.slots 4→5",
                                               "upstream replay changed", "source changed"}));
  EXPECT_TRUE(ExplainPartsChange(Parts(), Parts()).empty());
}

TEST(EpisodeRecord, RoundTripsThroughDisk) {
  testing::TempDir dir;
  EpisodeRecord r;
  r.episode = "lift/demo_3";
  r.source = {"/data/lift.hdf5", {true, 100, 123456789, 42}, "dddd"};
  StageRecord s;
  s.fingerprint = Parts().Fingerprint();
  s.parts = Parts();
  s.outputs = {{"affordance/lift/demo_3/tokens.safetensors", {true, 10, 5, 7}, "oooo"}};
  s.output_digest = OutputDigest(s.outputs);
  s.warnings = {"slot 3 unused"};
  r.stages["affordance"] = s;
  ASSERT_TRUE(StoreEpisodeRecord(dir.path(), r).ok());
  EXPECT_TRUE(std::filesystem::exists(dir.path() / "lift" / "demo_3.json"));
  auto back = LoadEpisodeRecord(dir.path(), "lift/demo_3");
  ASSERT_TRUE(back.ok()) << back.status().message();
  ASSERT_TRUE(back->has_value());
  EXPECT_EQ(ToJson(**back).dump(), ToJson(r).dump());
}

TEST(EpisodeRecord, MissingIsEmptyAndCorruptNamesTheFile) {
  testing::TempDir dir;
  auto none = LoadEpisodeRecord(dir.path(), "a/b");
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
  testing::WriteText(dir.path() / "a" / "b.json", "{\"schema\": \"giftprep.manifest/1\", ");
  auto bad = LoadEpisodeRecord(dir.path(), "a/b");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("a/b.json: corrupt manifest record"), std::string::npos);
}

}  // namespace
}  // namespace giftprep

#include "pipeline/selection.h"

#include <gtest/gtest.h>

#include <set>

namespace giftprep {
namespace {

std::vector<EpisodeRef> Catalog() {
  std::vector<EpisodeRef> c;
  for (const char* id : {"lift/demo_0", "lift/demo_1", "lift/demo_2", "lift/demo_10", "can/demo_01",
                         "can/demo_02", "can/demo_03"}) {
    c.push_back({id, "", "", {}});
  }
  return c;
}

std::set<std::string> Ids(const std::vector<std::string>& patterns) {
  auto r = SelectEpisodes(Catalog(), patterns);
  EXPECT_TRUE(r.ok()) << r.status().message();
  std::set<std::string> out;
  if (r.ok()) {
    for (const auto& e : *r) out.insert(e.id);
  }
  return out;
}

TEST(SelectEpisodes, NoPatternSelectsAll) { EXPECT_EQ(Ids({}).size(), 7u); }

TEST(SelectEpisodes, ExactGlobRangeAndLists) {
  EXPECT_EQ(Ids({"lift/demo_1"}), (std::set<std::string>{"lift/demo_1"}));
  EXPECT_EQ(Ids({"can/*"}), (std::set<std::string>{"can/demo_01", "can/demo_02", "can/demo_03"}));
  EXPECT_EQ(Ids({"lift/demo_?"}),
            (std::set<std::string>{"lift/demo_0", "lift/demo_1", "lift/demo_2"}));
  EXPECT_EQ(Ids({"lift/demo_{1..10}"}),
            (std::set<std::string>{"lift/demo_1", "lift/demo_2", "lift/demo_10"}));
  EXPECT_EQ(Ids({"can/demo_{02..03}"}), (std::set<std::string>{"can/demo_02", "can/demo_03"}));
  EXPECT_EQ(Ids({"lift/demo_0,can/demo_01", "lift/demo_2"}),
            (std::set<std::string>{"lift/demo_0", "can/demo_01", "lift/demo_2"}));
}

TEST(SelectEpisodes, GlobStarDoesNotCrossSlash) {
  auto r = SelectEpisodes(Catalog(), {"*"});
  EXPECT_FALSE(r.ok());
}

TEST(SelectEpisodes, PatternMatchingNothingIsAnError) {
  auto r = SelectEpisodes(Catalog(), {"lift/demo_3"});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidInput);
  EXPECT_NE(r.status().message().find("-e lift/demo_3: matches no episode"), std::string::npos);
  EXPECT_NE(r.status().message().find("did you mean"), std::string::npos);
  EXPECT_FALSE(SelectEpisodes(Catalog(), {"lift/demo_{5..2}"}).ok());
}

TEST(Shard, ParsesAndRejects) {
  auto s = ParseShard("2/4");
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->index, 2u);
  EXPECT_EQ(s->count, 4u);
  EXPECT_FALSE(ParseShard("4/4").ok());
  EXPECT_FALSE(ParseShard("0/0").ok());
  EXPECT_FALSE(ParseShard("a/4").ok());
  EXPECT_FALSE(ParseShard("1").ok());
}

TEST(Shard, SplitIsAPartitionAndStable) {
  std::vector<std::string> ids;
  for (int i = 0; i < 1000; ++i) ids.push_back("src/demo_" + std::to_string(i));
  std::vector<int> per_shard(4, 0);
  for (const auto& id : ids) {
    int owners = 0;
    for (uint32_t k = 0; k < 4; ++k) {
      if (InShard(id, Shard{k, 4})) {
        ++owners;
        ++per_shard[k];
      }
    }
    EXPECT_EQ(owners, 1) << id;
    EXPECT_EQ(InShard(id, Shard{1, 4}), InShard(id, Shard{1, 4}));
  }
  for (int n : per_shard) EXPECT_GT(n, 150);  // roughly balanced
}

}  // namespace
}  // namespace giftprep

// status --explain's grouping: items waiting on an upstream rebuild count under its causes.
#include "tools/giftprep/explain.h"

#include <gtest/gtest.h>

namespace giftprep::cli {
namespace {

ItemStatus Item(std::string stage, std::string episode, std::vector<std::string> reasons,
                ItemState state = ItemState::kStale) {
  return {std::move(stage), std::move(episode), state, std::move(reasons)};
}

TEST(GroupByCause, DownstreamItemsCountUnderTheirRootCause) {
  std::vector<ItemStatus> items;
  for (const char* ep : {"a/1", "a/2", "a/3"}) {
    items.push_back(Item("replay", ep, {}, ItemState::kFresh));
    items.push_back(Item("affordance", ep, {"config affordance.slots 5→6"}));
    items.push_back(Item("cache", ep, {"upstream affordance will rebuild"}));
  }
  items.push_back(Item("report", "", {"upstream cache is not up to date"}));
  items.push_back(
      Item("stats", "", {"3 episode(s) not up to date (e.g. a/1)"}, ItemState::kWaiting));
  const std::vector<CauseGroup> groups = GroupByCause(items);
  ASSERT_EQ(groups.size(), 1u);
  EXPECT_EQ(groups[0].episodes, 3u);
  EXPECT_EQ(groups[0].min_stages, 2u);
  EXPECT_EQ(groups[0].max_stages, 2u);
  EXPECT_EQ(DescribeCauseGroup(groups[0]),
            "config affordance.slots 5→6: 3 episodes, 2 stages each (affordance, cache); "
            "dataset stages report, stats");
}

TEST(GroupByCause, SeveralCausesMostItemsFirstAndUnevenStageCounts) {
  const std::vector<ItemStatus> items = {
      Item("replay", "a/1", {"source changed"}),
      Item("affordance", "a/1", {"upstream replay will rebuild", "config affordance.slots 5→6"}),
      Item("affordance", "a/2", {"config affordance.slots 5→6"}),
      Item("affordance", "a/3", {"never built"}, ItemState::kNeverBuilt),
  };
  const std::vector<CauseGroup> groups = GroupByCause(items);
  ASSERT_EQ(groups.size(), 3u);
  EXPECT_EQ(DescribeCauseGroup(groups[0]),
            "source changed: 1 episode, 2 stages (replay, affordance)");
  EXPECT_EQ(DescribeCauseGroup(groups[1]),
            "config affordance.slots 5→6: 2 episodes, 1 stage each (affordance)");
  EXPECT_EQ(DescribeCauseGroup(groups[2]), "never built: 1 episode, 1 stage (affordance)");
}

TEST(GroupByCause, AnUpstreamReasonWithoutItsItemIsKeptAndFreshItemsAreLeftOut) {
  const std::vector<ItemStatus> items = {
      Item("cache", "a/1", {"upstream teacher failed"}, ItemState::kBlocked),
      Item("report", "", {"forced"}),
      Item("cache", "a/2", {}, ItemState::kFresh),
  };
  const std::vector<CauseGroup> groups = GroupByCause(items);
  ASSERT_EQ(groups.size(), 2u);
  EXPECT_EQ(DescribeCauseGroup(groups[0]), "upstream teacher failed: 1 episode, 1 stage (cache)");
  EXPECT_EQ(DescribeCauseGroup(groups[1]), "forced: dataset stage report");
  EXPECT_TRUE(GroupByCause({Item("cache", "a/2", {}, ItemState::kFresh)}).empty());
}

}  // namespace
}  // namespace giftprep::cli

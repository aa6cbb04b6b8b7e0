// `status --explain`: what will run, grouped by the change that causes it. An item stale only
// because an upstream item will rebuild is counted under that item's causes, so one edited
// option reads as one line ("config affordance.slots 5→6: 24 episodes, 3 stages each").
#pragma once

#include <string>
#include <vector>

#include "pipeline/engine.h"

namespace giftprep::cli {

struct CauseGroup {
  std::string cause;      // a reason as the engine words it
  size_t episodes = 0;    // distinct episodes with an item under this cause
  size_t min_stages = 0;  // per-episode stages under it, fewest and most
  size_t max_stages = 0;
  std::vector<std::string> stages;  // per-episode stages, in pipeline order
  std::vector<std::string> dataset_stages;
};

// Groups the items that are not fresh by root cause, most items first. `items` come in pipeline
// order, as Engine::Status returns them.
std::vector<CauseGroup> GroupByCause(const std::vector<ItemStatus>& items);

// One line per group: "<cause>: N episodes, K stages each (a, b); dataset stages: c".
std::string DescribeCauseGroup(const CauseGroup& group);

}  // namespace giftprep::cli

#include "tools/giftprep/explain.h"

#include <algorithm>
#include <map>
#include <optional>
#include <set>
#include <utility>

namespace giftprep::cli {
namespace {

// "upstream NAME is not up to date" / "upstream NAME will rebuild" / "upstream NAME failed":
// the upstream stage's name, or nothing for a reason of another kind.
std::optional<std::string> UpstreamNamed(const std::string& reason) {
  static const std::string kPrefix = "upstream ";
  if (!reason.starts_with(kPrefix)) return std::nullopt;
  const size_t end = reason.find(' ', kPrefix.size());
  if (end == std::string::npos) return std::nullopt;
  return reason.substr(kPrefix.size(), end - kPrefix.size());
}

using ItemKey = std::pair<std::string, std::string>;  // stage, episode ("" for dataset stages)

class CauseResolver {
 public:
  explicit CauseResolver(const std::vector<ItemStatus>& items) {
    for (const ItemStatus& it : items) {
      if (it.state == ItemState::kFresh) continue;
      by_key_[{it.stage, it.episode}] = &it;
      if (it.episode.empty()) continue;
      episodes_of_stage_[it.stage].push_back(&it);
      episode_items_.push_back(&it);
    }
  }

  // The reasons at the root of `item`'s: an upstream reason is replaced by that upstream item's
  // own roots (the same episode's item, or every episode's for a dataset stage reading a
  // per-episode one); a reason whose upstream item is not listed is kept as it is.
  const std::set<std::string>& Roots(const ItemStatus& item) {
    const ItemKey key{item.stage, item.episode};
    if (auto it = memo_.find(key); it != memo_.end()) return it->second;
    memo_[key];  // empty while resolving: a cycle ends here
    std::set<std::string> found;
    for (const std::string& reason : item.reasons) {
      // A dataset stage waiting for episodes waits on every episode item that will build.
      std::vector<const ItemStatus*> upstream =
          item.state == ItemState::kWaiting ? episode_items_ : UpstreamItems(reason, item.episode);
      if (upstream.empty()) {
        found.insert(reason);
        continue;
      }
      for (const ItemStatus* up : upstream) {
        const std::set<std::string>& up_roots = Roots(*up);
        found.insert(up_roots.begin(), up_roots.end());
      }
    }
    memo_[key] = std::move(found);
    return memo_[key];
  }

 private:
  std::vector<const ItemStatus*> UpstreamItems(const std::string& reason,
                                               const std::string& episode) const {
    const std::optional<std::string> stage = UpstreamNamed(reason);
    if (!stage) return {};
    if (auto it = by_key_.find({*stage, episode}); it != by_key_.end()) return {it->second};
    if (auto it = by_key_.find({*stage, ""}); it != by_key_.end()) return {it->second};
    if (episode.empty()) {
      if (auto it = episodes_of_stage_.find(*stage); it != episodes_of_stage_.end()) {
        return it->second;
      }
    }
    return {};
  }

  std::map<ItemKey, const ItemStatus*> by_key_;
  std::map<std::string, std::vector<const ItemStatus*>> episodes_of_stage_;
  std::vector<const ItemStatus*> episode_items_;
  std::map<ItemKey, std::set<std::string>> memo_;
};

void AppendOnce(std::vector<std::string>& list, const std::string& value) {
  if (std::find(list.begin(), list.end(), value) == list.end()) list.push_back(value);
}

}  // namespace

std::vector<CauseGroup> GroupByCause(const std::vector<ItemStatus>& items) {
  CauseResolver resolver(items);
  std::map<std::string, CauseGroup> groups;
  std::map<std::string, std::map<std::string, size_t>> stages_per_episode;  // cause -> ep -> n
  std::map<std::string, size_t> item_counts;
  std::vector<std::string> order;
  for (const ItemStatus& it : items) {
    if (it.state == ItemState::kFresh) continue;
    for (const std::string& cause : resolver.Roots(it)) {
      if (!groups.contains(cause)) order.push_back(cause);
      CauseGroup& g = groups[cause];
      g.cause = cause;
      ++item_counts[cause];
      if (it.episode.empty()) {
        AppendOnce(g.dataset_stages, it.stage);
      } else {
        AppendOnce(g.stages, it.stage);
        ++stages_per_episode[cause][it.episode];
      }
    }
  }
  std::vector<CauseGroup> out;
  for (const std::string& cause : order) {
    CauseGroup g = groups[cause];
    const auto& per_episode = stages_per_episode[cause];
    g.episodes = per_episode.size();
    for (const auto& [episode, n] : per_episode) {
      g.min_stages = g.min_stages == 0 ? n : std::min(g.min_stages, n);
      g.max_stages = std::max(g.max_stages, n);
    }
    out.push_back(std::move(g));
  }
  std::stable_sort(out.begin(), out.end(),
                   [&item_counts](const CauseGroup& a, const CauseGroup& b) {
                     return item_counts[a.cause] > item_counts[b.cause];
                   });
  return out;
}

std::string DescribeCauseGroup(const CauseGroup& g) {
  auto join = [](const std::vector<std::string>& v) {
    std::string s;
    for (const std::string& x : v) s += (s.empty() ? "" : ", ") + x;
    return s;
  };
  std::string line = g.cause + ":";
  if (g.episodes > 0) {
    const std::string stages = g.min_stages == g.max_stages ? std::to_string(g.max_stages)
                                                            : std::to_string(g.min_stages) + "–" +
                                                                  std::to_string(g.max_stages);
    line += " " + std::to_string(g.episodes) + (g.episodes == 1 ? " episode, " : " episodes, ") +
            stages + (g.max_stages == 1 ? " stage" : " stages") + (g.episodes == 1 ? "" : " each") +
            " (" + join(g.stages) + ")";
  }
  if (!g.dataset_stages.empty()) {
    line += std::string(g.episodes > 0 ? ";" : "") + " dataset stage" +
            (g.dataset_stages.size() == 1 ? " " : "s ") + join(g.dataset_stages);
  }
  return line;
}

}  // namespace giftprep::cli

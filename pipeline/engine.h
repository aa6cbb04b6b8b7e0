// The make-style engine: decides what is stale, runs it episode-parallel, commits
// outputs atomically, records everything in the manifest, and explains every decision.
#pragma once

#include <iosfwd>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "pipeline/registry.h"
#include "pipeline/selection.h"
#include "pipeline/status.h"
#include "pipeline/workspace.h"

namespace giftprep {

enum class ItemState {
  kFresh,       // up to date
  kStale,       // built once, something it depends on changed
  kNeverBuilt,  // no record
  kFailed,      // its last run failed
  kBlocked,     // an upstream stage failed for this episode
  kWaiting,     // dataset stage: some episodes are not built yet
};
const char* ItemStateName(ItemState s);

struct ItemStatus {
  std::string stage;
  std::string episode;  // empty for dataset stages
  ItemState state = ItemState::kNeverBuilt;
  std::vector<std::string> reasons;
};

// `status` without a listing of every item: the count of each state per stage (stages in plan
// order) and the items that are not fresh. At 100,000 episodes the fresh items alone would be
// 600,000 entries.
struct StatusSummary {
  std::vector<std::string> stages;
  std::map<std::string, std::map<ItemState, size_t>> counts;
  std::vector<ItemStatus> not_fresh;
};

struct PlanOptions {
  std::vector<std::string> targets;           // stage names; empty = all
  std::vector<std::string> episode_patterns;  // see SelectEpisodes
  Shard shard;
  bool force_all = false;
  std::set<std::string> force_stages;
  int jobs = 0;  // 0 = the config's make.jobs, then one per core
};

struct MakeOptions : PlanOptions {
  bool dry_run = false;
  bool keep_going = false;
  bool wait_for_lock = false;
  bool tty_progress = false;
  std::ostream* out = nullptr;  // summary, dry-run plan
  std::ostream* err = nullptr;  // progress, failures
};

struct MakeSummary {
  size_t built = 0;
  size_t up_to_date = 0;
  size_t failed = 0;
  size_t failed_on_config = 0;  // of `failed`: the configuration names what an episode lacks
  size_t blocked = 0;           // skipped because an upstream stage failed
  size_t waiting = 0;           // dataset stages left for later (some episodes unbuilt, or --shard)
  size_t would_run = 0;         // dry run
  double seconds = 0;
  std::string run_log;
};

struct CleanOptions {
  std::vector<std::string> stages;    // empty: every stage
  std::vector<std::string> episodes;  // patterns as for make; empty: every episode
  bool wait_for_lock = false;
  bool dry_run = false;
};

struct CleanResult {
  // Output files removed (or, in a dry run, that would be), relative to the output folder, in
  // the order they were found: episodes in workspace order, then the dataset stages.
  std::vector<std::string> files;
};

class Engine {
 public:
  Engine(const Workspace& ws, const Registry& registry) : ws_(ws), registry_(registry) {}

  // Read-only: the state of every (stage, episode) in the plan, and of each dataset stage.
  [[nodiscard]] StatusOr<std::vector<ItemStatus>> Status(const PlanOptions& options) const;
  // The same judgement, counted: fresh items are counted, not listed.
  [[nodiscard]] StatusOr<StatusSummary> Summarize(const PlanOptions& options) const;

  // Builds what is stale. A failed item is recorded and counted; the returned status is an
  // error only when the run could not proceed (bad options, lock, unwritable workspace).
  [[nodiscard]] StatusOr<MakeSummary> Make(const MakeOptions& options) const;

  // Removes the outputs and records of `options.stages` (all if empty) for the selected
  // episodes; a dry run removes nothing, takes no lock, and reports what it would remove.
  [[nodiscard]] StatusOr<CleanResult> Clean(const CleanOptions& options) const;

 private:
  // Status, with fresh items counted into `summary` instead of listed when it is given.
  [[nodiscard]] StatusOr<std::vector<ItemStatus>> Judge(const PlanOptions& options,
                                                        StatusSummary* summary) const;

  const Workspace& ws_;
  const Registry& registry_;
};

}  // namespace giftprep

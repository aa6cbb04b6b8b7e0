// Which episodes a command works on: `-e` patterns and `--shard I/N`.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"

namespace giftprep {

// One `-e` argument may hold several comma-separated patterns, each one of:
//   an exact id          lift/demo_3
//   a glob               'lift/*', 'lift/demo_?'   (fnmatch; '*' does not cross '/')
//   a numeric range      'lift/demo_{3..7}'        (inclusive, like bash brace ranges)
// A pattern that matches no episode is an error, so a typo never silently selects nothing.
[[nodiscard]] StatusOr<std::vector<EpisodeRef>> SelectEpisodes(
    const std::vector<EpisodeRef>& catalog, const std::vector<std::string>& patterns);

struct Shard {
  uint32_t index = 0;  // 0-based
  uint32_t count = 1;
  bool active() const { return count > 1 || index > 0; }
  std::string ToString() const { return std::to_string(index) + "/" + std::to_string(count); }
};

// "I/N" with 0 <= I < N. Slurm's SLURM_ARRAY_TASK_ID is 0-based when the array is --array=0-(N-1).
[[nodiscard]] StatusOr<Shard> ParseShard(const std::string& text);

// Deterministic split by episode id (xxHash of the id modulo N): stable when episodes are added.
bool InShard(const std::string& episode_id, const Shard& shard);

}  // namespace giftprep

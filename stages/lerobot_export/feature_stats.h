// Per-feature statistics laid out as LeRobot (v3.0 datasets) stores them: in meta/stats.json for
// the whole dataset and in the episodes table's "stats/<feature>/<stat>" columns per episode.
//
// A feature of shape `shape` is viewed as rows of its last dimension (width; 1 for a scalar):
// every statistic is per entry of that dimension, over all rows and leading dimensions, and
// `count` is the number of rows (frames), as LeRobot's compute_episode_stats gives. One
// deliberate difference: the quantiles are exact (numpy's default 'linear' method), where
// LeRobot estimates them from histograms. Pure: no files.
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/parquet_table.h"

namespace giftprep::lerobot_export {

// LeRobot's statistic names, in the order it writes them.
inline constexpr std::array<const char*, 10> kStatNames = {"min", "max", "mean", "std", "count",
                                                           "q01", "q10", "q50",  "q90", "q99"};

struct FeatureStats {
  // Each of length `width` (the last dimension of the feature's shape; 1 for a scalar).
  std::vector<double> min, max, mean, std, q01, q10, q50, q90, q99;
  int64_t count = 0;  // rows (frames)
};

// Stats over the rows of every part (same name, type and shape; e.g. one column per episode, or
// one for the whole dataset): min, max, mean, std (population), and the quantiles 0.01, 0.1,
// 0.5, 0.9, 0.99 at position q * (n - 1) between the sorted values, so that with one value they
// equal the mean. Bool counts as 0/1, half floats as their value. Errors (InvalidInput, naming
// the column): no parts, no rows, parts that differ in name, type or shape, a string column, a
// non-finite value (naming its row, and part where there are several).
[[nodiscard]] StatusOr<FeatureStats> ComputeStats(std::span<const Column* const> parts);
// The stats of one column (one episode's).
[[nodiscard]] inline StatusOr<FeatureStats> ComputeStats(const Column& column) {
  const Column* part = &column;
  return ComputeStats(std::span<const Column* const>(&part, 1));
}

// {"min": [...], "max": [...], "mean": [...], "std": [...], "count": [count], "q01": [...], ...}
// in kStatNames order, as LeRobot's meta/stats.json holds per feature.
nlohmann::ordered_json StatsToJson(const FeatureStats& stats);

// The episodes-table columns "stats/<feature>/<stat>" for every stat in kStatNames order, one
// row per element of `per_episode` (which share one width, as ComputeStats gives for one
// feature; with none the columns have no rows and width 1): float64 lists (plain, not
// fixed-size) of the width, and count an int64 list of length 1, as LeRobot writes them.
std::vector<Column> StatsColumns(const std::string& feature,
                                 const std::vector<FeatureStats>& per_episode);

// The stats of several parts (episodes) from theirs, as LeRobot's aggregate_stats combines them:
// min and max over the parts, mean weighted by count, std by the parallel-variance formula (both
// exact), and each quantile the count-weighted mean of the parts' (an estimate: quantiles do
// not combine). The parts must share one width; none is an error.
[[nodiscard]] StatusOr<FeatureStats> AggregateStats(const std::vector<FeatureStats>& parts);

}  // namespace giftprep::lerobot_export

#include "stages/lerobot_export/feature_stats.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <string>
#include <utility>

#include "pipeline/half.h"

namespace giftprep::lerobot_export {
namespace {

// The quantiles behind q01 ... q99, in kStatNames order.
constexpr std::array<double, 5> kQuantiles = {0.01, 0.10, 0.50, 0.90, 0.99};

// The FeatureStats member of each name in kStatNames; null for count, the one integer.
using StatMember = std::vector<double> FeatureStats::*;
constexpr std::array<StatMember, kStatNames.size()> kStatMembers = {&FeatureStats::min,
                                                                    &FeatureStats::max,
                                                                    &FeatureStats::mean,
                                                                    &FeatureStats::std,
                                                                    nullptr,
                                                                    &FeatureStats::q01,
                                                                    &FeatureStats::q10,
                                                                    &FeatureStats::q50,
                                                                    &FeatureStats::q90,
                                                                    &FeatureStats::q99};
constexpr std::array<StatMember, kQuantiles.size()> kQuantileMembers = {
    &FeatureStats::q01, &FeatureStats::q10, &FeatureStats::q50, &FeatureStats::q90,
    &FeatureStats::q99};

std::string Where(const Column& column) { return "column '" + column.name + "'"; }

std::string Describe(const Column& column) {
  std::string text = ElementTypeName(column.type);
  if (column.shape.empty()) return text + " scalar";
  text += " [";
  for (size_t i = 0; i < column.shape.size(); ++i) {
    text += (i > 0 ? ", " : "") + std::to_string(column.shape[i]);
  }
  return text + "]";
}

// Checks that the parts describe one numeric feature; returns their total rows.
StatusOr<int64_t> CheckParts(std::span<const Column* const> parts) {
  if (parts.empty()) return InvalidInput("feature stats: no columns given");
  const Column& first = *parts.front();
  if (first.type == ElementType::kString) {
    return InvalidInput(Where(first) + ": a string feature has no stats");
  }
  const int64_t per_row = first.ValuesPerRow();
  if (per_row <= 0) return InvalidInput(Where(first) + ": shape out of range: " + Describe(first));
  int64_t rows = 0;
  for (size_t p = 0; p < parts.size(); ++p) {
    const Column& part = *parts[p];
    if (part.name != first.name || part.type != first.type || part.shape != first.shape) {
      return InvalidInput(Where(first) + " (" + Describe(first) + "): part " + std::to_string(p) +
                          " is " + Where(part) + " (" + Describe(part) + ")");
    }
    if (part.ValueCount() % per_row != 0) {
      return InvalidInput(Where(first) + ": part " + std::to_string(p) + " holds " +
                          std::to_string(part.ValueCount()) +
                          " values, no whole number of rows of " + std::to_string(per_row));
    }
    rows += part.ValueCount() / per_row;
  }
  if (rows == 0) return InvalidInput(Where(first) + ": no rows");
  return rows;
}

template <typename T, typename ToDouble>
Status CheckFinite(const std::vector<T>& values, ToDouble to_double, int64_t per_row,
                   const std::string& what) {
  for (size_t i = 0; i < values.size(); ++i) {
    const double value = to_double(values[i]);
    if (!std::isfinite(value)) {
      return InvalidInput(what + ": row " + std::to_string(i / static_cast<size_t>(per_row)) +
                          " holds " +
                          (std::isnan(value) ? "NaN"
                           : value > 0       ? "inf"
                                             : "-inf") +
                          ", which has no stats");
    }
  }
  return Status::Ok();
}

// Only the float types can hold NaN or inf.
Status CheckFinite(const Column& part, const std::string& what) {
  const int64_t per_row = part.ValuesPerRow();
  const auto widen = [](auto v) { return static_cast<double>(v); };
  switch (part.type) {
    case ElementType::kFloat32:
      return CheckFinite(part.float32_values, widen, per_row, what);
    case ElementType::kFloat64:
      return CheckFinite(part.float64_values, widen, per_row, what);
    case ElementType::kFloat16:
      return CheckFinite(part.float16_values, HalfToFloat, per_row, what);
    default:
      return Status::Ok();
  }
}

template <typename T, typename ToDouble>
void AppendEntry(const std::vector<T>& values, ToDouble to_double, size_t width, size_t entry,
                 std::vector<double>& out) {
  for (size_t i = entry; i < values.size(); i += width) out.push_back(to_double(values[i]));
}

// Appends the values of one entry of the last dimension, from every row and leading index.
void AppendEntry(const Column& part, size_t width, size_t entry, std::vector<double>& out) {
  const auto widen = [](auto v) { return static_cast<double>(v); };
  switch (part.type) {
    case ElementType::kInt64:
      return AppendEntry(part.int64_values, widen, width, entry, out);
    case ElementType::kFloat32:
      return AppendEntry(part.float32_values, widen, width, entry, out);
    case ElementType::kFloat64:
      return AppendEntry(part.float64_values, widen, width, entry, out);
    case ElementType::kBool:
      return AppendEntry(part.bool_values, widen, width, entry, out);
    case ElementType::kUInt8:
      return AppendEntry(part.uint8_values, widen, width, entry, out);
    case ElementType::kFloat16:
      return AppendEntry(part.float16_values, HalfToFloat, width, entry, out);
    case ElementType::kString:
      return;  // refused by CheckParts
  }
}

// numpy's 'linear' quantile: position q * (n - 1) between the sorted values, interpolated from
// the nearer end as numpy does, so results match it bit for bit and stay within the two values.
double Quantile(const std::vector<double>& sorted, double q) {
  const double position = q * static_cast<double>(sorted.size() - 1);
  const double below = std::floor(position);
  const auto lo = static_cast<size_t>(below);
  const size_t hi = std::min(lo + 1, sorted.size() - 1);
  const double t = position - below;
  const double diff = sorted[hi] - sorted[lo];
  return t >= 0.5 ? sorted[hi] - diff * (1 - t) : sorted[lo] + diff * t;
}

// Appends the stats of one entry's values (sorting them) to `stats`. Welford's update keeps the
// mean of a constant exactly that constant and its std exactly 0.
void AppendEntryStats(std::vector<double>& values, FeatureStats& stats) {
  double mean = 0;
  double squares = 0;  // sum of squared deviations from the mean
  int64_t seen = 0;
  for (const double x : values) {
    ++seen;
    const double delta = x - mean;
    mean += delta / static_cast<double>(seen);
    squares += delta * (x - mean);
  }
  std::sort(values.begin(), values.end());
  stats.min.push_back(values.front());
  stats.max.push_back(values.back());
  stats.mean.push_back(mean);
  stats.std.push_back(std::sqrt(std::max(0.0, squares / static_cast<double>(values.size()))));
  for (size_t i = 0; i < kQuantiles.size(); ++i) {
    (stats.*kQuantileMembers[i]).push_back(Quantile(values, kQuantiles[i]));
  }
}

}  // namespace

StatusOr<FeatureStats> ComputeStats(std::span<const Column* const> parts) {
  GP_ASSIGN_OR_RETURN(const int64_t rows, CheckParts(parts));
  for (size_t p = 0; p < parts.size(); ++p) {
    const std::string what =
        Where(*parts[p]) + (parts.size() > 1 ? " (part " + std::to_string(p) + ")" : "");
    GP_RETURN_IF_ERROR(CheckFinite(*parts[p], what));
  }
  const Column& first = *parts.front();
  const auto width = static_cast<size_t>(first.shape.empty() ? 1 : first.shape.back());
  const auto per_entry = static_cast<size_t>(rows * first.ValuesPerRow()) / width;
  FeatureStats stats;
  stats.count = rows;
  std::vector<double> values;
  values.reserve(per_entry);
  for (size_t entry = 0; entry < width; ++entry) {
    values.clear();
    for (const Column* part : parts) AppendEntry(*part, width, entry, values);
    AppendEntryStats(values, stats);
  }
  return stats;
}

nlohmann::ordered_json StatsToJson(const FeatureStats& stats) {
  nlohmann::ordered_json json = nlohmann::ordered_json::object();
  for (size_t i = 0; i < kStatNames.size(); ++i) {
    json[kStatNames[i]] = kStatMembers[i] == nullptr
                              ? nlohmann::ordered_json::array({stats.count})
                              : nlohmann::ordered_json(stats.*kStatMembers[i]);
  }
  return json;
}

std::vector<Column> StatsColumns(const std::string& feature,
                                 const std::vector<FeatureStats>& per_episode) {
  const int64_t width =
      per_episode.empty() ? 1 : static_cast<int64_t>(per_episode.front().min.size());
  std::vector<Column> columns;
  columns.reserve(kStatNames.size());
  for (size_t i = 0; i < kStatNames.size(); ++i) {
    Column column{.name = "stats/" + feature + "/" + kStatNames[i], .fixed_size_lists = false};
    if (kStatMembers[i] == nullptr) {
      column.type = ElementType::kInt64;
      column.shape = {1};
      for (const FeatureStats& stats : per_episode) column.int64_values.push_back(stats.count);
    } else {
      column.type = ElementType::kFloat64;
      column.shape = {width};
      for (const FeatureStats& stats : per_episode) {
        const std::vector<double>& values = stats.*kStatMembers[i];
        column.float64_values.insert(column.float64_values.end(), values.begin(), values.end());
      }
    }
    columns.push_back(std::move(column));
  }
  return columns;
}

StatusOr<FeatureStats> AggregateStats(const std::vector<FeatureStats>& parts) {
  if (parts.empty()) return InvalidInput("no stats to aggregate");
  const size_t width = parts.front().mean.size();
  FeatureStats out = parts.front();
  int64_t total = 0;
  for (const FeatureStats& p : parts) {
    if (p.mean.size() != width) return InvalidInput("stats of different widths to aggregate");
    total += p.count;
  }
  out.count = total;
  for (size_t i = 0; i < width; ++i) {
    double mean = 0;
    for (const FeatureStats& p : parts) {
      mean += static_cast<double>(p.count) * p.mean[i];
      out.min[i] = std::min(out.min[i], p.min[i]);
      out.max[i] = std::max(out.max[i], p.max[i]);
    }
    mean = total > 0 ? mean / static_cast<double>(total) : 0;
    double variance = 0;
    for (const FeatureStats& p : parts) {
      const double delta = p.mean[i] - mean;
      variance += static_cast<double>(p.count) * (p.std[i] * p.std[i] + delta * delta);
    }
    out.mean[i] = mean;
    out.std[i] = total > 0 ? std::sqrt(variance / static_cast<double>(total)) : 0;
    for (StatMember q : kQuantileMembers) {
      double weighted = 0;
      for (const FeatureStats& p : parts) weighted += static_cast<double>(p.count) * (p.*q)[i];
      (out.*q)[i] = total > 0 ? weighted / static_cast<double>(total) : 0;
    }
  }
  return out;
}

}  // namespace giftprep::lerobot_export

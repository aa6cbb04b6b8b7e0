#include "stages/lerobot_export/feature_stats.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/lerobot_export/parquet_table.h"

// Expected numbers below were computed with numpy 2.2.6 on the same values widened to float64
// and reshaped to (-1, width): a.min(0), a.max(0), a.mean(0), a.std(0) (ddof 0), and
// np.quantile(a, q, axis=0) for q in 0.01, 0.1, 0.5, 0.9, 0.99 (method 'linear'). min, max, mean,
// std and count were also checked against LeRobot's get_feature_stats(x, axis=0, ...).

namespace giftprep::lerobot_export {
namespace {

StatusOr<FeatureStats> StatsOf(const std::vector<const Column*>& parts) {
  return ComputeStats(parts);
}

StatusOr<FeatureStats> StatsOf(const Column& column) {
  const std::vector<const Column*> parts = {&column};
  return ComputeStats(parts);
}

// min and max are values of the data, so exact. Mean and std come from a different summation
// order than numpy's, so agree to rounding. Quantiles interpolate as numpy does, so agree to
// the last bits.
void ExpectStats(const FeatureStats& got, const FeatureStats& want) {
  EXPECT_EQ(got.count, want.count);
  EXPECT_EQ(got.min, want.min);
  EXPECT_EQ(got.max, want.max);
  const auto near = [](const std::vector<double>& a, const std::vector<double>& b,
                       const char* what) {
    ASSERT_EQ(a.size(), b.size()) << what;
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_NEAR(a[i], b[i], 1e-12 * std::max(1.0, std::abs(b[i]))) << what << "[" << i << "]";
    }
  };
  near(got.mean, want.mean, "mean");
  near(got.std, want.std, "std");
  const auto same = [](const std::vector<double>& a, const std::vector<double>& b,
                       const char* what) {
    ASSERT_EQ(a.size(), b.size()) << what;
    for (size_t i = 0; i < a.size(); ++i) EXPECT_DOUBLE_EQ(a[i], b[i]) << what << "[" << i << "]";
  };
  same(got.q01, want.q01, "q01");
  same(got.q10, want.q10, "q10");
  same(got.q50, want.q50, "q50");
  same(got.q90, want.q90, "q90");
  same(got.q99, want.q99, "q99");
}

void ExpectError(const StatusOr<FeatureStats>& result, const std::vector<std::string>& words) {
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), StatusCode::kInvalidInput);
  for (const std::string& word : words) {
    EXPECT_NE(result.status().message().find(word), std::string::npos)
        << "'" << word << "' missing from: " << result.status().message();
  }
}

TEST(FeatureStats, ScalarInt64) {
  Column c{.name = "episode_index", .type = ElementType::kInt64};
  c.int64_values = {3, -1, 4, 1, 5, 9, 2, 6};
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  ExpectStats(*stats, {.min = {-1.0},
                       .max = {9.0},
                       .mean = {3.625},
                       .std = {2.912795049432761},
                       .q01 = {-0.86},
                       .q10 = {0.40000000000000013},
                       .q50 = {3.5},
                       .q90 = {6.8999999999999995},
                       .q99 = {8.79},
                       .count = 8});
}

// Shape (2, 3) over two parts of 2 and 3 rows: stats per entry of the last dimension over
// rows * 2 values, count the 5 rows.
TEST(FeatureStats, Float32PerLastDimensionOverRowsAndLeadingDimsOfEveryPart) {
  Column p0{.name = "observation.tokens", .type = ElementType::kFloat32, .shape = {2, 3}};
  p0.float32_values = {0.1f, -2.5f, 3.0f,  1.25f, 0.0f, -7.75f,
                       2.0f, 4.5f,  -1.0f, 0.3f,  8.0f, 2.25f};
  Column p1 = p0;
  p1.float32_values = {-0.6f, 1.0f, 5.5f, 3.75f, -3.0f, 0.125f, 1.5f, 2.5f,   -4.0f,
                       0.0f,  6.0f, 9.5f, -1.1f, 0.5f,  1.0f,   2.2f, -0.25f, 3.0f};
  auto stats = StatsOf({&p0, &p1});
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  ExpectStats(*stats, {.min = {-1.100000023841858, -3.0, -7.75},
                       .max = {3.75, 8.0, 9.5},
                       .mean = {0.9400000013411045, 1.675, 1.1625},
                       .std = {1.3981773947932532, 3.39125714153321, 4.562089022586035},
                       .q01 = {-1.055000023841858, -2.955, -7.4125},
                       .q10 = {-0.650000023841858, -2.55, -4.375},
                       .q50 = {0.7750000059604645, 0.75, 1.625},
                       .q90 = {2.3550000429153437, 6.199999999999999, 5.899999999999999},
                       .q99 = {3.6105000042915347, 7.82, 9.14},
                       .count = 5});
}

TEST(FeatureStats, BoolCountsAsZeroAndOne) {
  Column c{.name = "valid", .type = ElementType::kBool};
  c.bool_values = {1, 0, 1, 1, 0};
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  ExpectStats(*stats, {.min = {0.0},
                       .max = {1.0},
                       .mean = {0.6},
                       .std = {0.48989794855663565},
                       .q01 = {0.0},
                       .q10 = {0.0},
                       .q50 = {1.0},
                       .q90 = {1.0},
                       .q99 = {1.0},
                       .count = 5});
}

TEST(FeatureStats, UInt8) {
  Column c{.name = "mask", .type = ElementType::kUInt8, .shape = {2}};
  c.uint8_values = {0, 255, 10, 200, 255, 0, 7, 7};
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  ExpectStats(*stats, {.min = {0.0, 0.0},
                       .max = {255.0, 255.0},
                       .mean = {68.0, 115.5},
                       .std = {108.0254599619923, 113.70246259426398},
                       .q01 = {0.21, 0.21},
                       .q10 = {2.1000000000000005, 2.1000000000000005},
                       .q50 = {8.5, 103.5},
                       .q90 = {181.50000000000006, 238.5},
                       .q99 = {247.64999999999995, 253.35},
                       .count = 4});
}

// Half bits decode to their values: 0.5, -1.25, 1000, 0.0999755859375 (0x2E66), -2, 65504 (the
// largest half), 2^-24 (the smallest subnormal), 0.
TEST(FeatureStats, Float16DecodesHalves) {
  Column c{.name = "features", .type = ElementType::kFloat16, .shape = {2}};
  c.float16_values = {0x3800, 0xBD00, 0x63D0, 0x2E66, 0xC000, 0x7BFF, 0x0001, 0x0000};
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  ExpectStats(*stats, {.min = {-2.0, -1.25},
                       .max = {1000.0, 65504.0},
                       .mean = {249.62500001490116, 16375.712493896484},
                       .std = {433.23021809144456, 28364.2300214613},
                       .q01 = {-1.9399999982118608, -1.2125},
                       .q10 = {-1.3999999821186064, -0.875},
                       .q50 = {0.2500000298023224, 0.04998779296875},
                       .q90 = {700.1500000000002, 45852.82999267579},
                       .q99 = {970.0149999999998, 63538.88299926756},
                       .count = 4});
}

// LeRobot sets the quantiles of fewer than 2 rows to the mean; with one row every statistic
// but std is that row's value.
TEST(FeatureStats, SingleRowQuantilesEqualTheMean) {
  Column c{.name = "action", .type = ElementType::kFloat64, .shape = {3}};
  c.float64_values = {1.5, -2.0, 0.1};
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  const std::vector<double> row = {1.5, -2.0, 0.1};
  EXPECT_EQ(stats->count, 1);
  EXPECT_EQ(stats->min, row);
  EXPECT_EQ(stats->max, row);
  EXPECT_EQ(stats->mean, row);
  EXPECT_EQ(stats->std, std::vector<double>(3, 0.0));
  for (const auto* q : {&stats->q01, &stats->q10, &stats->q50, &stats->q90, &stats->q99}) {
    EXPECT_EQ(*q, stats->mean);
  }
}

// numpy gives np.std(np.full(7, 0.1)) = 1.3877787807814457e-17 and a mean of
// 0.09999999999999999; a constant's std here is exactly 0 and its mean the constant.
TEST(FeatureStats, ConstantColumnHasStdExactlyZero) {
  Column c{.name = "gripper", .type = ElementType::kFloat64};
  c.float64_values = std::vector<double>(7, 0.1);
  auto stats = StatsOf(c);
  ASSERT_TRUE(stats.ok()) << stats.status().message();
  EXPECT_EQ(stats->std, std::vector<double>{0.0});
  EXPECT_EQ(stats->mean, std::vector<double>{0.1});
  EXPECT_EQ(stats->min, std::vector<double>{0.1});
  EXPECT_EQ(stats->q50, std::vector<double>{0.1});
  EXPECT_EQ(stats->q99, std::vector<double>{0.1});
  EXPECT_EQ(stats->count, 7);
}

TEST(FeatureStats, StringColumnIsAnError) {
  Column c{.name = "task", .type = ElementType::kString};
  c.string_values = {"lift", "open"};
  ExpectError(StatsOf(c), {"'task'", "string"});
}

TEST(FeatureStats, NonFiniteValueIsAnErrorNamingColumnAndRow) {
  Column p0{.name = "observation.state", .type = ElementType::kFloat32, .shape = {2}};
  p0.float32_values = {0.0f, 1.0f, 2.0f, 3.0f};
  Column p1 = p0;
  p1.float32_values = {0.0f, 1.0f, 2.0f, 3.0f, 4.0f, std::numeric_limits<float>::quiet_NaN()};
  ExpectError(StatsOf({&p0, &p1}), {"'observation.state'", "part 1", "row 2", "NaN"});

  Column half{.name = "halves", .type = ElementType::kFloat16};
  half.float16_values = {0x3C00, 0x7C00};  // 1, +inf
  ExpectError(StatsOf(half), {"'halves'", "row 1", "inf"});
  half.float16_values = {0x7E00};  // a half NaN
  ExpectError(StatsOf(half), {"'halves'", "row 0", "NaN"});

  Column wide{.name = "wide", .type = ElementType::kFloat64, .shape = {3}};
  wide.float64_values = {0, 0, 0, 0, -std::numeric_limits<double>::infinity(), 0};
  ExpectError(StatsOf(wide), {"'wide'", "row 1", "-inf"});
}

TEST(FeatureStats, MismatchedPartsAreAnError) {
  Column p0{.name = "action", .type = ElementType::kFloat32, .shape = {2}};
  p0.float32_values = {0.0f, 1.0f};
  Column shape = p0;
  shape.shape = {1, 2};
  ExpectError(StatsOf({&p0, &shape}), {"'action'", "part 1", "float32 [2]", "float32 [1, 2]"});
  Column type{.name = "action", .type = ElementType::kFloat64, .shape = {2}};
  type.float64_values = {0.0, 1.0};
  ExpectError(StatsOf({&p0, &type}), {"'action'", "part 1", "float64 [2]"});
  Column name = p0;
  name.name = "observation.state";
  ExpectError(StatsOf({&p0, &name}), {"'action'", "'observation.state'"});
}

TEST(FeatureStats, NoPartsOrNoRowsIsAnError) {
  ExpectError(StatsOf(std::vector<const Column*>{}), {"no columns"});
  const Column empty{.name = "action", .type = ElementType::kFloat32, .shape = {2}};
  ExpectError(StatsOf({&empty, &empty}), {"'action'", "no rows"});
}

TEST(FeatureStats, StatsToJsonInLeRobotOrderWithCountAsAList) {
  const FeatureStats stats = {.min = {-1.0, 0.0},
                              .max = {2.0, 3.5},
                              .mean = {0.5, 1.75},
                              .std = {1.5, 1.75},
                              .q01 = {-0.97, 0.035},
                              .q10 = {-0.7, 0.35},
                              .q50 = {0.5, 1.75},
                              .q90 = {1.7, 3.15},
                              .q99 = {1.97, 3.465},
                              .count = 42};
  const nlohmann::ordered_json json = StatsToJson(stats);
  std::vector<std::string> keys;
  for (const auto& [key, value] : json.items()) keys.push_back(key);
  EXPECT_EQ(keys, (std::vector<std::string>{"min", "max", "mean", "std", "count", "q01", "q10",
                                            "q50", "q90", "q99"}));
  ASSERT_TRUE(json["count"].is_array());
  ASSERT_EQ(json["count"].size(), 1u);
  EXPECT_TRUE(json["count"][0].is_number_integer());
  EXPECT_EQ(json.dump(), R"({"min":[-1.0,0.0],"max":[2.0,3.5],"mean":[0.5,1.75],"std":[1.5,1.75],)"
                         R"("count":[42],"q01":[-0.97,0.035],"q10":[-0.7,0.35],"q50":[0.5,1.75],)"
                         R"("q90":[1.7,3.15],"q99":[1.97,3.465]})");
}

TEST(FeatureStats, StatsColumnsFormAValidEpisodesTable) {
  Column e0{.name = "observation.state", .type = ElementType::kFloat32, .shape = {3}};
  e0.float32_values = {0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f};
  Column e1 = e0;
  e1.float32_values = {-1.0f, -2.0f, -3.0f};
  std::vector<FeatureStats> per_episode;
  for (const Column* episode : {&e0, &e1}) {
    auto stats = StatsOf(*episode);
    ASSERT_TRUE(stats.ok()) << stats.status().message();
    per_episode.push_back(*stats);
  }
  const std::vector<Column> columns = StatsColumns("observation.state", per_episode);
  ASSERT_EQ(columns.size(), kStatNames.size());
  for (size_t i = 0; i < columns.size(); ++i) {
    const Column& c = columns[i];
    SCOPED_TRACE(c.name);
    EXPECT_EQ(c.name, std::string("stats/observation.state/") + kStatNames[i]);
    EXPECT_FALSE(c.fixed_size_lists);
    if (std::string(kStatNames[i]) == "count") {
      EXPECT_EQ(c.type, ElementType::kInt64);
      EXPECT_EQ(c.shape, std::vector<int64_t>{1});
      EXPECT_EQ(c.int64_values, (std::vector<int64_t>{2, 1}));
    } else {
      EXPECT_EQ(c.type, ElementType::kFloat64);
      EXPECT_EQ(c.shape, std::vector<int64_t>{3});
      EXPECT_EQ(c.float64_values.size(), 6u);
    }
  }
  // Episode 0 has rows (0, 1, 2) and (3, 4, 5); episode 1 the one row (-1, -2, -3).
  EXPECT_EQ(columns[0].float64_values, (std::vector<double>{0, 1, 2, -1, -2, -3}));        // min
  EXPECT_EQ(columns[1].float64_values, (std::vector<double>{3, 4, 5, -1, -2, -3}));        // max
  EXPECT_EQ(columns[2].float64_values, (std::vector<double>{1.5, 2.5, 3.5, -1, -2, -3}));  // mean
  EXPECT_EQ(columns[3].float64_values, (std::vector<double>{1.5, 1.5, 1.5, 0, 0, 0}));     // std
  // q50 of two values is their midpoint.
  EXPECT_EQ(columns[7].float64_values, (std::vector<double>{1.5, 2.5, 3.5, -1, -2, -3}));
  const Table table{.columns = columns};
  const Status valid = table.Validate();
  EXPECT_TRUE(valid.ok()) << valid.message();
  EXPECT_EQ(table.RowCount(), 2);
}

// Two episodes of a scalar: {1, 2, 3} and {10, 20}. The aggregate's min, max, mean and std are
// those of all five values; its quantiles the count-weighted means of the episodes'.
TEST(FeatureStats, AggregateCombinesEpisodesAsLeRobotDoes) {
  Column a{.name = "x", .type = ElementType::kFloat64};
  a.float64_values = {1, 2, 3};
  Column b{.name = "x", .type = ElementType::kFloat64};
  b.float64_values = {10, 20};
  auto sa = StatsOf(a);
  auto sb = StatsOf(b);
  ASSERT_TRUE(sa.ok() && sb.ok());
  auto all = AggregateStats({*sa, *sb});
  ASSERT_TRUE(all.ok()) << all.status().message();
  EXPECT_EQ(all->count, 5);
  EXPECT_EQ(all->min, std::vector<double>{1});
  EXPECT_EQ(all->max, std::vector<double>{20});
  EXPECT_NEAR(all->mean[0], 7.2, 1e-12);
  EXPECT_NEAR(all->std[0], 7.138627319029899, 1e-12);  // numpy.std([1, 2, 3, 10, 20])
  EXPECT_NEAR(all->q50[0], (3 * 2.0 + 2 * 15.0) / 5, 1e-12);
  sb->mean.push_back(0);
  EXPECT_FALSE(AggregateStats({*sa, *sb}).ok());
  EXPECT_FALSE(AggregateStats({}).ok());
}

}  // namespace
}  // namespace giftprep::lerobot_export

// report options: the defaults resolve as before (they enter fingerprints), parse back to the
// struct's defaults, report.json's thresholds are the resolved section, and each rule names its
// field.
#include "stages/report/report_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::report {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(ReportOptionsSchema()); }

std::string Error(const json& patch) {
  json section = Defaults();
  section.merge_patch(patch);
  auto o = ParseReportOptions(section);
  return o.ok() ? "ok" : o.status().message();
}

TEST(ReportOptions, ResolvedDefaultsAreUnchangedAndParseToTheStructDefaults) {
  EXPECT_EQ(Defaults().dump(),
            R"({"anchor":{"max_frame_fraction":0.8},"closure":{"max_mismatch_fraction":0.1},)"
            R"("features":{"max_saturated_fraction":0.0,"saturation_level":0.99},)"
            R"("goal_masks":{"max_empty_fraction":0.5,"views":[]},)"
            R"("grasp":{"max_distance_m":0.1,"min_distance_m":0.0},)"
            R"("html":{"max_failing_thumbnails":60,"max_table_rows":500,"sample_thumbnails":12,)"
            R"("thumbnail_frame":"anchor"},"poses":{"max_rmse_m":0.01,)"
            R"("max_rotation_step_rad":2.0,"max_translation_step_m":0.1,)"
            R"("max_unconfident_fraction":0.5,"min_inlier_ratio":0.5},)"
            R"("rotation":{"max_decode_error":0.0001},"verify_digests":true})");
  auto o = ParseReportOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(ThresholdsJson(*o).dump(), Defaults().dump());
  EXPECT_EQ(ThresholdsJson(ReportOptions{}).dump(), Defaults().dump());
}

TEST(ReportOptions, ThresholdsAreWrittenAsParsed) {
  auto o = ParseReportOptions(json::parse(R"({"grasp": {"max_distance_m": 1},
      "html": {"thumbnail_frame": "first"}, "goal_masks": {"views": ["agentview"]}})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->max_grasp_distance, 1.0);
  EXPECT_EQ(o->thumbnail_frame, "first");
  EXPECT_EQ(o->mask_views, std::vector<std::string>{"agentview"});
  // report.json records numbers of number fields as numbers (1.0) whatever the YAML wrote.
  EXPECT_EQ(ThresholdsJson(*o)["grasp"]["max_distance_m"].dump(), "1.0");
}

TEST(ReportOptions, RulesNameTheField) {
  EXPECT_EQ(Error({{"grasp", {{"min_distance_m", 0.2}}}}),
            "report.grasp.min_distance_m: 0.2 must be < report.grasp.max_distance_m (0.1)");
  EXPECT_EQ(Error({{"goal_masks", {{"views", {"a", ""}}}}}),
            "report.goal_masks.views[1]: empty view name");
  EXPECT_EQ(Error({{"goal_masks", {{"max_empty_fraction", 1.5}}}}),
            "report.goal_masks.max_empty_fraction: 1.5 is not in [0, 1]");
  EXPECT_EQ(Error({{"html", {{"thumbnail_frame", "last"}}}}),
            "report.html.thumbnail_frame: 'last' is not one of anchor, first");
}

}  // namespace
}  // namespace giftprep::report

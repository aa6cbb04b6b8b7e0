// teacher_features options: the defaults resolve as before (they enter fingerprints), parse back
// to the struct's defaults, and each rule, the chosen teacher's included, names its field.
#include "stages/teacher_features/teacher_features_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::teacher_features {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(TeacherFeaturesOptionsSchema()); }

std::string Error(const json& patch) {
  json section = Defaults();
  section.merge_patch(patch);
  auto o = ParseTeacherFeaturesOptions(section);
  return o.ok() ? "ok" : o.status().message();
}

TEST(TeacherFeaturesOptions, ResolvedDefaultsAreUnchangedAndParseToTheStructDefaults) {
  EXPECT_EQ(Defaults().dump(),
            R"({"builtin":{"grid_height":37,"grid_width":37,"max_depth":10.0,)"
            R"("min_valid_fraction":0.5},"external":{"command":[],"frame_timeout_s":300.0,)"
            R"("max_processes":1,"startup_timeout_s":600.0},"grid_height":16,"grid_width":16,)"
            R"("precomputed":{"path":"features/{episode}.safetensors"},"resample":"bilinear",)"
            R"("teacher":"builtin","views":[]})");
  auto o = ParseTeacherFeaturesOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(TeacherFeaturesOptionsJson(*o), TeacherFeaturesOptionsJson(TeacherFeaturesOptions{}));
}

TEST(TeacherFeaturesOptions, ParseReadsTheSection) {
  auto o = ParseTeacherFeaturesOptions(json::parse(R"({"teacher": "external", "views": ["a"],
      "grid_height": 8, "resample": "area",
      "external": {"command": ["python3", "t.py"], "max_processes": 2, "frame_timeout_s": 5}})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->teacher, "external");
  EXPECT_EQ(o->views, std::vector<std::string>{"a"});
  EXPECT_EQ(o->grid_height, 8);
  EXPECT_EQ(o->mode, ResampleMode::kArea);
  EXPECT_EQ(o->external.command, (std::vector<std::string>{"python3", "t.py"}));
  EXPECT_EQ(o->external_max_processes, 2);
  EXPECT_EQ(o->external.frame_timeout_s, 5.0);
  EXPECT_EQ(o->external.startup_timeout_s, 600.0);
}

TEST(TeacherFeaturesOptions, TheChosenTeachersRulesApply) {
  EXPECT_EQ(
      Error({{"teacher", "external"}}).rfind("teacher_features.external.command: is empty", 0), 0U);
  // The same empty command is fine while another teacher is chosen.
  EXPECT_EQ(Error({{"external", {{"command", json::array()}}}}), "ok");
  EXPECT_EQ(Error({{"teacher", "precomputed"}, {"precomputed", {{"path", "f.safetensors"}}}}),
            "teacher_features.precomputed.path: 'f.safetensors' must contain {episode}");
}

TEST(TeacherFeaturesOptions, RangesAreTheSchemas) {
  EXPECT_EQ(Error({{"grid_width", 0}}), "teacher_features.grid_width: 0 is not in [1, 1024]");
  // The external teacher keeps its deadlines inside steady_clock's range.
  EXPECT_EQ(Error({{"external", {{"startup_timeout_s", 2e9}}}}),
            "teacher_features.external.startup_timeout_s: 2e+09 is above the maximum 1e+09");
  EXPECT_EQ(Error({{"builtin", {{"min_valid_fraction", 0}}}}),
            "teacher_features.builtin.min_valid_fraction: 0 must be greater than 0");
}

}  // namespace
}  // namespace giftprep::teacher_features

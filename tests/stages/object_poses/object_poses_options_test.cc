// object_poses options: the defaults resolve as before (they enter fingerprints) and are the
// estimator's; the schema's bounds sit within the estimator's own checks, so every value the
// workspace accepts also runs; each rule names its field.
#include "stages/object_poses/object_poses_options.h"

#include <gtest/gtest.h>

#include <functional>

#include "pipeline/yaml_schema.h"

namespace giftprep::object_poses {
namespace {

using nlohmann::json;

json Defaults() { return SchemaDefaults(ObjectPosesOptionsSchema()); }

std::string Error(const json& patch) {
  json section = Defaults();
  section.merge_patch(patch);
  auto o = ParseObjectPosesOptions(section);
  return o.ok() ? "ok" : o.status().message();
}

TEST(ObjectPosesOptions, ResolvedDefaultsAreUnchangedAndAreTheEstimators) {
  EXPECT_EQ(Defaults().dump(),
            R"({"camera":"","cleanup":{"flying_pixel_threshold_m":0.02,"mask_erosion_px":1,)"
            R"("max_depth_m":3.0,"max_points":5000,"min_depth_m":0.1,"voxel_size_m":0.003},)"
            R"("grasp":{"closure_threshold":0.5,"max_ee_distance_m":0.08},"hypotheses":256,)"
            R"("icp":{"free_space_margin_m":0.02,"inlier_threshold_m":0.006,"loss":"cauchy",)"
            R"("loss_scale_m":0.003,"max_correspondence_m":0.02,"max_iterations":30,)"
            R"("min_inlier_ratio":0.35,"silhouette_weight":3.0},"init":{"tie_tolerance":0.15,)"
            R"("up_world":[0.0,0.0,1.0]},"min_visible_points":30,"mode":"privileged",)"
            R"("quality":{"jump_min_visible_fraction":0.8,"max_free_space_fraction":0.1,)"
            R"("max_grasp_deviation_m":0.005,"max_grasp_deviation_rad":0.05,)"
            R"("max_innovation_m":0.02,"max_rotation_sigma_rad":0.025,"min_visible_fraction":0.5},)"
            R"("smoothing":true,"warn_interpolated_fraction":0.2})");
  auto o = ParseObjectPosesOptions(Defaults());
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(ObjectPosesOptionsJson(*o), ObjectPosesOptionsJson(ObjectPosesOptions{}));
  EXPECT_EQ(o->estimator.icp.loss, EstimatorOptions{}.icp.loss);
  EXPECT_EQ(o->estimator.init.up_world, EstimatorOptions{}.init.up_world);
}

TEST(ObjectPosesOptions, ParseReadsTheSection) {
  auto o = ParseObjectPosesOptions(json::parse(R"({"mode": "estimate", "camera": "front",
      "icp": {"loss": "huber", "max_iterations": 12}, "init": {"up_world": [0, 1, 0]},
      "smoothing": false, "min_visible_points": 6})"));
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->mode, ObjectPosesOptions::Mode::kEstimate);
  EXPECT_EQ(o->camera, "front");
  EXPECT_EQ(o->estimator.icp.loss, RobustLoss::kHuber);
  EXPECT_EQ(o->estimator.icp.max_iterations, 12);
  EXPECT_EQ(o->estimator.init.up_world, Eigen::Vector3d(0, 1, 0));
  EXPECT_FALSE(o->estimator.smoothing.enabled);
  EXPECT_EQ(o->estimator.min_visible_points, 6);
  EXPECT_EQ(o->estimator.cleanup.max_points, EstimatorOptions{}.cleanup.max_points);
}

TEST(ObjectPosesOptions, RulesNameTheField) {
  // Registration solves for 6 degrees of freedom: fewer points are refused by the schema's bound.
  EXPECT_EQ(Error({{"min_visible_points", 5}}),
            "object_poses.min_visible_points: 5 is not in [6, 1000000]");
  EXPECT_EQ(Error({{"cleanup", {{"min_depth_m", 4.0}}}}),
            "object_poses.cleanup.min_depth_m: 4 must be < object_poses.cleanup.max_depth_m (3)");
  EXPECT_EQ(Error({{"cleanup", {{"voxel_size_m", 0.5}}}}),
            "object_poses.cleanup.voxel_size_m: 0.5 is not in [0, 0.1]");
  EXPECT_EQ(Error({{"init", {{"up_world", {0, 1}}}}}),
            "object_poses.init.up_world: expected [x, y, z] (or [0, 0, 0]: off), got [0,1]");
  EXPECT_EQ(Error({{"icp", {{"loss", "l2"}}}}),
            "object_poses.icp.loss: 'l2' is not one of none, huber, cauchy, tukey");
}

// Every numeric field at each end of its schema range (just inside an exclusive bound) passes
// the estimator's own checks: the workspace never accepts a value the run would refuse.
TEST(ObjectPosesOptions, SchemaBoundsAreWithinTheEstimatorsChecks) {
  const json schema = ObjectPosesOptionsSchema();
  int checked = 0;
  std::function<void(const json&, const std::string&)> walk = [&](const json& node,
                                                                  const std::string& path) {
    if (node.value("type", "") == "object") {
      for (const auto& [key, sub] : node["properties"].items())
        walk(sub, path.empty() ? key : path + "." + key);
      return;
    }
    std::vector<double> ends;
    if (node.contains("minimum")) ends.push_back(node["minimum"].get<double>());
    if (node.contains("maximum")) ends.push_back(node["maximum"].get<double>());
    if (node.contains("exclusiveMinimum"))
      ends.push_back(node["exclusiveMinimum"].get<double>() + 1e-9);
    for (double v : ends) {
      // min_depth_m < max_depth_m <= 100 (their own rule): the lower bound's top end is open.
      if (path == "cleanup.min_depth_m" && v == 100) v = 99.9;
      SCOPED_TRACE(path + " = " + std::to_string(v));
      json value = node["type"] == "integer" ? json(static_cast<int64_t>(v)) : json(v);
      json patch = json::object();
      json* at = &patch;
      std::string rest = path;
      for (size_t dot = rest.find('.'); dot != std::string::npos; dot = rest.find('.')) {
        at = &(*at)[rest.substr(0, dot)];
        rest = rest.substr(dot + 1);
      }
      (*at)[rest] = value;
      json section = Defaults();
      section.merge_patch(patch);
      if (path == "cleanup.min_depth_m") section["cleanup"]["max_depth_m"] = 100;
      if (path == "cleanup.max_depth_m") section["cleanup"]["min_depth_m"] = 0;
      auto o = ParseObjectPosesOptions(section);
      EXPECT_TRUE(o.ok()) << o.status().message();
      ++checked;
    }
  };
  walk(schema, "");
  EXPECT_GE(checked, 30);
}

}  // namespace
}  // namespace giftprep::object_poses

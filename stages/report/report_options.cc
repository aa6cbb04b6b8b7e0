#include "stages/report/report_options.h"

#include <string>

#include "pipeline/format.h"

namespace giftprep::report {
namespace {

using nlohmann::json;

json Number(double dflt, double lo, double hi, const std::string& description) {
  return {{"type", "number"},
          {"minimum", lo},
          {"maximum", hi},
          {"default", dflt},
          {"description", description}};
}
json Positive(double dflt, const std::string& description) {
  return {
      {"type", "number"}, {"exclusiveMinimum", 0}, {"default", dflt}, {"description", description}};
}
json Count(int64_t dflt, int64_t hi, const std::string& description) {
  return {{"type", "integer"},
          {"minimum", 0},
          {"maximum", hi},
          {"default", dflt},
          {"description", description}};
}
json Section(const std::string& description, json properties) {
  return {{"type", "object"},
          {"additionalProperties", false},
          {"description", description},
          {"properties", std::move(properties)}};
}

std::string Num(double v) { return FormatNumber(v); }

}  // namespace

json ReportOptionsSchema() {
  return Section(
      "Validation report thresholds (schemas/report). Changing one reruns only the report "
      "(features.saturation_level also the per-episode measurements).",
      {{"goal_masks",
        Section("goal_mask_empty (error)",
                {{"max_empty_fraction",
                  Number(0.5, 0, 1,
                         "A view whose goal mask is empty on more than this fraction of the "
                         "frames.")},
                 {"views",
                  {{"type", "array"},
                   {"items", {{"type", "string"}}},
                   {"default", json::array()},
                   {"description", "Views the check applies to (default: every view)."}}}})},
       {"anchor", Section("anchor_late (warning)",
                          {{"max_frame_fraction",
                            Number(0.8, 0, 1,
                                   "The anchor frame (first contact) later than this fraction "
                                   "of the episode.")}})},
       {"rotation", Section("rot6d_decode (error)",
                            {{"max_decode_error",
                              Positive(1e-4,
                                       "Max |r6 - encode(GramSchmidt(r6))| over every valid "
                                       "slot's two 6-D rotations.")}})},
       {"grasp",
        Section("grasp_distance (warning): |p(e(k)|k)| of the anchor slot at the anchor frame",
                {{"min_distance_m", Number(0.0, 0, 10, "Plausible range, lower end (m).")},
                 {"max_distance_m", Positive(0.1, "Plausible range, upper end (m).")}})},
       {"closure", Section("closure_consistency (warning)",
                           {{"max_mismatch_fraction",
                             Number(0.1, 0, 1,
                                    "Fraction of frames whose token f disagrees with the "
                                    "recorded gripper command (else the finger closure).")}})},
       {"poses",
        Section(
            "pose_jumps and pose_quality (warnings)",
            {{"max_translation_step_m",
              Positive(0.1, "Largest plausible translation per source step (m; 2 m/s at 20 Hz).")},
             {"max_rotation_step_rad",
              Positive(
                  2.0,
                  "Largest plausible rotation per source step (rad; a symmetric flip is pi).")},
             {"min_inlier_ratio",
              Number(0.5, 0, 1, "object_poses: lowest acceptable per-frame inlier ratio.")},
             {"max_rmse_m", Positive(0.01, "object_poses: highest acceptable RMSE (m).")}})},
       {"features",
        Section("features_finite (error) and features_fp16_saturation (warning)",
                {{"saturation_level",
                  {{"type", "number"},
                   {"exclusiveMinimum", 0},
                   {"maximum", 1},
                   {"default", 0.99},
                   {"description", "|v| >= saturation_level * 65504 counts as saturated (fp16)."}}},
                 {"max_saturated_fraction",
                  Number(0.0, 0, 1, "Tolerated fraction of saturated values per episode.")}})},
       {"html",
        Section(
            "report.html",
            {{"max_failing_thumbnails",
              Count(60, 100000, "Thumbnails of failing episodes (the first ones by id).")},
             {"sample_thumbnails",
              Count(12, 100000, "Thumbnails of passing episodes, evenly spaced by id.")},
             {"thumbnail_frame",
              {{"type", "string"},
               {"enum", {"anchor", "first"}},
               {"default", "anchor"},
               {"description", "Frame shown: the anchor frame (else the first) or the first."}}},
             {"max_table_rows",
              {{"type", "integer"},
               {"minimum", 1},
               {"maximum", 1000000},
               {"default", 500},
               {"description", "Rows of the failing-episode table (report.json has all)."}}}})},
       {"verify_digests",
        {{"type", "boolean"},
         {"default", true},
         {"description",
          "Re-hash every committed per-episode artifact against the digest recorded when it was "
          "built (the cache files and index are always re-hashed)."}}}});
}

StatusOr<ReportOptions> ParseReportOptions(const json& s) {
  ReportOptions o;
  if (!s.is_object()) return InvalidInput("report: expected a mapping");
  try {
    o.max_empty_fraction = s.at("goal_masks").at("max_empty_fraction").get<double>();
    o.mask_views = s.at("goal_masks").at("views").get<std::vector<std::string>>();
    o.max_anchor_frame_fraction = s.at("anchor").at("max_frame_fraction").get<double>();
    o.max_decode_error = s.at("rotation").at("max_decode_error").get<double>();
    o.min_grasp_distance = s.at("grasp").at("min_distance_m").get<double>();
    o.max_grasp_distance = s.at("grasp").at("max_distance_m").get<double>();
    o.max_closure_mismatch_fraction = s.at("closure").at("max_mismatch_fraction").get<double>();
    o.max_translation_step = s.at("poses").at("max_translation_step_m").get<double>();
    o.max_rotation_step = s.at("poses").at("max_rotation_step_rad").get<double>();
    o.min_inlier_ratio = s.at("poses").at("min_inlier_ratio").get<double>();
    o.max_rmse = s.at("poses").at("max_rmse_m").get<double>();
    o.saturation_level = s.at("features").at("saturation_level").get<double>();
    o.max_saturated_fraction = s.at("features").at("max_saturated_fraction").get<double>();
    o.max_failing_thumbnails = s.at("html").at("max_failing_thumbnails").get<int64_t>();
    o.sample_thumbnails = s.at("html").at("sample_thumbnails").get<int64_t>();
    o.thumbnail_frame = s.at("html").at("thumbnail_frame").get<std::string>();
    o.max_table_rows = s.at("html").at("max_table_rows").get<int64_t>();
    o.verify_artifact_digests = s.at("verify_digests").get<bool>();
  } catch (const json::exception& e) {
    // The schema fills every key, so this is a config that bypassed it.
    return InvalidInput(std::string("report: incomplete section (") + e.what() + ")");
  }
  if (o.min_grasp_distance >= o.max_grasp_distance) {
    return InvalidInput("report.grasp.min_distance_m: " + Num(o.min_grasp_distance) +
                        " is not below report.grasp.max_distance_m " + Num(o.max_grasp_distance) +
                        " (the plausible range would be empty)");
  }
  for (size_t i = 0; i < o.mask_views.size(); ++i) {
    if (o.mask_views[i].empty())
      return InvalidInput("report.goal_masks.views[" + std::to_string(i) + "]: empty view name");
  }
  return o;
}

json ThresholdsJson(const ReportOptions& o) {
  return {{"goal_masks", {{"max_empty_fraction", o.max_empty_fraction}, {"views", o.mask_views}}},
          {"anchor", {{"max_frame_fraction", o.max_anchor_frame_fraction}}},
          {"rotation", {{"max_decode_error", o.max_decode_error}}},
          {"grasp",
           {{"min_distance_m", o.min_grasp_distance}, {"max_distance_m", o.max_grasp_distance}}},
          {"closure", {{"max_mismatch_fraction", o.max_closure_mismatch_fraction}}},
          {"poses",
           {{"max_translation_step_m", o.max_translation_step},
            {"max_rotation_step_rad", o.max_rotation_step},
            {"min_inlier_ratio", o.min_inlier_ratio},
            {"max_rmse_m", o.max_rmse}}},
          {"features",
           {{"saturation_level", o.saturation_level},
            {"max_saturated_fraction", o.max_saturated_fraction}}},
          {"html",
           {{"max_failing_thumbnails", o.max_failing_thumbnails},
            {"sample_thumbnails", o.sample_thumbnails},
            {"thumbnail_frame", o.thumbnail_frame},
            {"max_table_rows", o.max_table_rows}}},
          {"verify_digests", o.verify_artifact_digests}};
}

}  // namespace giftprep::report

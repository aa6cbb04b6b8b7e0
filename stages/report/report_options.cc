#include "stages/report/report_options.h"

#include <string>

#include "pipeline/options.h"

namespace giftprep::report {
namespace {

using nlohmann::json;
using options::FieldTable;
using O = ReportOptions;

void AddEpisodeChecks(FieldTable<O>& t) {
  t.Group("goal_masks", "goal_mask_empty (error)");
  t.Field("goal_masks.max_empty_fraction", &O::max_empty_fraction,
          {.doc = "A view whose goal mask is empty on more than this fraction of the frames.",
           .min = 0,
           .max = 1});
  t.Field("goal_masks.views", &O::mask_views,
          {.doc = "Views the check applies to (default: every view)."});
  t.Group("anchor", "anchor_late (warning)");
  t.Field("anchor.max_frame_fraction", &O::max_anchor_frame_fraction,
          {.doc = "The anchor frame (first contact) later than this fraction of the episode.",
           .min = 0,
           .max = 1});
  t.Group("rotation", "rot6d_decode (error)");
  t.Field("rotation.max_decode_error", &O::max_decode_error,
          {.doc = "Max |r6 - encode(GramSchmidt(r6))| over every valid slot's two 6-D rotations.",
           .above = 0});
  t.Group("grasp", "grasp_distance (warning): |p(e(k)|k)| of the anchor slot at the anchor frame");
  t.Field("grasp.min_distance_m", &O::min_grasp_distance,
          {.doc = "Plausible range, lower end (m).", .min = 0, .max = 10});
  t.Field("grasp.max_distance_m", &O::max_grasp_distance,
          {.doc = "Plausible range, upper end (m).", .above = 0});
  t.Group("closure", "closure_consistency (warning)");
  t.Field("closure.max_mismatch_fraction", &O::max_closure_mismatch_fraction,
          {.doc = "Fraction of frames whose token f disagrees with the recorded gripper command "
                  "(else the finger closure).",
           .min = 0,
           .max = 1});
}

void AddPoseAndFeatureChecks(FieldTable<O>& t) {
  t.Group("poses", "pose_jumps and pose_quality (warnings)");
  t.Field(
      "poses.max_translation_step_m", &O::max_translation_step,
      {.doc = "Largest plausible translation per source step (m; 2 m/s at 20 Hz).", .above = 0});
  t.Field("poses.max_rotation_step_rad", &O::max_rotation_step,
          {.doc = "Largest plausible rotation per source step (rad; a symmetric flip is pi).",
           .above = 0});
  t.Field("poses.min_inlier_ratio", &O::min_inlier_ratio,
          {.doc = "object_poses: lowest acceptable per-frame inlier ratio.", .min = 0, .max = 1});
  t.Field("poses.max_rmse_m", &O::max_rmse,
          {.doc = "object_poses: highest acceptable RMSE (m).", .above = 0});
  t.Field("poses.max_unconfident_fraction", &O::max_unconfident_fraction,
          {.doc = "object_poses: largest share of an instruction-relevant entity's frames "
                  "without a confident pose (occluded, inconsistent, unmeasured).",
           .min = 0,
           .max = 1});
  t.Group("features", "features_finite (error) and features_fp16_saturation (warning)");
  t.Field(
      "features.saturation_level", &O::saturation_level,
      {.doc = "|v| >= saturation_level * 65504 counts as saturated (fp16).", .max = 1, .above = 0});
  t.Field("features.max_saturated_fraction", &O::max_saturated_fraction,
          {.doc = "Tolerated fraction of saturated values per episode.", .min = 0, .max = 1});
}

void AddHtml(FieldTable<O>& t) {
  t.Group("html", "report.html");
  t.Field(
      "html.max_failing_thumbnails", &O::max_failing_thumbnails,
      {.doc = "Thumbnails of failing episodes (the first ones by id).", .min = 0, .max = 100000});
  t.Field("html.sample_thumbnails", &O::sample_thumbnails,
          {.doc = "Thumbnails of passing episodes, evenly spaced by id.", .min = 0, .max = 100000});
  t.Field("html.thumbnail_frame", &O::thumbnail_frame,
          {.doc = "Frame shown: the anchor frame (else the first) or the first.",
           .one_of = {"anchor", "first"}});
  t.Field("html.max_table_rows", &O::max_table_rows,
          {.doc = "Rows of the failing-episode table (report.json has all).",
           .min = 1,
           .max = 1000000});
}

FieldTable<O> MakeTable() {
  FieldTable<O> t("report",
                  "Validation report thresholds (schemas/report). Changing one reruns only the "
                  "report (features.saturation_level also the per-episode measurements).");
  AddEpisodeChecks(t);
  AddPoseAndFeatureChecks(t);
  AddHtml(t);
  t.Field("verify_digests", &O::verify_artifact_digests,
          {.doc = "Re-hash every committed per-episode artifact against the digest recorded when "
                  "it was built (the cache files and index are always re-hashed)."});
  return t;
}

const FieldTable<O>& Table() {
  static const FieldTable<O> kTable = MakeTable();
  return kTable;
}

}  // namespace

Status ReportOptions::Validate() const {
  // An empty plausible range would flag every episode.
  GP_RETURN_IF_ERROR(options::CheckBelow("report.grasp.min_distance_m", min_grasp_distance,
                                         "report.grasp.max_distance_m", max_grasp_distance));
  for (size_t i = 0; i < mask_views.size(); ++i) {
    if (mask_views[i].empty())
      return InvalidInput("report.goal_masks.views[" + std::to_string(i) + "]: empty view name");
  }
  return Status::Ok();
}

json ReportOptionsSchema() { return Table().Schema(); }

StatusOr<ReportOptions> ParseReportOptions(const json& section) {
  GP_ASSIGN_OR_RETURN(ReportOptions o, Table().Parse(section));
  GP_RETURN_IF_ERROR(o.Validate());
  return o;
}

json ThresholdsJson(const ReportOptions& o) { return Table().ToJson(o); }

}  // namespace giftprep::report

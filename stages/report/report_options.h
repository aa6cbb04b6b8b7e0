// The `report:` section of giftprep.yaml: the thresholds of the validation report's checks
// (schemas/report). Each field is declared once in report_options.cc (pipeline/options.h):
// schema, defaults and parse come from there; Validate() adds the rules that relate two fields.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::report {

struct ReportOptions {
  // goal_mask_empty: a view whose goal mask is empty on more than this fraction of the frames.
  double max_empty_fraction = 0.5;
  std::vector<std::string> mask_views;  // views the check applies to; empty = all
  // anchor_late: the anchor frame (first contact) later than this fraction of the episode.
  double max_anchor_frame_fraction = 0.8;
  // rot6d_decode: max |r6 - encode(GramSchmidt(r6))| over every valid slot's two rotations.
  double max_decode_error = 1e-4;
  // grasp_distance: |p(e(k)|k)| of the anchor slot at the anchor frame, in metres.
  double min_grasp_distance = 0.0;
  double max_grasp_distance = 0.1;
  // closure_consistency: fraction of frames whose token f disagrees with the gripper state.
  double max_closure_mismatch_fraction = 0.1;
  // pose_jumps: per source step (kept frames may skip rows after the no-op filter). At 20 Hz,
  // 2 m/s and 40 rad/s: beyond a dropped object's fall and tumble, within a teleport, a state
  // reset or a symmetric flip (pi).
  double max_translation_step = 0.1;
  double max_rotation_step = 2.0;
  // pose_quality (object_poses): per frame.
  double min_inlier_ratio = 0.5;
  double max_rmse = 0.01;
  // ... and per instruction-relevant entity: the share of frames without a confident pose
  // (object_poses flags them; their poses are filled from the neighbouring measurements).
  double max_unconfident_fraction = 0.5;
  // features: |v| >= saturation_level * 65504 counts as saturated; more than
  // max_saturated_fraction of the values saturated is a finding.
  double saturation_level = 0.99;
  double max_saturated_fraction = 0.0;
  // report.html: thumbnails of failing episodes (at most this many) plus a sample of the others.
  int64_t max_failing_thumbnails = 60;
  int64_t sample_thumbnails = 12;
  std::string thumbnail_frame = "anchor";  // or "first"
  int64_t max_table_rows = 500;
  // Re-hash every committed per-episode artifact (cache files are always re-hashed).
  bool verify_artifact_digests = true;

  // min_grasp_distance below max_grasp_distance; no empty view name.
  [[nodiscard]] Status Validate() const;
};

// JSON Schema of the `report:` section (defaults filled in by the engine).
nlohmann::json ReportOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them, then Validate().
// InvalidInput names the field ("report.grasp.min_distance_m: 0.2 must be <
// report.grasp.max_distance_m (0.1)").
[[nodiscard]] StatusOr<ReportOptions> ParseReportOptions(const nlohmann::json& section);

// The thresholds as recorded in report.json (the resolved section itself).
nlohmann::json ThresholdsJson(const ReportOptions& o);

}  // namespace giftprep::report

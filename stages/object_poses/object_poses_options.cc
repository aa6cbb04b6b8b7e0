#include "stages/object_poses/object_poses_options.h"

#include <Eigen/Core>

#include "pipeline/options.h"

namespace giftprep::options {

// A direction in the world: [x, y, z].
template <>
struct Codec<Eigen::Vector3d> {
  static nlohmann::json Schema(const FieldSpec&) {
    return {{"type", "array"}, {"items", {{"type", "number"}}}, {"minItems", 3}, {"maxItems", 3}};
  }
  static nlohmann::json ToJson(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec&,
                                   const std::string& field, Eigen::Vector3d& out) {
    if (!j.is_array() || j.size() != 3 || !j[0].is_number() || !j[1].is_number() ||
        !j[2].is_number()) {
      return InvalidInput(field + ": expected [x, y, z] (or [0, 0, 0]: off), got " + j.dump());
    }
    out = Eigen::Vector3d(j[0].get<double>(), j[1].get<double>(), j[2].get<double>());
    return Status::Ok();
  }
};

}  // namespace giftprep::options

namespace giftprep::object_poses {
namespace {

using nlohmann::json;
using options::FieldTable;
using Mode = ObjectPosesOptions::Mode;

// Bounds: within the estimator's own (EstimatorOptions::Validate), so that every value the
// schema accepts runs. min_visible_points >= 6: a point-to-plane ICP step solves for 6 degrees
// of freedom, and registration stops with fewer than 6 matched points.
void AddCleanup(FieldTable<ObjectPosesOptions>& t) {
  t.Field("cleanup.mask_erosion_px",
          [](auto& o) -> auto& { return o.estimator.cleanup.mask_erosion_px; },
          {.min = 0, .max = 20});
  t.Field("cleanup.flying_pixel_threshold_m",
          [](auto& o) -> auto& { return o.estimator.cleanup.flying_pixel_threshold_m; },
          {.min = 0, .max = 1});
  t.Field("cleanup.min_depth_m", [](auto& o) -> auto& { return o.estimator.cleanup.min_depth_m; },
          {.min = 0, .max = 100});
  t.Field("cleanup.max_depth_m", [](auto& o) -> auto& { return o.estimator.cleanup.max_depth_m; },
          {.max = 100, .above = 0});
  t.Field("cleanup.voxel_size_m", [](auto& o) -> auto& { return o.estimator.cleanup.voxel_size_m; },
          {.min = 0, .max = 0.1});
  t.Field("cleanup.max_points", [](auto& o) -> auto& { return o.estimator.cleanup.max_points; },
          {.min = 10, .max = 1000000});
}

void AddIcp(FieldTable<ObjectPosesOptions>& t) {
  t.Field("icp.max_iterations", [](auto& o) -> auto& { return o.estimator.icp.max_iterations; },
          {.min = 1, .max = 1000});
  const auto named = [](RobustLoss l) { return std::pair{std::string(RobustLossName(l)), l}; };
  t.Choice("icp.loss", [](auto& o) -> auto& { return o.estimator.icp.loss; },
           {named(RobustLoss::kNone), named(RobustLoss::kHuber), named(RobustLoss::kCauchy),
            named(RobustLoss::kTukey)});
  t.Field("icp.loss_scale_m", [](auto& o) -> auto& { return o.estimator.icp.loss_scale_m; },
          {.min = 1e-6, .max = 1});
  t.Field("icp.max_correspondence_m",
          [](auto& o) -> auto& { return o.estimator.icp.max_correspondence_m; },
          {.min = 1e-6, .max = 1});
  t.Field("icp.inlier_threshold_m",
          [](auto& o) -> auto& { return o.estimator.icp.inlier_threshold_m; },
          {.min = 1e-6, .max = 1});
  t.Field("icp.min_inlier_ratio", [](auto& o) -> auto& { return o.estimator.icp.min_inlier_ratio; },
          {.min = 0, .max = 1});
  t.Field("icp.silhouette_weight",
          [](auto& o) -> auto& { return o.estimator.icp.silhouette_weight; },
          {.min = 0, .max = 1000});
  t.Field("icp.free_space_margin_m",
          [](auto& o) -> auto& { return o.estimator.icp.free_space_margin_m; },
          {.min = 0, .max = 1});
}

void AddTracking(FieldTable<ObjectPosesOptions>& t) {
  t.Field("hypotheses", [](auto& o) -> auto& { return o.estimator.init.hypotheses; },
          {.min = 1, .max = 1000});
  t.Field("init.up_world", [](auto& o) -> auto& { return o.estimator.init.up_world; },
          {.doc = "Among first-frame poses the mesh cannot tell apart, the one whose object +z is "
                  "nearest this world direction wins ([0, 0, 0]: off)."});
  t.Field("init.tie_tolerance", [](auto& o) -> auto& { return o.estimator.init.tie_tolerance; },
          {.min = 0, .max = 1});
  t.Field(
      "smoothing", [](auto& o) -> auto& { return o.estimator.smoothing.enabled; });
  t.Field("grasp.closure_threshold",
          [](auto& o) -> auto& { return o.estimator.grasp.closure_threshold; },
          {.min = 0, .max = 1});
  t.Field("grasp.max_ee_distance_m",
          [](auto& o) -> auto& { return o.estimator.grasp.max_ee_distance_m; },
          {.min = 0, .max = 10});
  t.Field("quality.min_visible_fraction",
          [](auto& o) -> auto& { return o.estimator.quality.min_visible_fraction; },
          {.doc = "A fit counts as a measurement only when at least this fraction of the model's "
                  "projected area lies on the object's mask (else: occluded).",
           .min = 0,
           .max = 1});
  t.Field("quality.max_free_space_fraction",
          [](auto& o) -> auto& { return o.estimator.quality.max_free_space_fraction; },
          {.doc = "A fit counts as a measurement only when at most this fraction of the model's "
                  "projected area is seen through: measured depth behind the model, off the mask "
                  "(else: inconsistent).",
           .min = 0,
           .max = 1});
  t.Field("quality.max_innovation_m",
          [](auto& o) -> auto& { return o.estimator.quality.max_innovation_m; },
          {.doc = "Motion away from the prediction (metres at the object's radius) beyond which "
                  "a fit needs quality.jump_min_visible_fraction of the model visible.",
           .max = 10,
           .above = 0});
  t.Field("quality.jump_min_visible_fraction",
          [](auto& o) -> auto& { return o.estimator.quality.jump_min_visible_fraction; },
          {.min = 0, .max = 1});
  t.Field("quality.max_rotation_sigma_rad",
          [](auto& o) -> auto& { return o.estimator.quality.max_rotation_sigma_rad; },
          {.doc = "A measured frame whose fit leaves its rotation more uncertain than this (one "
                  "standard deviation, rad) is flagged uncertain instead of ok.",
           .max = 10,
           .above = 0});
  t.Field("quality.max_grasp_deviation_rad",
          [](auto& o) -> auto& { return o.estimator.quality.max_grasp_deviation_rad; },
          {.doc = "While a gripper holds the object, a fit whose ee_from_object turns away from "
                  "what most of the held stretch's fits agree on by more than this (rad; and than "
                  "three of its rotation sigmas) is flagged inconsistent.",
           .max = 10,
           .above = 0});
  t.Field("quality.max_grasp_deviation_m",
          [](auto& o) -> auto& { return o.estimator.quality.max_grasp_deviation_m; },
          {.doc = "The same for the object's centre in the gripper's frame (metres).",
           .max = 10,
           .above = 0});
  t.Field("min_visible_points", [](auto& o) -> auto& { return o.estimator.min_visible_points; },
          {.min = 6, .max = 1000000});
}

FieldTable<ObjectPosesOptions> MakeTable() {
  FieldTable<ObjectPosesOptions> t("object_poses");
  t.Choice("mode", &ObjectPosesOptions::mode,
           {{"privileged", Mode::kPrivileged}, {"estimate", Mode::kEstimate}},
           {.doc = "Simulation episodes: keep the privileged poses, or also run the estimator on "
                   "the rendered depth and report its error. Recordings are always estimated."});
  t.Field("camera", &ObjectPosesOptions::camera, {.doc = "Camera to use (default: the first)."});
  AddCleanup(t);
  AddIcp(t);
  AddTracking(t);
  t.Field("warn_interpolated_fraction", &ObjectPosesOptions::warn_interpolated_fraction,
          {.doc = "Warn when a relevant entity lacks a measurement in more than this fraction of "
                  "frames.",
           .min = 0,
           .max = 1});
  return t;
}

const FieldTable<ObjectPosesOptions>& Table() {
  static const FieldTable<ObjectPosesOptions> kTable = MakeTable();
  return kTable;
}

}  // namespace

Status ObjectPosesOptions::Validate() const { return estimator.Validate("object_poses"); }

json ObjectPosesOptionsSchema() { return Table().Schema(); }

StatusOr<ObjectPosesOptions> ParseObjectPosesOptions(const json& section) {
  GP_ASSIGN_OR_RETURN(ObjectPosesOptions o, Table().Parse(section));
  GP_RETURN_IF_ERROR(o.Validate());
  return o;
}

json ObjectPosesOptionsJson(const ObjectPosesOptions& options) { return Table().ToJson(options); }

}  // namespace giftprep::object_poses

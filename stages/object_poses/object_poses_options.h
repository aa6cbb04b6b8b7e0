// The `object_poses:` section of giftprep.yaml: which poses simulation episodes keep, the camera,
// the estimator's options (estimator.h, whose defaults are the section's defaults) and the
// interpolation warning. Each field is declared once in object_poses_options.cc
// (pipeline/options.h): schema, defaults and parse come from there.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/status.h"
#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {

struct ObjectPosesOptions {
  // Simulation episodes keep their privileged poses, or also run the estimator on the rendered
  // depth and report its error. Recordings are always estimated.
  enum class Mode { kPrivileged, kEstimate };
  Mode mode = Mode::kPrivileged;
  std::string camera;  // empty: the episode's first
  // Only the fields the section names are read; the others keep the estimator's defaults.
  EstimatorOptions estimator;
  // Warn when a relevant entity lacks a measurement in more than this fraction of frames.
  double warn_interpolated_fraction = 0.2;

  // The estimator's own checks (ranges and min_depth_m < max_depth_m), the ones it applies at
  // run time.
  [[nodiscard]] Status Validate() const;
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json ObjectPosesOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them, then Validate().
[[nodiscard]] StatusOr<ObjectPosesOptions> ParseObjectPosesOptions(const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json ObjectPosesOptionsJson(const ObjectPosesOptions& options);

}  // namespace giftprep::object_poses

// The `teacher_features:` section of giftprep.yaml: which geometry teacher, the view order, the
// student grid, the resampling, and each teacher's own options. Each field is declared once in
// teacher_features_options.cc (pipeline/options.h): schema, defaults and parse come from there.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/teacher_features/builtin_teacher.h"
#include "stages/teacher_features/external_teacher.h"
#include "stages/teacher_features/precomputed_teacher.h"
#include "stages/teacher_features/resample.h"

namespace giftprep::teacher_features {

struct TeacherFeaturesOptions {
  std::string teacher = "builtin";  // builtin | external | precomputed
  std::vector<std::string> views;   // primary first; empty: the artifact's camera order
  int64_t grid_height = 16;         // student token grid per view
  int64_t grid_width = 16;
  ResampleMode mode = ResampleMode::kBilinearAlignCorners;
  BuiltinTeacherOptions builtin;
  // working_dir is not a config key: the stage sets it to the workspace.
  ExternalTeacherOptions external;
  int external_max_processes = 1;  // teacher processes alive at once
  // workspace_root is not a config key: the stage sets it to the workspace.
  PrecomputedTeacherOptions precomputed;

  // The chosen teacher's own rules: an external teacher needs a command (and timeouts of at most
  // 1e9 s), a precomputed path must contain {episode}.
  [[nodiscard]] Status Validate() const;
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json TeacherFeaturesOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them, then Validate().
[[nodiscard]] StatusOr<TeacherFeaturesOptions> ParseTeacherFeaturesOptions(
    const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json TeacherFeaturesOptionsJson(const TeacherFeaturesOptions& options);

}  // namespace giftprep::teacher_features

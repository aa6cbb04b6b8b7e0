#include "stages/teacher_features/teacher_features_options.h"

#include "pipeline/options.h"

namespace giftprep::teacher_features {
namespace {

using nlohmann::json;
using options::FieldTable;
using Options = TeacherFeaturesOptions;

void AddBuiltin(FieldTable<Options>& t) {
  t.Field("builtin.grid_height", [](auto& o) -> auto& { return o.builtin.grid_height; },
          {.min = 1});
  t.Field("builtin.grid_width", [](auto& o) -> auto& { return o.builtin.grid_width; }, {.min = 1});
  t.Field("builtin.max_depth", [](auto& o) -> auto& { return o.builtin.max_depth; }, {.above = 0});
  t.Field("builtin.min_valid_fraction",
          [](auto& o) -> auto& { return o.builtin.min_valid_fraction; }, {.max = 1, .above = 0});
}

void AddExternal(FieldTable<Options>& t) {
  t.Field("external.command", [](auto& o) -> auto& { return o.external.command; },
          {.doc = "argv of the teacher process (no shell), run in the workspace."});
  t.Field("external.startup_timeout_s",
          [](auto& o) -> auto& { return o.external.startup_timeout_s; },
          {.max = kMaxTimeoutS, .above = 0});
  t.Field("external.frame_timeout_s", [](auto& o) -> auto& { return o.external.frame_timeout_s; },
          {.max = kMaxTimeoutS, .above = 0});
  t.Field("external.max_processes", &Options::external_max_processes,
          {.doc = "Teacher processes alive at once (each may hold a GPU model); episode workers "
                  "beyond it wait.",
           .min = 1});
}

FieldTable<Options> MakeTable() {
  FieldTable<Options> t(
      "teacher_features",
      "Geometry-teacher features per frame, resampled to the student token grid.");
  t.Field("teacher", &Options::teacher,
          {.doc = "builtin: from depth (any machine); external: a process speaking "
                  "schemas/teacher_protocol (e.g. tools/teachers/vggt_teacher.py); precomputed: "
                  "per-episode files.",
           .one_of = {"builtin", "external", "precomputed"}});
  t.Field("views", &Options::views,
          {.doc = "View order given to the teacher, primary first (empty: the episode's camera "
                  "order)."});
  t.Field("grid_height", &Options::grid_height,
          {.doc = "Student token grid rows per view (16: PaliGemma / OpenVLA at 224; 8: Qwen3-VL; "
                  "7: Qwen3-VL at a true 224).",
           .min = 1,
           .max = 1024});
  t.Field("grid_width", &Options::grid_width, {.min = 1, .max = 1024});
  // The config's names (ParseResampleMode's); ResampleModeName writes the long form in metadata.
  t.Choice("resample", &Options::mode,
           {{"bilinear", ResampleMode::kBilinearAlignCorners}, {"area", ResampleMode::kArea}},
           {.doc = "bilinear: align_corners=True; area: adaptive average pooling."});
  AddBuiltin(t);
  AddExternal(t);
  t.Field("precomputed.path", [](auto& o) -> auto& { return o.precomputed.path_template; },
          {.doc = "Per-episode file ({episode} = the episode id), relative to the workspace."});
  return t;
}

const FieldTable<Options>& Table() {
  static const FieldTable<Options> kTable = MakeTable();
  return kTable;
}

}  // namespace

Status TeacherFeaturesOptions::Validate() const {
  if (teacher == "builtin") return builtin.Validate();
  if (teacher == "external") return external.Validate();
  if (teacher == "precomputed") return precomputed.Validate();
  return Status::Ok();
}

json TeacherFeaturesOptionsSchema() { return Table().Schema(); }

StatusOr<TeacherFeaturesOptions> ParseTeacherFeaturesOptions(const json& section) {
  GP_ASSIGN_OR_RETURN(TeacherFeaturesOptions o, Table().Parse(section));
  GP_RETURN_IF_ERROR(o.Validate());
  return o;
}

json TeacherFeaturesOptionsJson(const TeacherFeaturesOptions& options) {
  return Table().ToJson(options);
}

}  // namespace giftprep::teacher_features

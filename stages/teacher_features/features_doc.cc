#include "stages/teacher_features/features_doc.h"

#include <limits>
#include <set>
#include <utility>

#include "pipeline/json_file.h"

namespace giftprep::teacher_features {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Bounds on sizes read from a file, so that shapes computed from them cannot overflow.
constexpr int64_t kMaxGridSide = 1 << 14;
constexpr int64_t kMaxDim = 1 << 16;

void ReadDType(JsonFields& f, FeaturesDoc& d) {
  const auto name = f.Get<std::string>("dtype");
  if (name == "F16") {
    d.dtype = DType::kF16;
  } else if (name == "BF16") {
    d.dtype = DType::kBF16;
  } else if (f.status().ok()) {
    f.Fail("dtype", "'" + name + "' is neither F16 nor BF16");
  }
}

void ReadPerView(JsonFields& f, FeaturesDoc& d) {
  JsonFields per_view = f.Object("per_view");
  for (const std::string& view : d.views) {
    JsonFields v = per_view.Object(view);
    d.per_view[view] = {v.Get<int64_t>("invalid_tokens"), v.Get<double>("invalid_fraction")};
  }
}

std::optional<Fp16Overflow> ReadOverflow(JsonFields& f) {
  if (f.Raw("fp16_overflow").is_null()) return std::nullopt;
  JsonFields o = f.Object("fp16_overflow");
  return Fp16Overflow{o.Get<int64_t>("frame"), o.Get<double>("max_abs")};
}

}  // namespace

json ToJson(const std::optional<Fp16Overflow>& overflow) {
  if (!overflow) return nullptr;
  return {{"frame", overflow->frame}, {"max_abs", overflow->max_abs}};
}

json HeaderJson(const FeaturesDoc& d) {
  return {{"schema", kFeaturesSchema},
          {"schema_version", kFeaturesSchemaVersion},
          {"episode_id", d.episode_id},
          {"teacher_id", d.teacher_id},
          {"teacher", d.teacher},
          {"teacher_grid", {d.teacher_grid_height, d.teacher_grid_width}},
          {"dim", d.dim},
          {"grid", {d.grid_height, d.grid_width}},
          {"views", d.views},
          {"resample", d.resample},
          {"dtype", std::string(DTypeName(d.dtype))},
          {"frames", d.frames},
          {"conventions",
           {{"features", "[T,V,h,w,D] row-major, views in `views` order (primary first)"},
            {"valid", "[T,V,h,w] 1 where every teacher patch with a non-zero weight was valid"},
            {"resample",
             "fp32; bilinear = F.interpolate(align_corners=True), area = "
             "adaptive_avg_pool2d, straight from the teacher grid"}}}};
}

json ToJson(const FeaturesDoc& d) {
  json out = HeaderJson(d);
  json per_view = json::object();
  for (const auto& [view, v] : d.per_view) {
    per_view[view] = {{"invalid_tokens", v.invalid_tokens},
                      {"invalid_fraction", v.invalid_fraction}};
  }
  out["per_view"] = per_view;
  out["max_abs"] = d.max_abs;
  out["fp16_overflow"] = ToJson(d.fp16_overflow);
  return out;
}

StatusOr<FeaturesDoc> ParseFeaturesDoc(const json& j, const std::string& where) {
  GP_RETURN_IF_ERROR(CheckSchema(j, where, kFeaturesSchema, kFeaturesSchemaVersion));
  JsonFields f(j, where);
  FeaturesDoc d;
  d.episode_id = f.Get<std::string>("episode_id");
  d.teacher_id = f.Get<std::string>("teacher_id");
  d.teacher = f.Get<std::string>("teacher");
  const auto teacher_grid = f.GridSize("teacher_grid", kMaxGridSide);
  d.teacher_grid_height = teacher_grid[0];
  d.teacher_grid_width = teacher_grid[1];
  d.dim = f.IntInRange("dim", 1, kMaxDim);
  const auto grid = f.GridSize("grid", kMaxGridSide);
  d.grid_height = grid[0];
  d.grid_width = grid[1];
  d.views = f.Get<std::vector<std::string>>("views");
  if (std::set<std::string>(d.views.begin(), d.views.end()).size() != d.views.size()) {
    f.Fail("views", "names a view twice");
  }
  d.resample = f.Get<std::string>("resample");
  ReadDType(f, d);
  d.frames = f.Get<int64_t>("frames");
  if (d.frames < 0) f.Fail("frames", "must be >= 0");
  if (f.status().ok()) ReadPerView(f, d);
  // null: not finite (JSON has no infinity).
  d.max_abs = f.Optional<double>("max_abs").value_or(std::numeric_limits<double>::infinity());
  d.fp16_overflow = ReadOverflow(f);
  GP_RETURN_IF_ERROR(f.status());
  return d;
}

StatusOr<FeaturesDoc> ReadFeaturesDoc(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(const json j, ReadJsonFile(path));
  return ParseFeaturesDoc(j, path.string());
}

}  // namespace giftprep::teacher_features

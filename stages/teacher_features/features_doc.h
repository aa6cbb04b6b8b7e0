// features.json (schemas/teacher_features): what the teacher_features stage wrote for one
// episode, and the tensors of features.safetensors. The stage fills a FeaturesDoc and writes it
// with ToJson; the cache and the report read it with ParseFeaturesDoc, which checks every field
// and names the file and the key of the first bad one.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "pipeline/tensor_file.h"

namespace giftprep::teacher_features {

inline constexpr char kFeaturesSchema[] = "giftprep.teacher_features";
inline constexpr int kFeaturesSchemaVersion = 1;
inline constexpr char kFeaturesDocFile[] = "features.json";
inline constexpr char kFeaturesTensorFile[] = "features.safetensors";
// Tensors of features.safetensors: features [T,V,h,w,D] (F16 or BF16), valid [T,V,h,w] u8 and
// frame_index [T] i64.
inline constexpr char kFeaturesTensor[] = "features";
inline constexpr char kValidTensor[] = "valid";
inline constexpr char kFrameIndexTensor[] = "frame_index";

struct FeaturesView {
  int64_t invalid_tokens = 0;
  double invalid_fraction = 0;  // of the view's T * h * w tokens
};

// The first frame whose features exceed the F16 range, when the episode was stored as BF16.
struct Fp16Overflow {
  int64_t frame = 0;
  double max_abs = 0;  // over every stored value; null in the file when not finite
};

struct FeaturesDoc {
  std::string episode_id;
  std::string teacher_id;
  std::string teacher;  // builtin / external / precomputed
  int64_t teacher_grid_height = 0;
  int64_t teacher_grid_width = 0;
  int64_t dim = 0;          // D
  int64_t grid_height = 0;  // the student grid h x w
  int64_t grid_width = 0;
  std::vector<std::string> views;  // primary first
  std::string resample;            // bilinear / area
  DType dtype = DType::kF16;       // F16 or BF16
  int64_t frames = 0;
  // Known once every frame is written; not part of the tensor file's metadata.
  std::map<std::string, FeaturesView> per_view;
  double max_abs = 0;  // over every stored value; null in the file when not finite
  std::optional<Fp16Overflow> fp16_overflow;
};

// The fields known before the features are computed: the tensor file's metadata.
nlohmann::json HeaderJson(const FeaturesDoc& doc);
nlohmann::json ToJson(const FeaturesDoc& doc);
nlohmann::json ToJson(const std::optional<Fp16Overflow>& overflow);  // null when unset
// `where` names the document in errors (its path).
[[nodiscard]] StatusOr<FeaturesDoc> ParseFeaturesDoc(const nlohmann::json& j,
                                                     const std::string& where);
[[nodiscard]] StatusOr<FeaturesDoc> ReadFeaturesDoc(const std::filesystem::path& path);

}  // namespace giftprep::teacher_features

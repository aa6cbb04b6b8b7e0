#include "stages/teacher_features/precomputed_teacher.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>

#include "pipeline/half.h"
#include "pipeline/tensor_file.h"

namespace giftprep::teacher_features {
namespace {

using nlohmann::json;

class PrecomputedTeacher : public Teacher {
 public:
  explicit PrecomputedTeacher(PrecomputedTeacherOptions o) : options_(std::move(o)) {}
  const TeacherDescription& Description() const override { return description_; }
  Status BeginEpisode(const std::string& episode_id, int64_t frames,
                      const std::vector<TeacherView>& views) override;
  Status Infer(const TeacherFrame& frame, TeacherOutput& out) override;

 private:
  PrecomputedTeacherOptions options_;
  TeacherDescription description_;
  std::optional<SafetensorsFile> file_;
  std::string path_;
  DType dtype_ = DType::kF32;
  std::span<const std::byte> features_;
  std::span<const std::byte> valid_;
  std::map<int64_t, int64_t> row_of_source_frame_;
  int64_t views_ = 0;
};

Status PrecomputedTeacher::BeginEpisode(const std::string& episode_id, int64_t,
                                        const std::vector<TeacherView>& views) {
  path_ = options_.PathFor(episode_id).string();
  GP_ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path_));
  auto it = file.entries().find("features");
  if (it == file.entries().end()) return InvalidInput(path_ + ": tensor 'features' not found");
  const SafetensorsFile::Entry& entry = it->second;
  dtype_ = entry.dtype;
  if (dtype_ != DType::kF32 && dtype_ != DType::kF16 && dtype_ != DType::kBF16) {
    return InvalidInput(path_ + ": features dtype " + std::string(DTypeName(dtype_)) +
                        " is not F32, F16 or BF16");
  }
  if (entry.shape.size() != 5) {
    return InvalidInput(path_ + ": features shape " + ShapeString(entry.shape) +
                        " is not [N, V, Hg, Wg, D]");
  }
  static constexpr const char* kAxes[] = {"N", "V", "Hg", "Wg", "D"};
  for (size_t k = 1; k < 5; ++k) {
    if (entry.shape[k] < 1) {
      return InvalidInput(path_ + ": features shape " + ShapeString(entry.shape) + ": " + kAxes[k] +
                          " is 0; views, grid height, grid width and dim must be >= 1");
    }
  }
  const int64_t n = entry.shape[0];
  views_ = entry.shape[1];
  if (views_ != static_cast<int64_t>(views.size())) {
    return InvalidInput(path_ + ": features has " + std::to_string(views_) +
                        " views, teacher_features.views has " + std::to_string(views.size()));
  }
  if (auto v = file.metadata().find("views"); v != file.metadata().end()) {
    const json names = json::parse(v->second, nullptr, false);
    std::vector<std::string> want;
    for (const TeacherView& view : views) want.push_back(view.name);
    const bool strings =
        names.is_array() &&
        std::all_of(names.begin(), names.end(), [](const json& n) { return n.is_string(); });
    if (!strings || names.get<std::vector<std::string>>() != want) {
      return InvalidInput(path_ + ": metadata views " + v->second +
                          " differ from the configured order " + json(want).dump());
    }
  }
  GP_ASSIGN_OR_RETURN(features_, file.Bytes("features", dtype_));
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> frame_index, file.Read<int64_t>("frame_index", {n}));
  valid_ = {};
  if (file.Has("valid")) {
    GP_ASSIGN_OR_RETURN(
        valid_, file.Bytes("valid", DType::kU8, {n, views_, entry.shape[2], entry.shape[3]}));
  }
  row_of_source_frame_.clear();
  for (int64_t row = 0; row < n; ++row) row_of_source_frame_[frame_index[row]] = row;
  description_.grid_height = entry.shape[2];
  description_.grid_width = entry.shape[3];
  description_.dim = entry.shape[4];
  auto id = file.metadata().find("teacher_id");
  description_.teacher_id =
      "precomputed:" + (id == file.metadata().end() ? std::string("unnamed") : id->second);
  file_.emplace(std::move(file));
  return Status::Ok();
}

Status PrecomputedTeacher::Infer(const TeacherFrame& frame, TeacherOutput& out) {
  auto it = row_of_source_frame_.find(frame.source_frame);
  if (it == row_of_source_frame_.end()) {
    return InvalidInput(path_ + ": frame_index has no source frame " +
                        std::to_string(frame.source_frame) + " (episode " + frame.episode_id +
                        " frame " + std::to_string(frame.frame) + ")");
  }
  const size_t per_frame = static_cast<size_t>(views_ * description_.grid_height *
                                               description_.grid_width * description_.dim);
  const size_t cells =
      static_cast<size_t>(views_ * description_.grid_height * description_.grid_width);
  const auto row = static_cast<size_t>(it->second);
  out.features.resize(per_frame);
  const std::byte* src = features_.data() + row * per_frame * DTypeSize(dtype_);
  if (dtype_ == DType::kF32) {
    std::memcpy(out.features.data(), src, per_frame * sizeof(float));
  } else {
    std::vector<uint16_t> bits(per_frame);
    std::memcpy(bits.data(), src, per_frame * sizeof(uint16_t));
    if (dtype_ == DType::kF16) {
      HalvesToFloats(bits.data(), out.features.data(), per_frame);
    } else {
      for (size_t i = 0; i < per_frame; ++i) out.features[i] = Bfloat16ToFloat(bits[i]);
    }
  }
  if (valid_.empty()) {
    out.valid.assign(cells, 1);
  } else {
    const auto* v = reinterpret_cast<const uint8_t*>(valid_.data()) + row * cells;
    out.valid.assign(v, v + cells);
  }
  return Status::Ok();
}

}  // namespace

Status PrecomputedTeacherOptions::Validate() const {
  if (path_template.find("{episode}") == std::string::npos) {
    return InvalidInput("teacher_features.precomputed.path: '" + path_template +
                        "' must contain {episode}");
  }
  return Status::Ok();
}

std::filesystem::path PrecomputedTeacherOptions::PathFor(const std::string& episode_id) const {
  std::string p = path_template;
  const std::string key = "{episode}";
  for (size_t pos = p.find(key); pos != std::string::npos;
       pos = p.find(key, pos + episode_id.size()))
    p.replace(pos, key.size(), episode_id);
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : workspace_root / path;
}

std::unique_ptr<Teacher> MakePrecomputedTeacher(const PrecomputedTeacherOptions& options) {
  return std::make_unique<PrecomputedTeacher>(options);
}

}  // namespace giftprep::teacher_features

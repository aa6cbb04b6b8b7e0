// teacher_features stage: per episode, every kept frame's views go through the
// configured geometry teacher together (primary view first); the patch features are resampled to
// the student grid in fp32 and stored fp16 (bf16 when a value exceeds fp16's range, flagged),
// with per-token validity. Output: teacher_features/<episode>/features.safetensors + features.json
// (schemas/teacher_features).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "pipeline/stage.h"

namespace giftprep::teacher_features {

inline constexpr int kTeacherFeaturesCodeVersion = 1;

std::unique_ptr<Stage> MakeTeacherFeaturesStage();

}  // namespace giftprep::teacher_features

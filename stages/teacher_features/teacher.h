// What a geometry teacher is to the teacher_features stage: given all views of one
// time step, in the configured order (primary view first), it returns patch features
// [V, Hg, Wg, D] in fp32 and a per-patch validity mask. Three implementations: the external
// process (external_teacher.h), precomputed per-episode files, and the built-in depth teacher.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::teacher_features {

// One view of one time step. Pointers stay valid for the duration of the call only.
struct TeacherView {
  std::string name;
  int64_t height = 0;
  int64_t width = 0;
  const uint8_t* rgb = nullptr;  // [H, W, 3], upright
  const float* depth = nullptr;  // [H, W] z-depth in metres, or null when the artifact has none
  std::array<double, 9> intrinsics{};       // K, row-major
  std::array<double, 12> cam_from_world{};  // [R | t], row-major, OpenCV camera axes
};

struct TeacherFrame {
  std::string episode_id;
  int64_t frame = 0;         // index into the episode's kept frames
  int64_t source_frame = 0;  // the source row (frame_index[frame])
  std::vector<TeacherView> views;
};

// What a teacher announces before the first frame.
struct TeacherDescription {
  std::string teacher_id;  // recorded in every output's metadata
  int64_t grid_height = 0;
  int64_t grid_width = 0;
  int64_t dim = 0;
  bool needs_depth = false;
};

// Filled by Infer: features [V, Hg, Wg, D] row-major fp32; valid [V, Hg, Wg] (1 = usable).
struct TeacherOutput {
  std::vector<float> features;
  std::vector<uint8_t> valid;
};

class Teacher {
 public:
  virtual ~Teacher() = default;
  virtual const TeacherDescription& Description() const = 0;
  // Called once per episode before its frames (the external teacher forwards it).
  [[nodiscard]] virtual Status BeginEpisode(const std::string& episode_id, int64_t frames,
                                            const std::vector<TeacherView>& views) = 0;
  // Errors name the episode and the frame. The output's shape is checked by the caller too.
  [[nodiscard]] virtual Status Infer(const TeacherFrame& frame, TeacherOutput& out) = 0;
};

}  // namespace giftprep::teacher_features

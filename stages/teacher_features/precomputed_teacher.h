// Precomputed teacher: features a user computed elsewhere, one safetensors file per episode.
// The file (path from a template, `{episode}` = the episode id) holds
//   features     F32 | F16 | BF16 [N, V, Hg, Wg, D]
//   frame_index  I64 [N]            source rows the N feature frames belong to
//   valid        U8  [N, V, Hg, Wg] optional; all patches valid when absent
// and, in `__metadata__`, optionally `views` (JSON list of view names, checked against the
// configured order) and `teacher_id`. Every kept frame's source row must be among frame_index,
// so a file computed on all source frames serves any filter setting.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "stages/teacher_features/teacher.h"

namespace giftprep::teacher_features {

struct PrecomputedTeacherOptions {
  std::string path_template = "features/{episode}.safetensors";
  std::filesystem::path workspace_root;  // a relative template is taken relative to it
  [[nodiscard]] Status Validate() const;
  // The file for an episode.
  std::filesystem::path PathFor(const std::string& episode_id) const;
};

// Description() is filled from the file by BeginEpisode.
std::unique_ptr<Teacher> MakePrecomputedTeacher(const PrecomputedTeacherOptions& options);

}  // namespace giftprep::teacher_features

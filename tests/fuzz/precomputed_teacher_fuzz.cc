// The precomputed teacher's per-episode safetensors file (stages/teacher_features/
// precomputed_teacher.h): BeginEpisode on the file, then Infer for the frames it lists. The
// number of views follows the file's features tensor (up to 4), so inputs get past that check.
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "stages/teacher_features/precomputed_teacher.h"
#include "tests/fuzz/fuzz_support.h"

namespace tf = giftprep::teacher_features;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = giftprep::fuzz::ScratchDir("precomputed_teacher");
  const std::string episode = "demo_0";
  if (!giftprep::fuzz::WriteBytes(dir / (episode + ".safetensors"),
                                  {reinterpret_cast<const char*>(data), size})) {
    std::abort();
  }

  int64_t view_count = 1;
  std::vector<int64_t> frame_index;
  {
    auto file = giftprep::SafetensorsFile::Open(dir / (episode + ".safetensors"));
    if (!file.ok()) return 0;
    if (auto it = file->entries().find("features");
        it != file->entries().end() && it->second.shape.size() >= 2) {
      view_count = std::clamp<int64_t>(it->second.shape[1], 1, 4);
    }
    if (auto rows = file->Read<int64_t>("frame_index"); rows.ok()) frame_index = *rows;
  }
  std::vector<tf::TeacherView> views;
  std::vector<uint8_t> rgb(4 * 4 * 3, 128);
  std::vector<float> depth(4 * 4, 1.0f);
  for (int64_t v = 0; v < view_count; ++v) {
    tf::TeacherView view;
    view.name = "view" + std::to_string(v);
    view.height = 4;
    view.width = 4;
    view.rgb = rgb.data();
    view.depth = depth.data();
    views.push_back(view);
  }

  tf::PrecomputedTeacherOptions options;
  options.path_template = "{episode}.safetensors";
  options.workspace_root = dir;
  auto teacher = tf::MakePrecomputedTeacher(options);
  const auto frames = static_cast<int64_t>(std::min<size_t>(frame_index.size(), 8));
  if (!teacher->BeginEpisode(episode, frames, views).ok()) return 0;
  const tf::TeacherDescription& d = teacher->Description();
  for (int64_t t = 0; t < frames + 1; ++t) {
    tf::TeacherFrame frame;
    frame.episode_id = episode;
    frame.frame = t;
    // The last one asks for a source frame the file may not list.
    frame.source_frame = t < frames ? frame_index[static_cast<size_t>(t)] : -12345;
    frame.views = views;
    tf::TeacherOutput out;
    if (!teacher->Infer(frame, out).ok()) continue;
    const auto cells = static_cast<size_t>(view_count * d.grid_height * d.grid_width);
    if (out.valid.size() != cells || out.features.size() != cells * static_cast<size_t>(d.dim)) {
      std::abort();
    }
  }
  return 0;
}

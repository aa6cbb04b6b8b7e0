// The external teacher's messages as the client reads them (stages/teacher_features/
// external_teacher.h): the input is everything a teacher writes to its stdout — the hello line,
// then the replies (header lines and tensor bytes) to one episode of two frames. The real client
// runs against a stand-in teacher, `sh -c 'cat INPUT; exec cat >/dev/null'`: it writes the input,
// closes its stdout and then reads (and drops) whatever the client sends until the client closes
// its stdin, so every input is read exactly as a teacher's output would be.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "stages/teacher_features/external_teacher.h"
#include "tests/fuzz/fuzz_support.h"

namespace tf = giftprep::teacher_features;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = giftprep::fuzz::ScratchDir("teacher_protocol");
  const std::filesystem::path input = dir / "stdout.bin";
  if (!giftprep::fuzz::WriteBytes(input, {reinterpret_cast<const char*>(data), size})) std::abort();

  tf::ExternalTeacherOptions options;
  options.command = {"/bin/sh", "-c", "cat \"$0\"; exec cat >/dev/null", input.string()};
  // The stand-in never stalls, so these only bound a harness bug.
  options.startup_timeout_s = 10;
  options.frame_timeout_s = 10;
  options.shutdown_timeout_s = 10;
  auto teacher = tf::ExternalTeacher::Start(options);
  if (!teacher.ok()) return 0;

  std::vector<uint8_t> rgb(3 * 2 * 3, 7);
  std::vector<float> depth(3 * 2, 0.5f);
  tf::TeacherView view;
  view.name = "agentview";
  view.height = 3;
  view.width = 2;
  view.rgb = rgb.data();
  view.depth = depth.data();
  if (!(*teacher)->BeginEpisode("demo_0", 2, {view}).ok()) return 0;
  const tf::TeacherDescription& d = (*teacher)->Description();
  for (int64_t t = 0; t < 2 && (*teacher)->usable(); ++t) {
    tf::TeacherFrame frame;
    frame.episode_id = "demo_0";
    frame.frame = t;
    frame.source_frame = t;
    frame.views = {view};
    tf::TeacherOutput out;
    if (!(*teacher)->Infer(frame, out).ok()) continue;
    const auto cells = static_cast<size_t>(d.grid_height * d.grid_width);
    if (out.valid.size() != cells || out.features.size() != cells * static_cast<size_t>(d.dim)) {
      std::abort();
    }
  }
  return 0;
}

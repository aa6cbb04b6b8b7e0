// The external teacher client (schemas/teacher_protocol) against tools/teachers/numpy_teacher.py
// and a few inline Python teachers: the hello, features and their fp16 transport, depth, validity,
// every fault the numpy teacher can inject (each names the episode, the frame and its cause), the
// write side (a teacher that exits or stops reading), timeouts, and that no child is left behind.
#include "stages/teacher_features/external_teacher.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using teacher_features::ExternalTeacher;
using teacher_features::ExternalTeacherOptions;
using teacher_features::TeacherFrame;
using teacher_features::TeacherOutput;
using teacher_features::TeacherView;
using Clock = std::chrono::steady_clock;

// The project environment's interpreter (numpy and torch from Debian, seen through it).
const std::string kPython = ProjectPython();

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

std::string SourceDir() {
  const char* dir = std::getenv("GIFTPREP_SOURCE_DIR");
  return dir ? dir : ".";
}

std::vector<std::string> NumpyTeacher(const std::vector<std::string>& flags) {
  std::vector<std::string> argv = {kPython, SourceDir() + "/tools/teachers/numpy_teacher.py"};
  argv.insert(argv.end(), flags.begin(), flags.end());
  return argv;
}

std::vector<std::string> InlinePython(const std::string& script) { return {kPython, "-c", script}; }

ExternalTeacherOptions Options(std::vector<std::string> command) {
  ExternalTeacherOptions o;
  o.command = std::move(command);
  o.startup_timeout_s = 30;
  o.frame_timeout_s = 30;
  o.shutdown_timeout_s = 5;
  return o;
}

std::unique_ptr<ExternalTeacher> StartOrDie(const ExternalTeacherOptions& options) {
  auto started = ExternalTeacher::Start(options);
  if (!started.ok()) {
    ADD_FAILURE() << started.status().message();
    return nullptr;
  }
  return std::move(started).value();
}

// A hello line a Python one-liner can print (grid 1x1, dim 1).
const std::string kHelloPy =
    "import json, os, sys, time\n"
    "sys.stdout.write(json.dumps({'type': 'hello', 'protocol': 'giftprep-teacher/1', "
    "'teacher_id': 'inline', 'grid': [1,1], 'dim': 1, 'inputs': ['rgb']}) + '\\n')\n"
    "sys.stdout.flush()\n";

// Our children, from /proc (any state, zombies included).
std::vector<pid_t> ChildPids() {
  std::vector<pid_t> children;
  for (const auto& entry : fs::directory_iterator("/proc")) {
    const std::string name = entry.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    // Any process on the machine may exit between the listing and the read (the read then
    // throws, "No such process"): it was no child of ours still running.
    std::string text;
    try {
      std::ifstream stat(entry.path() / "stat");
      text.assign(std::istreambuf_iterator<char>(stat), std::istreambuf_iterator<char>());
    } catch (const std::exception&) {
      continue;
    }
    const size_t paren = text.rfind(')');  // the command name may hold spaces and parentheses
    if (paren == std::string::npos) continue;
    std::istringstream rest(text.substr(paren + 1));
    char state = 0;
    pid_t ppid = 0;
    rest >> state >> ppid;
    if (ppid == getpid()) children.push_back(static_cast<pid_t>(std::stol(name)));
  }
  return children;
}

// True when `pid` is no child of ours any more (reaped), without reaping it ourselves if it is
// merely exited (then waitpid returns the pid and the check fails, as it should).
bool IsReaped(pid_t pid) {
  int status = 0;
  errno = 0;
  return waitpid(pid, &status, WNOHANG) == -1 && errno == ECHILD;
}

struct ViewSpec {
  std::string name;
  int64_t height;
  int64_t width;
};
const std::vector<ViewSpec> kViews = {{"agentview", 48, 64}, {"wrist", 32, 40}};

// One frame's images; `frame.views` points into them (moving a FrameData keeps the buffers).
struct FrameData {
  std::vector<std::vector<uint8_t>> rgb;
  std::vector<std::vector<float>> depth;
  TeacherFrame frame;
};

FrameData MakeFrame(const std::string& episode, int64_t index, bool with_depth = true,
                    float depth_offset = 0.0f, const std::vector<ViewSpec>& views = kViews) {
  FrameData d;
  d.frame.episode_id = episode;
  d.frame.frame = index;
  d.frame.source_frame = index * 2 + 1;
  for (size_t v = 0; v < views.size(); ++v) {
    const ViewSpec& spec = views[v];
    std::vector<uint8_t> rgb(static_cast<size_t>(spec.height * spec.width * 3));
    std::vector<float> depth(static_cast<size_t>(spec.height * spec.width));
    for (int64_t y = 0; y < spec.height; ++y) {
      for (int64_t x = 0; x < spec.width; ++x) {
        const size_t p = static_cast<size_t>(y * spec.width + x);
        const bool block = ((x / 8) + (y / 8) + index) % 2 == 0;  // texture for the luma std
        for (int c = 0; c < 3; ++c)
          rgb[p * 3 + c] = static_cast<uint8_t>((x * 5 + y * 3 + c * 70 + index * 13 +
                                                 static_cast<int64_t>(v) * 40 + (block ? 60 : 0)) %
                                                256);
        depth[p] =
            0.5f + 0.01f * static_cast<float>(x) + 0.02f * static_cast<float>(y) + depth_offset;
      }
    }
    d.rgb.push_back(std::move(rgb));
    d.depth.push_back(std::move(depth));
  }
  for (size_t v = 0; v < views.size(); ++v) {
    TeacherView view;
    view.name = views[v].name;
    view.height = views[v].height;
    view.width = views[v].width;
    view.rgb = d.rgb[v].data();
    view.depth = with_depth ? d.depth[v].data() : nullptr;
    view.intrinsics = {100, 0,   static_cast<double>(view.width) / 2,
                       0,   100, static_cast<double>(view.height) / 2,
                       0,   0,   1};
    d.frame.views.push_back(view);
  }
  return d;
}

Status Begin(ExternalTeacher& teacher, const std::string& episode, int64_t frames,
             const std::vector<ViewSpec>& views = kViews) {
  return teacher.BeginEpisode(episode, frames, MakeFrame(episode, 0, true, 0, views).frame.views);
}

// Runs `frames` frames of an episode; every one must succeed.
std::vector<TeacherOutput> RunEpisode(ExternalTeacher& teacher, const std::string& episode,
                                      int64_t frames) {
  std::vector<TeacherOutput> outputs;
  const Status begun = Begin(teacher, episode, frames);
  EXPECT_TRUE(begun.ok()) << begun.message();
  for (int64_t f = 0; f < frames && begun.ok(); ++f) {
    const FrameData data = MakeFrame(episode, f);
    TeacherOutput out;
    const Status s = teacher.Infer(data.frame, out);
    EXPECT_TRUE(s.ok()) << s.message();
    outputs.push_back(std::move(out));
  }
  return outputs;
}

bool Contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

class ExternalTeacherTest : public ::testing::Test {
 protected:
  // Whatever a test did, no teacher process may outlive it, not even as a zombie.
  void TearDown() override {
    EXPECT_TRUE(ChildPids().empty()) << ChildPids().size() << " child processes left";
  }
};

// ---- options ---------------------------------------------------------------------------------

TEST(ExternalTeacherOptions, ValidateNamesTheFieldTheValueAndTheRule) {
  ExternalTeacherOptions o = Options({});
  Status s = o.Validate();
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(s.message(), "teacher_features.external.command: is empty")) << s.message();

  o.command = {""};
  s = o.Validate();
  EXPECT_TRUE(Contains(s.message(), "teacher_features.external.command[0]: is empty"))
      << s.message();

  o.command = {"teacher"};
  EXPECT_TRUE(o.Validate().ok());
  o.frame_timeout_s = 0;
  s = o.Validate();
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(s.message(), "teacher_features.external.frame_timeout_s: 0 is not allowed"))
      << s.message();
  EXPECT_TRUE(Contains(s.message(), "positive")) << s.message();

  o.frame_timeout_s = 1;
  o.startup_timeout_s = -2.5;
  s = o.Validate();
  EXPECT_TRUE(Contains(s.message(), "teacher_features.external.startup_timeout_s: -2.5"))
      << s.message();

  o.startup_timeout_s = 1;
  o.shutdown_timeout_s = std::nan("");
  s = o.Validate();
  EXPECT_TRUE(Contains(s.message(), "teacher_features.external.shutdown_timeout_s: nan"))
      << s.message();

  o.shutdown_timeout_s = 1;
  EXPECT_TRUE(o.Validate().ok());
}

// ---- start -----------------------------------------------------------------------------------

TEST_F(ExternalTeacherTest, MissingCommandIsAClearError) {
  auto started = ExternalTeacher::Start(Options({"/nonexistent/teacher", "--flag"}));
  ASSERT_FALSE(started.ok());
  const std::string m = started.status().message();
  EXPECT_EQ(started.status().code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(m, "teacher_features.external.command: cannot start")) << m;
  EXPECT_TRUE(Contains(m, "/nonexistent/teacher --flag")) << m;
  EXPECT_TRUE(Contains(m, "No such file or directory")) << m;
}

TEST_F(ExternalTeacherTest, MissingWorkingDirIsAClearError) {
  ExternalTeacherOptions o = Options(NumpyTeacher({}));
  o.working_dir = "/nonexistent/workspace";
  auto started = ExternalTeacher::Start(o);
  ASSERT_FALSE(started.ok());
  EXPECT_TRUE(Contains(started.status().message(),
                       "teacher_features.external.working_dir: '/nonexistent/workspace' is not a "
                       "folder"))
      << started.status().message();
}

TEST_F(ExternalTeacherTest, HelloIsParsed) {
  auto plain = StartOrDie(Options(NumpyTeacher({})));
  ASSERT_TRUE(plain);
  EXPECT_EQ(plain->Description().teacher_id, "numpy-patch-stats/g37x37-d32");
  EXPECT_EQ(plain->Description().grid_height, 37);
  EXPECT_EQ(plain->Description().grid_width, 37);
  EXPECT_EQ(plain->Description().dim, 32);
  EXPECT_FALSE(plain->Description().needs_depth);
  EXPECT_TRUE(plain->usable());

  auto custom = StartOrDie(Options(NumpyTeacher({"--depth", "--grid", "5", "7", "--dim", "12"})));
  ASSERT_TRUE(custom);
  EXPECT_EQ(custom->Description().teacher_id, "numpy-patch-stats/g5x7-d12-depth");
  EXPECT_EQ(custom->Description().grid_height, 5);
  EXPECT_EQ(custom->Description().grid_width, 7);
  EXPECT_EQ(custom->Description().dim, 12);
  EXPECT_TRUE(custom->Description().needs_depth);
}

TEST_F(ExternalTeacherTest, RunsInTheWorkingDirWithTheProtocolInItsEnvironment) {
  TempDir dir;
  ExternalTeacherOptions o = Options(InlinePython(
      "import json, os, sys\n"
      "sys.stdout.write(json.dumps({'type': 'hello', 'protocol': 'giftprep-teacher/1', "
      "'teacher_id': os.getcwd() + '|' + os.environ.get('GIFTPREP_TEACHER_PROTOCOL', '-'), "
      "'grid': [1,1], 'dim': 1, 'inputs': ['rgb']}) + '\\n')\n"
      "sys.stdout.flush()\n"
      "sys.stdin.buffer.read()\n"));
  o.working_dir = dir.path();
  auto teacher = StartOrDie(o);
  ASSERT_TRUE(teacher);
  EXPECT_EQ(teacher->Description().teacher_id,
            fs::canonical(dir.path()).string() + "|giftprep-teacher/1");
}

TEST_F(ExternalTeacherTest, BadHelloNamesTheCommandAndWhatWasExpected) {
  // This teacher sleeps after its bad hello: it must be killed and reaped, not waited for.
  const auto start = Clock::now();
  auto started = ExternalTeacher::Start(Options(NumpyTeacher({"--fail", "bad-hello"})));
  ASSERT_FALSE(started.ok());
  EXPECT_LT(SecondsSince(start), 10);
  const std::string m = started.status().message();
  EXPECT_EQ(started.status().code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(m, "tools/teachers/numpy_teacher.py --fail bad-hello")) << m;
  EXPECT_TRUE(Contains(m, "bad hello")) << m;
  EXPECT_TRUE(Contains(m, "protocol \"giftprep-teacher/0\", expected \"giftprep-teacher/1\"")) << m;
  EXPECT_TRUE(Contains(m, "the process was killed")) << m;
}

TEST_F(ExternalTeacherTest, HelloThatIsNotJsonOrIncompleteIsRejected) {
  auto not_json = ExternalTeacher::Start(
      Options(InlinePython("print('loading model...', flush=True)\nimport time; time.sleep(60)")));
  ASSERT_FALSE(not_json.ok());
  EXPECT_TRUE(Contains(not_json.status().message(),
                       "its first line is not JSON ('loading model...'); expected {\"type\": "
                       "\"hello\""))
      << not_json.status().message();

  auto no_grid = ExternalTeacher::Start(Options(InlinePython(
      "import json, sys\n"
      "print(json.dumps({'type': 'hello', 'protocol': 'giftprep-teacher/1', 'teacher_id': 'x', "
      "'grid': [37], 'dim': 8, 'inputs': ['rgb']}), flush=True)\n"
      "sys.stdin.read()\n")));
  ASSERT_FALSE(no_grid.ok());
  EXPECT_TRUE(Contains(no_grid.status().message(), "'grid' is [37], expected [Hg, Wg]"))
      << no_grid.status().message();

  auto bad_input = ExternalTeacher::Start(Options(InlinePython(
      "import json, sys\n"
      "print(json.dumps({'type': 'hello', 'protocol': 'giftprep-teacher/1', 'teacher_id': 'x', "
      "'grid': [2,2], 'dim': 8, 'inputs': ['rgb', 'normals']}), flush=True)\n"
      "sys.stdin.read()\n")));
  ASSERT_FALSE(bad_input.ok());
  EXPECT_TRUE(Contains(bad_input.status().message(), "'inputs' has \"normals\""))
      << bad_input.status().message();
}

TEST_F(ExternalTeacherTest, HelloWhoseFeaturesWouldNotFitInMemoryIsRejected) {
  // Each side and dim is within its own bound, but a reply of this shape is 4096 x 4096 x 25 F32
  // values (1.7 GB), which the client allocated for every frame before reading a byte of it.
  const std::string hello =
      R"({"type": "hello", "protocol": "giftprep-teacher/1", "teacher_id": "x", )"
      R"("grid": [4096, 4096], "dim": 25, "inputs": ["rgb"]})";
  auto started = ExternalTeacher::Start(
      Options(InlinePython("import sys\nprint('" + hello + "', flush=True)\nsys.stdin.read()\n")));
  ASSERT_FALSE(started.ok());
  EXPECT_EQ(started.status().code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(started.status().message(),
                       "'grid' [4096,4096] times 'dim' 25 is 419430400 feature values per view, "
                       "more than the 33554432 a reply may carry"))
      << started.status().message();
}

TEST_F(ExternalTeacherTest, NoHelloWithinTheStartupTimeout) {
  ExternalTeacherOptions o = Options(InlinePython("import time; time.sleep(60)"));
  o.startup_timeout_s = 1;
  const auto start = Clock::now();
  auto started = ExternalTeacher::Start(o);
  ASSERT_FALSE(started.ok());
  EXPECT_LT(SecondsSince(start), 10);
  const std::string m = started.status().message();
  EXPECT_TRUE(Contains(m, "no hello within 1 s (teacher_features.external.startup_timeout_s)"))
      << m;
  EXPECT_TRUE(Contains(m, "time.sleep(60)")) << m;  // the command
}

TEST_F(ExternalTeacherTest, ExitBeforeHelloReportsTheStatusAndStderr) {
  auto started = ExternalTeacher::Start(Options(
      InlinePython("import sys\nsys.stderr.write('cannot load the model\\n')\nsys.exit(4)")));
  ASSERT_FALSE(started.ok());
  const std::string m = started.status().message();
  EXPECT_TRUE(Contains(m, "closed its stdout before sending its hello")) << m;
  EXPECT_TRUE(Contains(m, "the process exited with status 4")) << m;
  EXPECT_TRUE(Contains(m, "stderr: cannot load the model")) << m;
}

TEST_F(ExternalTeacherTest, StderrIsDrainedAndOnlyItsTailQuoted) {
  // 2000 lines (~50 KB, near a pipe's capacity even before the hello) are drained while we wait;
  // the message quotes the last lines only.
  auto started = ExternalTeacher::Start(Options(InlinePython(
      "import sys\n"
      "for i in range(2000): sys.stderr.write('log line %d of the model loader\\n' % i)\n"
      "sys.exit(5)")));
  ASSERT_FALSE(started.ok());
  const std::string m = started.status().message();
  EXPECT_TRUE(Contains(m, "exited with status 5")) << m;
  EXPECT_TRUE(Contains(m, "log line 1999 of the model loader")) << m;
  EXPECT_FALSE(Contains(m, "log line 1900 ")) << m;
  EXPECT_LT(m.size(), 2000u) << m;
}

// ---- features --------------------------------------------------------------------------------

TEST_F(ExternalTeacherTest, FeaturesHaveTheAnnouncedShapeAndAreDeterministic) {
  const std::vector<std::string> flags = {"--grid", "6", "5", "--dim", "16"};
  auto first = StartOrDie(Options(NumpyTeacher(flags)));
  auto second = StartOrDie(Options(NumpyTeacher(flags)));
  ASSERT_TRUE(first && second);
  const auto a = RunEpisode(*first, "demo/a", 3);
  const auto b = RunEpisode(*second, "demo/a", 3);
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  const size_t per_view = 6 * 5 * 16;
  for (size_t f = 0; f < 3; ++f) {
    ASSERT_EQ(a[f].features.size(), 2 * per_view);
    EXPECT_EQ(a[f].valid, std::vector<uint8_t>(2 * 6 * 5, 1));
    EXPECT_EQ(a[f].features, b[f].features) << "frame " << f;
    for (const float x : a[f].features) ASSERT_TRUE(std::isfinite(x));
    // Views and frames differ, so their features do.
    EXPECT_NE(std::vector<float>(a[f].features.begin(), a[f].features.begin() + per_view),
              std::vector<float>(a[f].features.begin() + per_view, a[f].features.end()));
  }
  EXPECT_NE(a[0].features, a[1].features);
  // The process stays in use across episodes.
  EXPECT_EQ(RunEpisode(*first, "demo/b", 1).size(), 1u);
  EXPECT_TRUE(first->usable());
}

TEST_F(ExternalTeacherTest, F16TransportConvertsToTheSameFeaturesWithinHalfPrecision) {
  for (const std::string scale : {"1", "1e-5"}) {
    SCOPED_TRACE("scale " + scale);
    const std::vector<std::string> flags = {"--grid", "7", "6", "--dim", "24", "--scale", scale};
    auto f32 = StartOrDie(Options(NumpyTeacher(flags)));
    std::vector<std::string> f16_flags = flags;
    f16_flags.insert(f16_flags.end(), {"--dtype", "F16"});
    auto f16 = StartOrDie(Options(NumpyTeacher(f16_flags)));
    ASSERT_TRUE(f32 && f16);
    EXPECT_TRUE(Contains(f16->Description().teacher_id, "-f16"));
    const auto full = RunEpisode(*f32, "demo/half", 2);
    const auto half = RunEpisode(*f16, "demo/half", 2);
    ASSERT_EQ(full.size(), 2u);
    ASSERT_EQ(half.size(), 2u);
    size_t subnormals = 0;
    for (size_t f = 0; f < 2; ++f) {
      ASSERT_EQ(full[f].features.size(), half[f].features.size());
      for (size_t i = 0; i < full[f].features.size(); ++i) {
        const float x = full[f].features[i];
        const float h = half[f].features[i];
        // Round to nearest: relative 2^-11 for normal halves, absolute 2^-25 below 2^-14.
        const double tolerance =
            std::abs(x) * (std::ldexp(1.0, -11) + std::ldexp(1.0, -22)) + std::ldexp(1.0, -25);
        ASSERT_LE(std::abs(static_cast<double>(h) - x), tolerance) << "value " << i;
        if (h != 0 && std::abs(h) < std::ldexp(1.0f, -14)) {
          ++subnormals;
          // A subnormal half is a whole multiple of 2^-24.
          const double units = std::ldexp(static_cast<double>(h), 24);
          ASSERT_EQ(units, std::round(units)) << "value " << i;
        }
      }
    }
    if (scale == "1e-5") {
      EXPECT_GT(subnormals, 100u);  // the subnormal path was exercised
    }
  }
}

TEST_F(ExternalTeacherTest, DepthIsSentWhenRequested) {
  const std::vector<std::string> flags = {"--grid", "4", "4", "--dim", "8"};
  std::vector<std::string> depth_flags = flags;
  depth_flags.push_back("--depth");
  auto with_depth = StartOrDie(Options(NumpyTeacher(depth_flags)));
  auto without = StartOrDie(Options(NumpyTeacher(flags)));
  ASSERT_TRUE(with_depth && without);
  ASSERT_TRUE(with_depth->Description().needs_depth);

  auto features = [](ExternalTeacher& t, bool send_depth, float offset) {
    const FrameData d = MakeFrame("demo/depth", 0, send_depth, offset);
    TeacherOutput out;
    const Status s = t.Infer(d.frame, out);
    EXPECT_TRUE(s.ok()) << s.message();
    return out.features;
  };
  ASSERT_TRUE(Begin(*with_depth, "demo/depth", 1).ok());
  ASSERT_TRUE(Begin(*without, "demo/depth", 1).ok());
  // The depth teacher sees the depth (its mean is a descriptor); the other is never sent any.
  EXPECT_EQ(features(*with_depth, true, 0.0f), features(*with_depth, true, 0.0f));
  EXPECT_NE(features(*with_depth, true, 0.0f), features(*with_depth, true, 0.5f));
  EXPECT_EQ(features(*without, true, 0.0f), features(*without, true, 0.5f));
  EXPECT_EQ(features(*without, true, 0.0f), features(*without, false, 0.0f));

  // A view without depth for a teacher that needs it: the caller's error, caught before
  // anything is sent, so the process stays in use.
  const FrameData no_depth = MakeFrame("demo/depth", 0, /*with_depth=*/false);
  TeacherOutput out;
  const Status s = with_depth->Infer(no_depth.frame, out);
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_TRUE(Contains(s.message(), "episode demo/depth, frame 0")) << s.message();
  EXPECT_TRUE(Contains(s.message(), "asks for depth but view 'agentview' has none")) << s.message();
  EXPECT_TRUE(with_depth->usable());
  EXPECT_FALSE(features(*with_depth, true, 0.0f).empty());
}

TEST_F(ExternalTeacherTest, InvalidBorderMarksTheOutermostPatchRing) {
  auto teacher =
      StartOrDie(Options(NumpyTeacher({"--grid", "5", "6", "--dim", "4", "--invalid-border"})));
  ASSERT_TRUE(teacher);
  const auto outputs = RunEpisode(*teacher, "demo/valid", 1);
  ASSERT_EQ(outputs.size(), 1u);
  const auto& valid = outputs[0].valid;
  ASSERT_EQ(valid.size(), 2u * 5 * 6);
  for (size_t v = 0; v < 2; ++v)
    for (size_t r = 0; r < 5; ++r)
      for (size_t c = 0; c < 6; ++c)
        EXPECT_EQ(valid[(v * 5 + r) * 6 + c], (r > 0 && r < 4 && c > 0 && c < 5) ? 1 : 0)
            << v << " " << r << " " << c;
}

TEST_F(ExternalTeacherTest, ARepliedWithoutValidMeansEveryPatchIsValid) {
  auto teacher =
      StartOrDie(Options(NumpyTeacher({"--grid", "4", "4", "--dim", "4", "--invalid-border",
                                       "--fail", "no-valid", "--fail-at-frame", "1"})));
  ASSERT_TRUE(teacher);
  const auto outputs = RunEpisode(*teacher, "demo/valid", 3);
  ASSERT_EQ(outputs.size(), 3u);
  EXPECT_EQ(outputs[0].valid[0], 0);  // border, sent
  EXPECT_EQ(outputs[1].valid, std::vector<uint8_t>(2 * 4 * 4, 1));
  EXPECT_EQ(outputs[2].valid[0], 0);
}

TEST_F(ExternalTeacherTest, InferBeforeBeginEpisodeIsACallerError) {
  auto teacher = StartOrDie(Options(NumpyTeacher({"--grid", "2", "2", "--dim", "2"})));
  ASSERT_TRUE(teacher);
  const FrameData d = MakeFrame("demo/x", 0);
  TeacherOutput out;
  const Status s = teacher->Infer(d.frame, out);
  EXPECT_EQ(s.code(), StatusCode::kInternal);
  EXPECT_TRUE(Contains(s.message(), "episode demo/x, frame 0")) << s.message();
  EXPECT_TRUE(teacher->usable());
  EXPECT_EQ(RunEpisode(*teacher, "demo/x", 1).size(), 1u);
}

// ---- faults ----------------------------------------------------------------------------------

struct FaultCase {
  std::string mode;
  std::vector<std::string> extra_flags;
  std::vector<std::string> expected;  // parts of the message besides the episode and frame
};

void PrintTo(const FaultCase& c, std::ostream* os) { *os << c.mode; }

class ExternalTeacherFault : public ExternalTeacherTest,
                             public ::testing::WithParamInterface<FaultCase> {};

// The fault is injected at frame 1 of episodes matching demo/bad_*: demo/good and frame 0 of
// demo/bad_7 go through, frame 1 fails with a message naming the episode, frame and cause, and the
// process is killed and reaped at once.
TEST_P(ExternalTeacherFault, FailsTheFrameAndEndsTheProcess) {
  const FaultCase& c = GetParam();
  std::vector<std::string> flags = {
      "--grid",         "4",         "5", "--dim", "8", "--fail", c.mode, "--fail-at-frame", "1",
      "--fail-episode", "demo/bad_*"};
  flags.insert(flags.end(), c.extra_flags.begin(), c.extra_flags.end());
  ExternalTeacherOptions options = Options(NumpyTeacher(flags));
  options.frame_timeout_s = 1.5;
  auto teacher = StartOrDie(options);
  ASSERT_TRUE(teacher);
  const pid_t pid = teacher->pid();
  ASSERT_GT(pid, 0);

  EXPECT_EQ(RunEpisode(*teacher, "demo/good", 3).size(), 3u);
  ASSERT_TRUE(Begin(*teacher, "demo/bad_7", 3).ok());
  TeacherOutput out;
  ASSERT_TRUE(teacher->Infer(MakeFrame("demo/bad_7", 0).frame, out).ok());
  const auto start = Clock::now();
  const Status s = teacher->Infer(MakeFrame("demo/bad_7", 1).frame, out);
  const double seconds = SecondsSince(start);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kStageFailed);
  const std::string& m = s.message();
  EXPECT_TRUE(
      m.starts_with("episode demo/bad_7, frame 1: external teacher "
                    "'numpy-patch-stats/g4x5-d8"))
      << m;
  for (const std::string& part : c.expected) EXPECT_TRUE(Contains(m, part)) << part << "\n" << m;
  // The teacher logged the injection to stderr before misbehaving: the tail is quoted.
  EXPECT_TRUE(Contains(m, "stderr: ")) << m;
  EXPECT_TRUE(Contains(m, "numpy_teacher: injected " + c.mode + " at episode demo/bad_7 frame 1"))
      << m;
  // Bounds far from the expected times: they check that the timeout fires, not speed.
  if (c.mode == "hang") {
    EXPECT_GE(seconds, 1.4);
  }
  EXPECT_LT(seconds, 10.0);

  EXPECT_FALSE(teacher->usable());
  EXPECT_TRUE(IsReaped(pid));
  EXPECT_EQ(teacher->pid(), -1);
  const Status again = teacher->Infer(MakeFrame("demo/bad_7", 2).frame, out);
  EXPECT_TRUE(Contains(again.message(), "the process failed earlier")) << again.message();
  const Status next = Begin(*teacher, "demo/bad_8", 1);
  EXPECT_TRUE(Contains(next.message(), "episode demo/bad_8: external teacher")) << next.message();
  EXPECT_TRUE(Contains(next.message(), "the process failed earlier")) << next.message();
}

INSTANTIATE_TEST_SUITE_P(
    NumpyTeacher, ExternalTeacherFault,
    ::testing::Values(
        FaultCase{
            "wrong-shape",
            {},
            {"wrong shape: 'features' is [2,4,5,9], expected [2,4,5,8]", "the process was killed"}},
        FaultCase{"wrong-dtype", {}, {"wrong dtype: 'features' is U16, expected F32 or F16"}},
        FaultCase{"nan",
                  {},
                  {"NaN in features: view 1 ('wrist'), patch row 2, col 3, channel 0",
                   "(1 non-finite values in all)"}},
        FaultCase{
            "nan", {"--dtype", "F16"}, {"NaN in features: view 1 ('wrist'), patch row 2, col 3"}},
        FaultCase{"inf", {}, {"Inf in features: view 1 ('wrist'), patch row 2, col 3, channel 0"}},
        FaultCase{
            "inf", {"--dtype", "F16"}, {"Inf in features: view 1 ('wrist'), patch row 2, col 3"}},
        FaultCase{"exit",
                  {},
                  {"the teacher closed its stdout instead of replying",
                   "the process exited with status 3"}},
        FaultCase{"hang",
                  {},
                  {"no reply within 1.5 s (teacher_features.external.frame_timeout_s)",
                   "the process was killed"}},
        FaultCase{"wrong-frame",
                  {},
                  {"wrong frame: the features reply is for frame 2, expected frame 1"}},
        FaultCase{"short-payload",
                  {},
                  {"short payload: got 660 of the 1280 bytes of 'features' before the teacher "
                   "closed its stdout",
                   "the process exited with status 3"}},
        FaultCase{"short-payload",
                  {"--dtype", "F16"},
                  {"short payload: got 340 of the 640 bytes of 'features'"}},
        FaultCase{"bad-json", {}, {"malformed reply: the line 'this is not json' is not JSON"}}),
    [](const ::testing::TestParamInfo<FaultCase>& info) {
      std::string name = info.param.mode + (info.param.extra_flags.empty() ? "" : "_f16");
      for (char& ch : name)
        if (ch == '-') ch = '_';
      return name;
    });

TEST_F(ExternalTeacherTest, ErrorReplyFailsTheEpisodeButKeepsTheProcess) {
  auto teacher =
      StartOrDie(Options(NumpyTeacher({"--grid", "3", "3", "--dim", "4", "--fail", "error",
                                       "--fail-at-frame", "1", "--fail-episode", "demo/bad"})));
  ASSERT_TRUE(teacher);
  const pid_t pid = teacher->pid();
  ASSERT_TRUE(Begin(*teacher, "demo/bad", 3).ok());
  TeacherOutput out;
  ASSERT_TRUE(teacher->Infer(MakeFrame("demo/bad", 0).frame, out).ok());
  const Status s = teacher->Infer(MakeFrame("demo/bad", 1).frame, out);
  EXPECT_EQ(s.code(), StatusCode::kStageFailed);
  EXPECT_EQ(s.message(),
            "episode demo/bad, frame 1: external teacher 'numpy-patch-stats/g3x3-d4': the teacher "
            "replied with an error: injected error at episode demo/bad frame 1");
  EXPECT_TRUE(teacher->usable());
  EXPECT_EQ(teacher->pid(), pid);
  EXPECT_EQ(kill(pid, 0), 0);  // still running
  // The next episode goes through on the same process.
  EXPECT_EQ(RunEpisode(*teacher, "demo/next", 2).size(), 2u);
  EXPECT_EQ(teacher->pid(), pid);
}

// ---- replies a teacher script writes byte for byte ---------------------------------------------

// A teacher (grid 1x1, `dim`) that reads the episode and one frame, then writes `reply` (a Python
// bytes expression; `f32(...)` / `f16(...)` pack floats / half bits) and waits for end of input.
struct ScriptedResult {
  Status status;
  TeacherOutput out;
  bool usable = false;
};

ScriptedResult RunScripted(int dim, const std::string& reply) {
  const std::string script =
      "import json, struct, sys\n"
      "def f32(*v): return struct.pack('<%df' % len(v), *v)\n"
      "def f16(*v): return struct.pack('<%dH' % len(v), *v)\n"
      "def header(d): return (json.dumps(d) + '\\n').encode()\n"
      "sys.stdout.write(json.dumps({'type': 'hello', 'protocol': 'giftprep-teacher/1', "
      "'teacher_id': 'scripted', 'grid': [1,1], 'dim': " +
      std::to_string(dim) +
      ", 'inputs': ['rgb']}) + '\\n')\n"
      "sys.stdout.flush()\n"
      "inp = sys.stdin.buffer\n"
      "inp.readline()\n"
      "h = json.loads(inp.readline())\n"
      "inp.read(sum(t['bytes'] for t in h['tensors']))\n"
      "sys.stdout.buffer.write(" +
      reply +
      ")\n"
      "sys.stdout.flush()\n"
      "inp.read()\n";
  ScriptedResult result;
  auto teacher = StartOrDie(Options(InlinePython(script)));
  if (!teacher) return result;
  const std::vector<ViewSpec> one_view = {{"cam", 4, 4}};
  EXPECT_TRUE(Begin(*teacher, "demo/scripted", 1, one_view).ok());
  result.status =
      teacher->Infer(MakeFrame("demo/scripted", 0, true, 0, one_view).frame, result.out);
  result.usable = teacher->usable();
  return result;
}

std::string FeaturesHeader(const std::string& dtype, int dim,
                           const std::string& extra_tensors = "") {
  const int bytes = dim * (dtype == "F16" ? 2 : 4);
  return "header({'type': 'features', 'frame': 0, 'tensors': [{'name': 'features', 'dtype': '" +
         dtype + "', 'shape': [1, 1, 1, " + std::to_string(dim) +
         "], 'bytes': " + std::to_string(bytes) + "}" + extra_tensors + "]})";
}

TEST_F(ExternalTeacherTest, HalfFeaturesAreDecodedExactly) {
  // Smallest subnormal, largest subnormal, smallest normal, 1, -2, the largest half, -0.
  const ScriptedResult r =
      RunScripted(7, FeaturesHeader("F16", 7) +
                         " + f16(0x0001, 0x03ff, 0x0400, 0x3c00, 0xc000, 0x7bff, 0x8000)");
  ASSERT_TRUE(r.status.ok()) << r.status.message();
  const std::vector<float> expected = {std::ldexp(1.0f, -24),
                                       std::ldexp(1023.0f, -24),
                                       std::ldexp(1.0f, -14),
                                       1.0f,
                                       -2.0f,
                                       65504.0f,
                                       -0.0f};
  EXPECT_EQ(r.out.features, expected);
  EXPECT_TRUE(std::signbit(r.out.features[6]));
  EXPECT_EQ(r.out.valid, std::vector<uint8_t>{1});
}

TEST_F(ExternalTeacherTest, AnErrorReplyWithoutAMessageIsStillAnErrorReply) {
  const ScriptedResult r = RunScripted(1, "header({'type': 'error', 'frame': 0})");
  EXPECT_TRUE(Contains(r.status.message(),
                       "episode demo/scripted, frame 0: external teacher 'scripted': the teacher "
                       "replied with an error: (no message)"))
      << r.status.message();
  EXPECT_TRUE(r.usable);
}

struct BadReply {
  std::string name;
  std::string reply;
  std::string expected;
};

class ExternalTeacherBadReply : public ExternalTeacherTest,
                                public ::testing::WithParamInterface<BadReply> {};

TEST_P(ExternalTeacherBadReply, IsAProtocolFailure) {
  const ScriptedResult r = RunScripted(1, GetParam().reply);
  ASSERT_FALSE(r.status.ok());
  EXPECT_EQ(r.status.code(), StatusCode::kStageFailed);
  EXPECT_TRUE(r.status.message().starts_with(
      "episode demo/scripted, frame 0: external teacher 'scripted': "))
      << r.status.message();
  EXPECT_TRUE(Contains(r.status.message(), GetParam().expected)) << r.status.message();
  EXPECT_TRUE(Contains(r.status.message(), "the process was killed")) << r.status.message();
  EXPECT_FALSE(r.usable);
}

INSTANTIATE_TEST_SUITE_P(
    Scripted, ExternalTeacherBadReply,
    ::testing::Values(
        BadReply{"ValidNotZeroOrOne",
                 FeaturesHeader("F32", 1,
                                ", {'name': 'valid', 'dtype': 'U8', 'shape': [1,1,1], "
                                "'bytes': 1}") +
                     " + f32(1.0) + bytes([2])",
                 "'valid' is 2 at view 0, patch row 0, col 0; it must be 0 or 1"},
        BadReply{"ValidWrongShape",
                 FeaturesHeader("F32", 1,
                                ", {'name': 'valid', 'dtype': 'U8', 'shape': [1,1], 'bytes': 1}") +
                     " + f32(1.0) + bytes([1])",
                 "wrong shape: 'valid' is [1,1], expected [1,1,1]"},
        BadReply{"UnknownTensor",
                 FeaturesHeader("F32", 1,
                                ", {'name': 'extra', 'dtype': 'U8', 'shape': [1], 'bytes': 1}") +
                     " + f32(1.0) + bytes([1])",
                 "unexpected tensor 'extra' in the reply"},
        BadReply{"BytesDisagreeWithShape",
                 "header({'type': 'features', 'frame': 0, 'tensors': [{'name': 'features', "
                 "'dtype': 'F32', 'shape': [1,1,1,1], 'bytes': 3}]}) + b'abc'",
                 "malformed reply: tensors[0] 'features' says bytes = 3 but shape [1,1,1,1] "
                 "of F32 is 4 bytes"},
        BadReply{"UnknownDtype",
                 "header({'type': 'features', 'frame': 0, 'tensors': [{'name': 'features', "
                 "'dtype': 'F64', 'shape': [1,1,1,1], 'bytes': 8}]}) + bytes(8)",
                 "has dtype 'F64', not one of U8, U16, F16, F32"},
        BadReply{"NoFeatures", "header({'type': 'features', 'frame': 0})",
                 "the features reply has no 'features' tensor"},
        BadReply{"WrongType", "header({'type': 'hello', 'frame': 0})",
                 "expected a features or error reply, got type \"hello\""},
        BadReply{"NoFrame", "header({'type': 'features'})",
                 "wrong frame: the features reply has no 'frame', expected frame 0"},
        BadReply{"NotAnObject", "b'[1,2]\\n'", "malformed reply: '[1,2]' is not a JSON object"},
        BadReply{"ErrorWithTensors",
                 "header({'type': 'error', 'frame': 0, 'message': 'x', 'tensors': [{'name': "
                 "'features', 'dtype': 'U8', 'shape': [1], 'bytes': 1}]}) + bytes(1)",
                 "an error reply carries no tensors"},
        BadReply{"EndlessLine", "b'x' * (3 << 20)",
                 "malformed reply: a line of over 1 MiB without a newline"}),
    [](const ::testing::TestParamInfo<BadReply>& info) { return info.param.name; });

// ---- vggt_teacher.py ---------------------------------------------------------------------------

// The real VGGT needs a GPU, its weights and the vggt package, none of which CI has. This runs the
// reference teacher's glue (resize to 518, all views as one sequence, special tokens dropped, the
// 37x37 reshape, F16 on the wire) on the CPU against a stand-in `vggt` package whose aggregator
// returns, for every patch token, the patch's mean colour (channel c holds colour c % 3) after 5
// special tokens of -1, in the two-value form the real one returns. Needs torch; skipped without.
constexpr char kFakeVggt[] = R"py(
import torch
import torch.nn.functional as F


class Aggregator(torch.nn.Module):
    def forward(self, images):
        b, s, c, h, w = images.shape
        assert (b, c, h, w) == (1, 3, 518, 518), images.shape
        assert float(images.min()) >= 0 and float(images.max()) <= 1
        means = F.avg_pool2d(images[0], 14)                      # [S, 3, 37, 37]
        patches = means.flatten(2).transpose(1, 2)                # [S, 1369, 3], row-major
        tokens = patches.repeat(1, 1, 2048 // 3 + 1)[..., :2048]  # channel k = colour k % 3
        special = torch.full((s, 5, 2048), -1.0)
        final = torch.cat([special, tokens], dim=1)[None]          # [1, S, 5 + 1369, 2048]
        return [final * 0 - 7, final], 5


class VGGT(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.aggregator = Aggregator()

    @classmethod
    def from_pretrained(cls, name):
        assert name == "facebook/VGGT-1B", name
        return cls()
)py";

TEST_F(ExternalTeacherTest, VggtTeacherRunsOnAStandInVggtPackage) {
  // tools/bootstrap installs python3-torch: its absence is a broken set-up, not a reason to skip.
  if (RunCommand({kPython, "-c", "import torch"}).exit_code != 0)
    FAIL() << "torch is not installed for " << kPython
           << " (tools/bootstrap installs python3-torch)";
  TempDir dir;
  fs::create_directories(dir.path() / "vggt" / "models");
  WriteText(dir.path() / "vggt" / "__init__.py", "");
  WriteText(dir.path() / "vggt" / "models" / "__init__.py", "");
  WriteText(dir.path() / "vggt" / "models" / "vggt.py", kFakeVggt);
  ExternalTeacherOptions o =
      Options({kPython, SourceDir() + "/tools/teachers/vggt_teacher.py", "--device", "cpu"});
  o.startup_timeout_s = 120;
  o.frame_timeout_s = 120;
  const char* old_path = std::getenv("PYTHONPATH");
  const std::string saved = old_path ? old_path : "";
  setenv("PYTHONPATH", dir.path().c_str(), 1);
  auto teacher = StartOrDie(o);
  if (old_path)
    setenv("PYTHONPATH", saved.c_str(), 1);
  else
    unsetenv("PYTHONPATH");
  ASSERT_TRUE(teacher);
  EXPECT_EQ(teacher->Description().teacher_id, "vggt-1b/final-layer");
  EXPECT_EQ(teacher->Description().grid_height, 37);
  EXPECT_EQ(teacher->Description().grid_width, 37);
  EXPECT_EQ(teacher->Description().dim, 2048);
  EXPECT_FALSE(teacher->Description().needs_depth);

  // View 0: constant colour (51, 102, 153); view 1: red rising with the row, so the grid's
  // orientation shows.
  const std::vector<ViewSpec> views = {{"agentview", 64, 48}, {"wrist", 74, 74}};
  FrameData d = MakeFrame("demo/vggt", 0, false, 0, views);
  for (size_t p = 0; p < d.rgb[0].size(); p += 3) {
    d.rgb[0][p] = 51;
    d.rgb[0][p + 1] = 102;
    d.rgb[0][p + 2] = 153;
  }
  for (size_t y = 0; y < 74; ++y)
    for (size_t x = 0; x < 74; ++x)
      for (size_t c = 0; c < 3; ++c) d.rgb[1][(y * 74 + x) * 3 + c] = c == 0 ? y * 3 : 0;
  ASSERT_TRUE(teacher->BeginEpisode("demo/vggt", 1, d.frame.views).ok());
  TeacherOutput out;
  const Status s = teacher->Infer(d.frame, out);
  ASSERT_TRUE(s.ok()) << s.message();
  ASSERT_EQ(out.features.size(), 2u * 37 * 37 * 2048);
  auto at = [&](size_t v, size_t r, size_t c, size_t ch) {
    return out.features[((v * 37 + r) * 37 + c) * 2048 + ch];
  };
  for (size_t r = 0; r < 37; r += 6) {
    for (size_t c = 0; c < 37; c += 6) {
      for (size_t ch : {0, 1, 2, 2045, 2047}) {
        const float expected = std::array<float, 3>{0.2f, 0.4f, 0.6f}[ch % 3];
        EXPECT_NEAR(at(0, r, c, ch), expected, 0.01) << r << " " << c << " " << ch;
      }
      // Red in view 1 grows with the row (≈ 3·y / 255 at the patch's centre), not the column.
      const float row_centre = (static_cast<float>(r) + 0.5f) * 74.0f / 37.0f - 0.5f;
      EXPECT_NEAR(at(1, r, c, 0), 3.0f * row_centre / 255.0f, 0.02) << r << " " << c;
      EXPECT_NEAR(at(1, r, c, 1), 0.0f, 0.01);
    }
  }
  EXPECT_EQ(out.valid, std::vector<uint8_t>(2 * 37 * 37, 1));
}

// ---- the write side --------------------------------------------------------------------------

// Frames larger than a pipe's 64 KiB, so that sending one needs the teacher to read.
const std::vector<ViewSpec> kBigViews = {{"agentview", 256, 256}, {"wrist", 256, 256}};

TEST_F(ExternalTeacherTest, TeacherThatExitsGivesAnErrorNotSigpipe) {
  auto teacher =
      StartOrDie(Options(InlinePython(kHelloPy + "sys.stdin.readline()\nsys.exit(0)\n")));
  ASSERT_TRUE(teacher);
  const pid_t pid = teacher->pid();
  ASSERT_TRUE(Begin(*teacher, "demo/gone", 1, kBigViews).ok());  // read by the teacher
  TeacherOutput out;
  const Status s = teacher->Infer(MakeFrame("demo/gone", 0, true, 0, kBigViews).frame, out);
  ASSERT_FALSE(s.ok());
  EXPECT_TRUE(Contains(s.message(),
                       "episode demo/gone, frame 0: external teacher 'inline': could "
                       "not send the frame: the teacher closed its stdin"))
      << s.message();
  EXPECT_TRUE(Contains(s.message(), "the process exited with status 0")) << s.message();
  EXPECT_FALSE(teacher->usable());
  EXPECT_TRUE(IsReaped(pid));
}

TEST_F(ExternalTeacherTest, TeacherThatStopsReadingTimesOut) {
  ExternalTeacherOptions o = Options(InlinePython(kHelloPy + "time.sleep(60)\n"));
  o.frame_timeout_s = 1;
  auto teacher = StartOrDie(o);
  ASSERT_TRUE(teacher);
  const pid_t pid = teacher->pid();
  ASSERT_TRUE(Begin(*teacher, "demo/deaf", 1, kBigViews).ok());  // fits in the pipe
  TeacherOutput out;
  const auto start = Clock::now();
  const Status s = teacher->Infer(MakeFrame("demo/deaf", 0, true, 0, kBigViews).frame, out);
  EXPECT_LT(SecondsSince(start), 10);
  ASSERT_FALSE(s.ok());
  EXPECT_TRUE(Contains(s.message(),
                       "episode demo/deaf, frame 0: external teacher 'inline': could "
                       "not send the frame within 1 s"))
      << s.message();
  EXPECT_TRUE(Contains(s.message(), "the process was killed")) << s.message();
  EXPECT_TRUE(IsReaped(pid));
}

// ---- shutdown --------------------------------------------------------------------------------

TEST_F(ExternalTeacherTest, DestructorClosesStdinAndReaps) {
  ExternalTeacherOptions o = Options(NumpyTeacher({"--grid", "2", "2", "--dim", "2"}));
  o.shutdown_timeout_s = 60;
  auto teacher = StartOrDie(o);
  ASSERT_TRUE(teacher);
  EXPECT_EQ(RunEpisode(*teacher, "demo/end", 1).size(), 1u);
  const pid_t pid = teacher->pid();
  const auto start = Clock::now();
  teacher.reset();
  EXPECT_LT(SecondsSince(start), 10);  // it exits at end of input: no waiting for the kill
  EXPECT_TRUE(IsReaped(pid));
}

TEST_F(ExternalTeacherTest, DestructorKillsATeacherThatIgnoresEndOfInput) {
  ExternalTeacherOptions o = Options(InlinePython(kHelloPy + "time.sleep(60)\n"));
  o.shutdown_timeout_s = 0.5;
  auto teacher = StartOrDie(o);
  ASSERT_TRUE(teacher);
  const pid_t pid = teacher->pid();
  const auto start = Clock::now();
  teacher.reset();
  const double seconds = SecondsSince(start);
  EXPECT_GE(seconds, 0.45);
  EXPECT_LT(seconds, 10);
  EXPECT_TRUE(IsReaped(pid));
}

}  // namespace
}  // namespace giftprep::testing

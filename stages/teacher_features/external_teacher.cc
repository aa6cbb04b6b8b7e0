#include "stages/teacher_features/external_teacher.h"

#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>

#include "pipeline/half.h"
#include "pipeline/tensor_file.h"

extern char** environ;  // NOLINT(readability-redundant-declaration): POSIX declares it nowhere

namespace giftprep::teacher_features {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The protocol's tensors are little-endian; payloads are copied to and from memory as they are.
static_assert(std::endian::native == std::endian::little, "giftprep-teacher/1 needs little-endian");

constexpr size_t kMaxLineBytes = size_t{1} << 20;  // a JSON header longer than this is garbage
constexpr size_t kStderrTailBytes = 4096;
constexpr size_t kStderrTailLines = 12;
constexpr int64_t kMaxGridSide = 4096;
constexpr int64_t kMaxDim = int64_t{1} << 20;
// The most feature values one view of one frame may have (Hg * Wg * dim): 2^25, 128 MiB of F32,
// about twelve times VGGT's 37 x 37 x 2048. The client sizes each reply's buffer from the hello, so
// the sides and dim, each within its own bound, must not multiply into gigabytes.
constexpr int64_t kMaxFeatureValuesPerView = int64_t{1} << 25;

Status TeacherFailed(std::string message) { return {StatusCode::kStageFailed, std::move(message)}; }

size_t DtypeSize(const std::string& dtype) {
  if (dtype == "U8") return 1;
  if (dtype == "U16" || dtype == "F16") return 2;
  if (dtype == "F32") return 4;
  return 0;
}

std::string SecondsText(double seconds) {
  std::ostringstream s;
  s << seconds;
  return s.str();
}

// Control characters (and so any binary garbage) become '?', so a message stays one line.
std::string Printable(std::string_view text, size_t max_chars) {
  std::string out;
  for (const char c : text.substr(0, max_chars)) {
    const auto u = static_cast<unsigned char>(c);
    out += (u < 0x20 && c != '\t') || u == 0x7f ? '?' : c;
  }
  if (text.size() > max_chars) out += "...";
  return out;
}

std::string CommandText(const std::vector<std::string>& argv) {
  std::string s;
  for (const auto& arg : argv) {
    if (!s.empty()) s += ' ';
    const bool plain = !arg.empty() && arg.find_first_of(" \t'\"\\") == std::string::npos;
    s += plain ? arg : "'" + arg + "'";
  }
  return "'" + Printable(s, 300) + "'";
}

std::string DescribeWaitStatus(int status) {
  if (WIFEXITED(status))
    return "the process exited with status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    const char* name = strsignal(sig);
    return "the process was killed by signal " + std::to_string(sig) + " (" +
           (name ? name : "unknown") + ")";
  }
  return "the process stopped with wait status " + std::to_string(status);
}

// A pipe whose ends are close-on-exec (so the teachers of other workers do not inherit them and
// keep our stdin open) and above 0-2 (so dup2 onto the child's 0-2 cannot clobber one another).
bool MakePipe(int fds[2]) {
  if (pipe2(fds, O_CLOEXEC) != 0) return false;
  for (int i = 0; i < 2; ++i) {
    if (fds[i] > 2) continue;
    const int moved = fcntl(fds[i], F_DUPFD_CLOEXEC, 3);
    close(fds[i]);
    fds[i] = moved;
  }
  if (fds[0] < 0 || fds[1] < 0) {
    for (int i = 0; i < 2; ++i)
      if (fds[i] >= 0) close(fds[i]);
    return false;
  }
  return true;
}

void CloseFd(int& fd) {
  if (fd >= 0) close(fd);
  fd = -1;
}

bool SetNonBlocking(int fd) {
  const int flags = fcntl(fd, F_GETFL);
  return flags >= 0 && fcntl(fd, F_SETFL, flags | O_NONBLOCK) == 0;
}

// Writing to a pipe whose reader is gone raises SIGPIPE, which would kill the whole process.
// Blocked for this thread while we write, so write() reports EPIPE instead; a SIGPIPE our write
// raised is consumed before the mask is restored. Nothing process-wide changes.
class SigpipeSuppressor {
 public:
  SigpipeSuppressor() {
    sigemptyset(&sigpipe_);
    sigaddset(&sigpipe_, SIGPIPE);
    sigset_t pending;
    sigemptyset(&pending);
    sigpending(&pending);
    was_pending_ = sigismember(&pending, SIGPIPE) == 1;
    pthread_sigmask(SIG_BLOCK, &sigpipe_, &old_mask_);
  }
  ~SigpipeSuppressor() {
    if (!was_pending_) {
      sigset_t pending;
      sigemptyset(&pending);
      sigpending(&pending);
      if (sigismember(&pending, SIGPIPE) == 1) {
        const timespec zero{};
        while (sigtimedwait(&sigpipe_, nullptr, &zero) < 0 && errno == EINTR) {
        }
      }
    }
    pthread_sigmask(SIG_SETMASK, &old_mask_, nullptr);
  }
  SigpipeSuppressor(const SigpipeSuppressor&) = delete;
  SigpipeSuppressor& operator=(const SigpipeSuppressor&) = delete;

 private:
  sigset_t sigpipe_{};
  sigset_t old_mask_{};
  bool was_pending_ = false;
};

std::vector<std::string> ChildEnvironment() {
  const std::string key = "GIFTPREP_TEACHER_PROTOCOL=";
  std::vector<std::string> env;
  for (char** e = environ; e && *e; ++e) {
    if (std::string_view(*e).starts_with(key)) continue;
    env.emplace_back(*e);
  }
  env.push_back(key + std::string(kTeacherProtocol));
  return env;
}

std::string JsonText(const json& j, const char* key) {
  return j.contains(key) ? Printable(j[key].dump(), 80) : "nothing";
}

}  // namespace

// One entry of a message's `tensors` list.
struct ExternalTeacher::TensorSpec {
  std::string name;
  std::string dtype;
  std::vector<int64_t> shape;
  size_t bytes = 0;
};

namespace {

// Parses and checks a `tensors` list: known dtypes, non-negative dimensions, and `bytes` equal to
// the product of the shape times the dtype size. Returns an error text, empty when fine.
template <typename Spec>
std::string ParseTensorList(const json& header, std::vector<Spec>& specs) {
  specs.clear();
  if (!header.contains("tensors")) return "";
  const json& list = header["tensors"];
  if (!list.is_array()) return "'tensors' is " + Printable(list.dump(), 80) + ", not a list";
  for (size_t i = 0; i < list.size(); ++i) {
    const json& t = list[i];
    const std::string at = "tensors[" + std::to_string(i) + "]";
    if (!t.is_object()) return at + " is not an object";
    Spec spec;
    if (!t.contains("name") || !t["name"].is_string()) return at + " has no string 'name'";
    spec.name = t["name"].get<std::string>();
    const std::string label = at + " '" + Printable(spec.name, 80) + "'";
    if (!t.contains("dtype") || !t["dtype"].is_string()) return label + " has no string 'dtype'";
    spec.dtype = t["dtype"].get<std::string>();
    const size_t item = DtypeSize(spec.dtype);
    if (item == 0)
      return label + " has dtype '" + Printable(spec.dtype, 20) + "', not one of U8, U16, F16, F32";
    if (!t.contains("shape") || !t["shape"].is_array()) return label + " has no 'shape' list";
    // Dimensions are capped so the byte count cannot overflow (2^40 bytes in all at most).
    uint64_t count = 1;
    for (const json& d : t["shape"]) {
      if (!d.is_number_integer() || d.get<int64_t>() < 0 || d.get<int64_t>() > (int64_t{1} << 40))
        return label + " has shape " + Printable(t["shape"].dump(), 80) +
               ": dimensions must be non-negative integers";
      spec.shape.push_back(d.get<int64_t>());
      count *= static_cast<uint64_t>(spec.shape.back());
      if (count > (uint64_t{1} << 40)) return label + " is larger than 2^40 elements";
    }
    const uint64_t expected = count * item;
    if (!t.contains("bytes") || !t["bytes"].is_number_unsigned() ||
        t["bytes"].get<uint64_t>() != expected)
      return label + " says bytes = " + JsonText(t, "bytes") + " but shape " +
             ShapeString(spec.shape) + " of " + spec.dtype + " is " + std::to_string(expected) +
             " bytes";
    spec.bytes = static_cast<size_t>(expected);
    specs.push_back(std::move(spec));
  }
  return "";
}

// The features / valid tensors of a features reply, with the dtypes and the shapes the hello
// announced. Returns an error text, empty when fine.
template <typename Spec>
std::string FindReplyTensors(const std::vector<Spec>& specs,
                             const std::vector<int64_t>& features_shape,
                             const std::vector<int64_t>& valid_shape, const Spec*& features,
                             const Spec*& valid) {
  features = nullptr;
  valid = nullptr;
  for (const Spec& spec : specs) {
    const Spec** slot = spec.name == "features" ? &features
                        : spec.name == "valid"  ? &valid
                                                : nullptr;
    if (slot == nullptr)
      return "unexpected tensor '" + Printable(spec.name, 80) +
             "' in the reply (a reply carries 'features' and optionally 'valid')";
    if (*slot != nullptr) return "the reply has two '" + spec.name + "' tensors";
    *slot = &spec;
  }
  if (features == nullptr) return "the features reply has no 'features' tensor";
  if (features->dtype != "F32" && features->dtype != "F16")
    return "wrong dtype: 'features' is " + features->dtype + ", expected F32 or F16";
  if (features->shape != features_shape)
    return "wrong shape: 'features' is " + ShapeString(features->shape) + ", expected " +
           ShapeString(features_shape) + " (views, the announced grid, dim)";
  if (valid != nullptr && valid->dtype != "U8")
    return "wrong dtype: 'valid' is " + valid->dtype + ", expected U8";
  if (valid != nullptr && valid->shape != valid_shape)
    return "wrong shape: 'valid' is " + ShapeString(valid->shape) + ", expected " +
           ShapeString(valid_shape);
  return "";
}

// The first non-finite feature ([views, gh, gw, dim]) and the first validity flag that is not
// 0 or 1, named by view, patch and channel. Returns an error text, empty when fine.
std::string CheckReplyValues(const std::vector<float>& features, const std::vector<uint8_t>& valid,
                             const TeacherDescription& d, const std::vector<TeacherView>& views) {
  const auto dim = static_cast<size_t>(d.dim);
  const auto gw = static_cast<size_t>(d.grid_width);
  const auto gh = static_cast<size_t>(d.grid_height);
  size_t non_finite = 0;
  size_t first_bad = 0;
  for (size_t i = 0; i < features.size(); ++i) {
    if (!std::isfinite(features[i]) && non_finite++ == 0) first_bad = i;
  }
  if (non_finite > 0) {
    const size_t view = first_bad / dim / gw / gh;
    return std::string(std::isnan(features[first_bad]) ? "NaN" : "Inf") + " in features: view " +
           std::to_string(view) + " ('" + views[view].name + "'), patch row " +
           std::to_string((first_bad / dim / gw) % gh) + ", col " +
           std::to_string((first_bad / dim) % gw) + ", channel " + std::to_string(first_bad % dim) +
           " (" + std::to_string(non_finite) + " non-finite values in all)";
  }
  for (size_t i = 0; i < valid.size(); ++i) {
    if (valid[i] > 1) {
      return "'valid' is " + std::to_string(valid[i]) + " at view " + std::to_string(i / gw / gh) +
             ", patch row " + std::to_string((i / gw) % gh) + ", col " + std::to_string(i % gw) +
             "; it must be 0 or 1";
    }
  }
  return "";
}

}  // namespace

Status ExternalTeacherOptions::Validate() const {
  const std::string field = "teacher_features.external.";
  if (command.empty())
    return InvalidInput(field +
                        "command: is empty; it must list the teacher's argv, e.g. [python3, "
                        "/opt/giftprep/tools/teachers/vggt_teacher.py]");
  if (command[0].empty())
    return InvalidInput(field + "command[0]: is empty; it must name the program to run");
  for (size_t i = 0; i < command.size(); ++i) {
    if (command[i].find('\0') != std::string::npos)
      return InvalidInput(field + "command[" + std::to_string(i) +
                          "]: contains a NUL character, which no argument can hold");
  }
  const std::pair<const char*, double> timeouts[] = {{"startup_timeout_s", startup_timeout_s},
                                                     {"frame_timeout_s", frame_timeout_s},
                                                     {"shutdown_timeout_s", shutdown_timeout_s}};
  for (const auto& [name, value] : timeouts) {
    if (!(value > 0) || value > kMaxTimeoutS)
      return InvalidInput(field + name + ": " + SecondsText(value) +
                          " is not allowed; it must be a positive number of seconds (at most 1e9)");
  }
  return Status::Ok();
}

StatusOr<std::unique_ptr<ExternalTeacher>> ExternalTeacher::Start(
    const ExternalTeacherOptions& options) {
  GP_RETURN_IF_ERROR(options.Validate());
  const std::string command = CommandText(options.command);
  if (!options.working_dir.empty()) {
    std::error_code ec;
    if (!fs::is_directory(options.working_dir, ec))
      return InvalidInput("teacher_features.external.working_dir: '" +
                          options.working_dir.string() + "' is not a folder (starting teacher " +
                          command + ")");
  }

  int in[2] = {-1, -1};
  int out[2] = {-1, -1};
  int err[2] = {-1, -1};
  if (!MakePipe(in) || !MakePipe(out) || !MakePipe(err)) {
    const int e = errno;
    for (int* p : {in, out, err}) {
      CloseFd(p[0]);
      CloseFd(p[1]);
    }
    return IoError("cannot create pipes for teacher " + command + ": " + std::strerror(e));
  }

  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, in[0], 0);
  posix_spawn_file_actions_adddup2(&actions, out[1], 1);
  posix_spawn_file_actions_adddup2(&actions, err[1], 2);
  if (!options.working_dir.empty())
    posix_spawn_file_actions_addchdir_np(&actions, options.working_dir.c_str());
  // The child starts with default signal handling and nothing blocked, whatever this process
  // set up (we may ignore or block SIGPIPE; the teacher should see it as any program does).
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t defaults;
  sigemptyset(&defaults);
  sigaddset(&defaults, SIGPIPE);
  posix_spawnattr_setsigdefault(&attr, &defaults);
  sigset_t empty;
  sigemptyset(&empty);
  posix_spawnattr_setsigmask(&attr, &empty);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGDEF | POSIX_SPAWN_SETSIGMASK);

  std::vector<char*> argv;
  for (const auto& a : options.command) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const std::vector<std::string> env = ChildEnvironment();
  std::vector<char*> envp;
  for (const auto& e : env) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);

  pid_t pid = -1;
  // glibc reports a failed chdir or exec here (and reaps the child that failed).
  const int spawn_error = posix_spawnp(&pid, argv[0], &actions, &attr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  CloseFd(in[0]);
  CloseFd(out[1]);
  CloseFd(err[1]);
  if (spawn_error != 0) {
    CloseFd(in[1]);
    CloseFd(out[0]);
    CloseFd(err[0]);
    const std::string message = "teacher_features.external.command: cannot start " + command +
                                ": " + std::strerror(spawn_error);
    if (spawn_error == ENOENT || spawn_error == EACCES || spawn_error == ENOTDIR ||
        spawn_error == ENOEXEC)
      return InvalidInput(message);
    return IoError(message);
  }
  std::unique_ptr<ExternalTeacher> teacher(
      new ExternalTeacher(options, pid, in[1], out[0], err[0]));
  if (!SetNonBlocking(in[1]) || !SetNonBlocking(out[0]) || !SetNonBlocking(err[0]))
    return teacher->Fail("teacher " + command,
                         std::string("cannot set up its pipes: ") + std::strerror(errno));
  GP_RETURN_IF_ERROR(teacher->ReadHello());
  return teacher;
}

ExternalTeacher::ExternalTeacher(ExternalTeacherOptions options, pid_t pid, int stdin_fd,
                                 int stdout_fd, int stderr_fd)
    : options_(std::move(options)),
      command_text_(CommandText(options_.command)),
      pid_(pid),
      stdin_fd_(stdin_fd),
      stdout_fd_(stdout_fd),
      stderr_fd_(stderr_fd) {}

ExternalTeacher::~ExternalTeacher() {
  CloseFd(stdin_fd_);  // end of input: the teacher should exit 0
  if (!reaped_) WaitForExit(options_.shutdown_timeout_s);
  if (!reaped_) KillAndReap();
  CloseFds();
}

Status ExternalTeacher::ReadHello() {
  const std::string where = "teacher " + command_text_;
  const std::string expected = std::string("expected {\"type\": \"hello\", \"protocol\": \"") +
                               std::string(kTeacherProtocol) +
                               "\", \"teacher_id\", \"grid\": [Hg, Wg], \"dim\", \"inputs\"}";
  const auto deadline =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(options_.startup_timeout_s));
  std::string line;
  const IoResult r = ReadLine(line, deadline);
  switch (r.outcome) {
    case IoOutcome::kOk:
      break;
    case IoOutcome::kTimeout:
      return Fail(where,
                  "no hello within " + SecondsText(options_.startup_timeout_s) +
                      " s (teacher_features.external.startup_timeout_s)",
                  r.outcome);
    case IoOutcome::kClosed:
      return Fail(where, "it closed its stdout before sending its hello", r.outcome);
    case IoOutcome::kError:
      return Fail(where, r.error == EMSGSIZE
                             ? "its first line is over 1 MiB long; " + expected
                             : std::string("reading its stdout failed: ") + std::strerror(r.error));
  }
  json hello;
  try {
    hello = json::parse(line);
  } catch (const json::exception&) {
    return Fail(where, "its first line is not JSON ('" + Printable(line, 200) + "'); " + expected,
                IoOutcome::kError, StatusCode::kInvalidInput);
  }
  auto bad = [&](const std::string& what) {
    return Fail(where, "bad hello " + Printable(line, 300) + ": " + what, IoOutcome::kError,
                StatusCode::kInvalidInput);
  };
  if (!hello.is_object() || hello.value("type", json()) != "hello")
    return bad("not a hello message; " + expected);
  if (hello.value("protocol", json()) != std::string(kTeacherProtocol))
    return bad("protocol " + JsonText(hello, "protocol") + ", expected \"" +
               std::string(kTeacherProtocol) + "\"");
  if (!hello.contains("teacher_id") || !hello["teacher_id"].is_string() ||
      hello["teacher_id"].get<std::string>().empty())
    return bad("'teacher_id' must be a non-empty string");
  const json grid = hello.value("grid", json());
  auto side_ok = [](const json& v) {
    return v.is_number_integer() && v.get<int64_t>() > 0 && v.get<int64_t>() <= kMaxGridSide;
  };
  if (!grid.is_array() || grid.size() != 2 || !side_ok(grid[0]) || !side_ok(grid[1]))
    return bad("'grid' is " + JsonText(hello, "grid") + ", expected [Hg, Wg] with integers in 1.." +
               std::to_string(kMaxGridSide));
  const json dim = hello.value("dim", json());
  if (!dim.is_number_integer() || dim.get<int64_t>() <= 0 || dim.get<int64_t>() > kMaxDim)
    return bad("'dim' is " + JsonText(hello, "dim") + ", expected an integer in 1.." +
               std::to_string(kMaxDim));
  const int64_t per_view = grid[0].get<int64_t>() * grid[1].get<int64_t>() * dim.get<int64_t>();
  if (per_view > kMaxFeatureValuesPerView)
    return bad("'grid' " + JsonText(hello, "grid") + " times 'dim' " + JsonText(hello, "dim") +
               " is " + std::to_string(per_view) + " feature values per view, more than the " +
               std::to_string(kMaxFeatureValuesPerView) + " a reply may carry");
  const json inputs = hello.value("inputs", json());
  bool has_rgb = false;
  bool has_depth = false;
  if (inputs.is_array()) {
    for (const json& input : inputs) {
      if (input == "rgb") {
        has_rgb = true;
      } else if (input == "depth") {
        has_depth = true;
      } else {
        return bad("'inputs' has " + Printable(input.dump(), 40) +
                   "; the inputs a teacher can ask for are \"rgb\" and \"depth\"");
      }
    }
  }
  if (!has_rgb)
    return bad("'inputs' is " + JsonText(hello, "inputs") +
               ", expected [\"rgb\"] or [\"rgb\", \"depth\"]");
  if (hello.contains("tensors") && !(hello["tensors"].is_array() && hello["tensors"].empty()))
    return bad("a hello carries no tensors");
  description_.teacher_id = hello["teacher_id"].get<std::string>();
  description_.grid_height = grid[0].get<int64_t>();
  description_.grid_width = grid[1].get<int64_t>();
  description_.dim = dim.get<int64_t>();
  description_.needs_depth = has_depth;
  return Status::Ok();
}

std::string ExternalTeacher::Where(const std::string& episode_id, int64_t frame) const {
  std::string where = "episode " + Printable(episode_id, 300);
  if (frame >= 0) where += ", frame " + std::to_string(frame);
  return where + ": external teacher '" + Printable(description_.teacher_id, 200) + "'";
}

Status ExternalTeacher::BeginEpisode(const std::string& episode_id, int64_t frames,
                                     const std::vector<TeacherView>& views) {
  const std::string where = Where(episode_id, -1);
  if (!usable_) return TeacherFailed(where + ": the process failed earlier; start a new teacher");
  if (views.empty()) return InvalidInput(where + ": an episode needs at least one view");
  json view_list = json::array();
  std::vector<ViewShape> shapes;
  for (const TeacherView& v : views) {
    if (v.name.empty() || v.height <= 0 || v.width <= 0)
      return InvalidInput(where + ": view '" + v.name + "' is " + std::to_string(v.height) + "x" +
                          std::to_string(v.width) + "; a view needs a name and a positive size");
    const auto& k = v.intrinsics;
    view_list.push_back({{"name", v.name},
                         {"height", v.height},
                         {"width", v.width},
                         {"K", {{k[0], k[1], k[2]}, {k[3], k[4], k[5]}, {k[6], k[7], k[8]}}}});
    shapes.push_back({v.name, v.height, v.width});
  }
  const json message = {
      {"type", "episode"}, {"episode_id", episode_id}, {"frames", frames}, {"views", view_list}};
  const std::string line = message.dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(options_.frame_timeout_s));
  const IoResult r = WriteAll({{line.data(), line.size()}}, deadline);
  if (r.outcome == IoOutcome::kTimeout)
    return Fail(where,
                "could not send the episode message within " +
                    SecondsText(options_.frame_timeout_s) +
                    " s (the teacher is not reading its stdin)",
                r.outcome);
  if (r.outcome == IoOutcome::kClosed)
    return Fail(where, "could not send the episode message: the teacher closed its stdin",
                r.outcome);
  if (r.outcome == IoOutcome::kError)
    return Fail(where,
                std::string("could not send the episode message: ") + std::strerror(r.error));
  episode_id_ = episode_id;
  episode_views_ = std::move(shapes);
  return Status::Ok();
}

Status ExternalTeacher::Infer(const TeacherFrame& frame, TeacherOutput& out) {
  const std::string where = Where(frame.episode_id, frame.frame);
  if (!usable_) return TeacherFailed(where + ": the process failed earlier; start a new teacher");
  if (frame.episode_id != episode_id_)
    return Internal(where +
                    ": Infer before BeginEpisode for this episode (the episode begun last is '" +
                    Printable(episode_id_, 300) + "')");
  if (frame.views.size() != episode_views_.size())
    return InvalidInput(where + ": the frame has " + std::to_string(frame.views.size()) +
                        " views, the episode began with " + std::to_string(episode_views_.size()));

  // Header and payload segments (the images are sent from the caller's memory, not copied).
  json tensors = json::array();
  std::vector<std::pair<const void*, size_t>> segments;
  segments.emplace_back(nullptr, 0);  // the header line, filled in below
  for (size_t i = 0; i < frame.views.size(); ++i) {
    const TeacherView& v = frame.views[i];
    const ViewShape& shape = episode_views_[i];
    if (v.name != shape.name || v.height != shape.height || v.width != shape.width)
      return InvalidInput(where + ": view " + std::to_string(i) + " is '" + v.name + "' " +
                          std::to_string(v.height) + "x" + std::to_string(v.width) +
                          ", the episode began with '" + shape.name + "' " +
                          std::to_string(shape.height) + "x" + std::to_string(shape.width));
    if (v.rgb == nullptr) return InvalidInput(where + ": view '" + v.name + "' has no RGB image");
    if (description_.needs_depth && v.depth == nullptr)
      return InvalidInput(where + ": the teacher asks for depth but view '" + v.name +
                          "' has none");
    const auto pixels = static_cast<size_t>(v.height) * static_cast<size_t>(v.width);
    tensors.push_back({{"name", v.name + "/rgb"},
                       {"dtype", "U8"},
                       {"shape", {v.height, v.width, 3}},
                       {"bytes", pixels * 3}});
    segments.emplace_back(v.rgb, pixels * 3);
    if (description_.needs_depth) {
      tensors.push_back({{"name", v.name + "/depth"},
                         {"dtype", "F32"},
                         {"shape", {v.height, v.width}},
                         {"bytes", pixels * sizeof(float)}});
      segments.emplace_back(v.depth, pixels * sizeof(float));
    }
  }
  const json header = {{"type", "frame"},
                       {"episode_id", frame.episode_id},
                       {"frame", frame.frame},
                       {"source_frame", frame.source_frame},
                       {"tensors", tensors}};
  const std::string line = header.dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
  segments[0] = {line.data(), line.size()};

  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(options_.frame_timeout_s));
  const IoResult r = WriteAll(segments, deadline);
  if (r.outcome == IoOutcome::kTimeout)
    return Fail(where,
                "could not send the frame within " + SecondsText(options_.frame_timeout_s) +
                    " s (teacher_features.external.frame_timeout_s; the teacher is not "
                    "reading its stdin)",
                r.outcome);
  if (r.outcome == IoOutcome::kClosed)
    return Fail(where, "could not send the frame: the teacher closed its stdin", r.outcome);
  if (r.outcome == IoOutcome::kError)
    return Fail(where, std::string("could not send the frame: ") + std::strerror(r.error));
  return ReadReply(frame, deadline, out);
}

Status ExternalTeacher::ReadReplyHeader(const TeacherFrame& frame, Clock::time_point deadline,
                                        std::vector<TensorSpec>& specs) {
  const std::string where = Where(frame.episode_id, frame.frame);
  std::string line;
  const IoResult r = ReadLine(line, deadline);
  switch (r.outcome) {
    case IoOutcome::kOk:
      break;
    case IoOutcome::kTimeout:
      return Fail(where, "no reply within " + TimeoutText(), r.outcome);
    case IoOutcome::kClosed:
      return Fail(where, "the teacher closed its stdout instead of replying", r.outcome);
    case IoOutcome::kError:
      return Fail(where,
                  r.error == EMSGSIZE
                      ? std::string("malformed reply: a line of over 1 MiB without a newline")
                      : std::string("reading the reply failed: ") + std::strerror(r.error));
  }
  json reply;
  try {
    reply = json::parse(line);
  } catch (const json::exception& e) {
    return Fail(where, "malformed reply: the line '" + Printable(line, 200) + "' is not JSON (" +
                           Printable(e.what(), 200) + ")");
  }
  if (!reply.is_object())
    return Fail(where, "malformed reply: '" + Printable(line, 200) + "' is not a JSON object");
  const json type = reply.value("type", json());
  if (type != "features" && type != "error")
    return Fail(where, "expected a features or error reply, got type " + JsonText(reply, "type"));
  if (!reply.contains("frame"))
    return Fail(where, "wrong frame: the " + type.get<std::string>() +
                           " reply has no 'frame', expected frame " + std::to_string(frame.frame));
  if (!reply["frame"].is_number_integer() || reply["frame"].get<int64_t>() != frame.frame)
    return Fail(where, "wrong frame: the " + type.get<std::string>() + " reply is for frame " +
                           JsonText(reply, "frame") + ", expected frame " +
                           std::to_string(frame.frame));
  if (const std::string error = ParseTensorList(reply, specs); !error.empty())
    return Fail(where, "malformed reply: " + error);
  if (type == "error") {
    if (!specs.empty()) return Fail(where, "malformed reply: an error reply carries no tensors");
    const json message = reply.value("message", json());
    // The process stays in use: the teacher failed this frame deliberately and is in sync.
    return TeacherFailed(
        where + ": the teacher replied with an error: " +
        (message.is_string() ? Printable(message.get<std::string>(), 2000) : "(no message)"));
  }
  return Status::Ok();
}

Status ExternalTeacher::ReadReplyPayload(const std::string& where,
                                         const std::vector<TensorSpec>& specs,
                                         const TensorSpec& features, Clock::time_point deadline,
                                         TeacherOutput& out, std::vector<uint8_t>& valid_bytes) {
  // In list order.
  const size_t feature_count = features.bytes / DtypeSize(features.dtype);
  out.features.resize(feature_count);
  std::vector<uint16_t> halves;
  for (const TensorSpec& spec : specs) {
    uint8_t* dst = nullptr;
    if (&spec == &features && spec.dtype == "F32") {
      dst = reinterpret_cast<uint8_t*>(out.features.data());
    } else if (&spec == &features) {
      halves.resize(feature_count);
      dst = reinterpret_cast<uint8_t*>(halves.data());
    } else {
      valid_bytes.resize(spec.bytes);
      dst = valid_bytes.data();
    }
    size_t got = 0;
    const IoResult pr = ReadExact(dst, spec.bytes, deadline, got);
    const std::string progress = std::to_string(got) + " of the " + std::to_string(spec.bytes) +
                                 " bytes of '" + spec.name + "'";
    if (pr.outcome == IoOutcome::kTimeout)
      return Fail(where, "no complete reply within " + TimeoutText() + ": got " + progress,
                  pr.outcome);
    if (pr.outcome == IoOutcome::kClosed)
      return Fail(where, "short payload: got " + progress + " before the teacher closed its stdout",
                  pr.outcome);
    if (pr.outcome == IoOutcome::kError)
      return Fail(where, std::string("reading the payload failed: ") + std::strerror(pr.error));
  }
  if (!halves.empty()) HalvesToFloats(halves.data(), out.features.data(), feature_count);
  return Status::Ok();
}

Status ExternalTeacher::ReadReply(const TeacherFrame& frame, Clock::time_point deadline,
                                  TeacherOutput& out) {
  std::vector<TensorSpec> specs;
  GP_RETURN_IF_ERROR(ReadReplyHeader(frame, deadline, specs));
  const std::string where = Where(frame.episode_id, frame.frame);
  const auto views = static_cast<int64_t>(frame.views.size());
  const TeacherDescription& d = description_;
  const TensorSpec* features = nullptr;
  const TensorSpec* valid = nullptr;
  if (const std::string error =
          FindReplyTensors(specs, {views, d.grid_height, d.grid_width, d.dim},
                           {views, d.grid_height, d.grid_width}, features, valid);
      !error.empty()) {
    return Fail(where, error);
  }
  std::vector<uint8_t> valid_bytes;
  GP_RETURN_IF_ERROR(ReadReplyPayload(where, specs, *features, deadline, out, valid_bytes));
  if (const std::string error = CheckReplyValues(out.features, valid_bytes, d, frame.views);
      !error.empty()) {
    return Fail(where, error);
  }
  if (valid != nullptr) {
    out.valid = std::move(valid_bytes);
  } else {
    out.valid.assign(static_cast<size_t>(views * d.grid_height * d.grid_width), 1);
  }
  return Status::Ok();
}

std::string ExternalTeacher::TimeoutText() const {
  return SecondsText(options_.frame_timeout_s) + " s (teacher_features.external.frame_timeout_s)";
}

// ---- I/O -----------------------------------------------------------------------------------

ExternalTeacher::IoResult ExternalTeacher::WriteAll(
    const std::vector<std::pair<const void*, size_t>>& segments, Clock::time_point deadline) {
  if (stdin_fd_ < 0) return {IoOutcome::kClosed, EPIPE};
  const SigpipeSuppressor no_sigpipe;
  for (const auto& [data, size] : segments) {
    const auto* p = static_cast<const uint8_t*>(data);
    size_t left = size;
    while (left > 0) {
      const ssize_t n = write(stdin_fd_, p, std::min(left, size_t{1} << 20));
      if (n > 0) {
        p += n;
        left -= static_cast<size_t>(n);
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && errno == EPIPE) return {IoOutcome::kClosed, EPIPE};
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK) return {IoOutcome::kError, errno};
      // Full pipe: wait until the teacher reads (draining its stderr meanwhile).
      while (true) {
        const auto now = Clock::now();
        if (now >= deadline) return {IoOutcome::kTimeout, 0};
        pollfd fds[2] = {{stdin_fd_, POLLOUT, 0}, {stderr_fd_, POLLIN, 0}};
        const auto wait_ms = std::chrono::ceil<std::chrono::milliseconds>(deadline - now).count();
        const int ready = poll(fds, stderr_fd_ >= 0 ? 2 : 1,
                               static_cast<int>(std::min<int64_t>(wait_ms, INT_MAX)));
        if (ready < 0 && errno != EINTR) return {IoOutcome::kError, errno};
        if (ready > 0 && fds[1].revents != 0) DrainStderr();
        if (ready > 0 && fds[0].revents != 0) break;  // writable, or an error write() will report
      }
    }
  }
  return {};
}

ExternalTeacher::IoResult ExternalTeacher::FillReadBuffer(Clock::time_point deadline) {
  if (stdout_fd_ < 0) return {IoOutcome::kClosed, 0};
  char chunk[65536];
  while (true) {
    const ssize_t n = read(stdout_fd_, chunk, sizeof(chunk));
    if (n > 0) {
      read_buffer_.append(chunk, static_cast<size_t>(n));
      return {};
    }
    if (n == 0) return {IoOutcome::kClosed, 0};
    if (errno == EINTR) continue;
    if (errno != EAGAIN && errno != EWOULDBLOCK) return {IoOutcome::kError, errno};
    while (true) {
      const auto now = Clock::now();
      if (now >= deadline) return {IoOutcome::kTimeout, 0};
      pollfd fds[2] = {{stdout_fd_, POLLIN, 0}, {stderr_fd_, POLLIN, 0}};
      const auto wait_ms = std::chrono::ceil<std::chrono::milliseconds>(deadline - now).count();
      const int ready =
          poll(fds, stderr_fd_ >= 0 ? 2 : 1, static_cast<int>(std::min<int64_t>(wait_ms, INT_MAX)));
      if (ready < 0 && errno != EINTR) return {IoOutcome::kError, errno};
      if (ready > 0 && fds[1].revents != 0) DrainStderr();
      if (ready > 0 && fds[0].revents != 0) break;  // data, or EOF / error read() will report
    }
  }
}

ExternalTeacher::IoResult ExternalTeacher::ReadLine(std::string& line, Clock::time_point deadline) {
  while (true) {
    const size_t newline = read_buffer_.find('\n', read_pos_);
    if (newline != std::string::npos) {
      line.assign(read_buffer_, read_pos_, newline - read_pos_);
      read_pos_ = newline + 1;
      if (read_pos_ == read_buffer_.size()) {
        read_buffer_.clear();
        read_pos_ = 0;
      }
      return {};
    }
    if (read_buffer_.size() - read_pos_ > kMaxLineBytes) return {IoOutcome::kError, EMSGSIZE};
    if (read_pos_ > 0) {
      read_buffer_.erase(0, read_pos_);
      read_pos_ = 0;
    }
    const IoResult r = FillReadBuffer(deadline);
    if (r.outcome != IoOutcome::kOk) return r;
  }
}

ExternalTeacher::IoResult ExternalTeacher::ReadExact(uint8_t* dst, size_t n,
                                                     Clock::time_point deadline, size_t& got) {
  got = std::min(n, read_buffer_.size() - read_pos_);
  std::memcpy(dst, read_buffer_.data() + read_pos_, got);
  read_pos_ += got;
  if (read_pos_ == read_buffer_.size()) {
    read_buffer_.clear();
    read_pos_ = 0;
  }
  // The rest goes straight into `dst`, never further than its end.
  while (got < n) {
    const ssize_t r = read(stdout_fd_, dst + got, n - got);
    if (r > 0) {
      got += static_cast<size_t>(r);
      continue;
    }
    if (r == 0) return {IoOutcome::kClosed, 0};
    if (errno == EINTR) continue;
    if (errno != EAGAIN && errno != EWOULDBLOCK) return {IoOutcome::kError, errno};
    const auto now = Clock::now();
    if (now >= deadline) return {IoOutcome::kTimeout, 0};
    pollfd fds[2] = {{stdout_fd_, POLLIN, 0}, {stderr_fd_, POLLIN, 0}};
    const auto wait_ms = std::chrono::ceil<std::chrono::milliseconds>(deadline - now).count();
    const int ready =
        poll(fds, stderr_fd_ >= 0 ? 2 : 1, static_cast<int>(std::min<int64_t>(wait_ms, INT_MAX)));
    if (ready < 0 && errno != EINTR) return {IoOutcome::kError, errno};
    if (ready > 0 && fds[1].revents != 0) DrainStderr();
  }
  return {};
}

void ExternalTeacher::DrainStderr() {
  char chunk[4096];
  while (stderr_fd_ >= 0) {
    const ssize_t n = read(stderr_fd_, chunk, sizeof(chunk));
    if (n > 0) {
      stderr_tail_.append(chunk, static_cast<size_t>(n));
      if (stderr_tail_.size() > kStderrTailBytes) {
        stderr_tail_.erase(0, stderr_tail_.size() - kStderrTailBytes);
        stderr_truncated_ = true;
      }
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;
    CloseFd(stderr_fd_);  // EOF or a broken pipe: nothing more will come
  }
}

std::string ExternalTeacher::StderrTail() const {
  std::string_view text = stderr_tail_;
  if (stderr_truncated_) {
    const size_t newline = text.find('\n');  // drop the line cut in the middle
    text = newline == std::string_view::npos ? std::string_view() : text.substr(newline + 1);
  }
  std::vector<std::string_view> lines;
  while (!text.empty()) {
    const size_t newline = text.find('\n');
    std::string_view current = text.substr(0, newline);
    text = newline == std::string_view::npos ? std::string_view() : text.substr(newline + 1);
    while (!current.empty() && (current.back() == '\r' || current.back() == ' '))
      current.remove_suffix(1);
    if (!current.empty()) lines.push_back(current);
  }
  const size_t first = lines.size() > kStderrTailLines ? lines.size() - kStderrTailLines : 0;
  std::string out;
  for (size_t i = first; i < lines.size(); ++i) {
    if (!out.empty()) out += " | ";
    out += Printable(lines[i], kStderrTailBytes);
  }
  return out;
}

// ---- process control --------------------------------------------------------------------------

bool ExternalTeacher::TryReap() {
  if (reaped_) return true;
  int status = 0;
  const pid_t r = waitpid(pid_, &status, WNOHANG);
  if (r == pid_) {
    wait_status_ = status;
    reaped_ = true;
  } else if (r < 0 && errno == ECHILD) {
    reaped_ = true;  // reaped elsewhere (SIGCHLD ignored): the status is unknown
    wait_status_ = -1;
  }
  if (reaped_) pid_ = -1;
  return reaped_;
}

void ExternalTeacher::WaitForExit(double seconds) {
  const auto deadline =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(
                         std::chrono::duration<double>(std::min(seconds, kMaxTimeoutS)));
  // No portable "child exited" fd: poll stderr (kept drained, so the teacher cannot block on
  // it while exiting) in short steps and check the child between them.
  while (!TryReap()) {
    const auto now = Clock::now();
    if (now >= deadline) return;
    const auto step = std::min<Clock::duration>(deadline - now, std::chrono::milliseconds(10));
    pollfd fd = {stderr_fd_, POLLIN, 0};
    const int ready =
        poll(&fd, stderr_fd_ >= 0 ? 1 : 0,
             static_cast<int>(std::chrono::ceil<std::chrono::milliseconds>(step).count()));
    if (ready > 0) DrainStderr();
  }
  DrainStderr();
}

void ExternalTeacher::KillAndReap() {
  if (reaped_) return;
  kill(pid_, SIGKILL);
  int status = 0;
  pid_t r = -1;
  while ((r = waitpid(pid_, &status, 0)) < 0 && errno == EINTR) {
  }
  wait_status_ = r == pid_ ? status : -1;
  reaped_ = true;
  pid_ = -1;
  DrainStderr();
}

void ExternalTeacher::CloseFds() {
  CloseFd(stdin_fd_);
  CloseFd(stdout_fd_);
  CloseFd(stderr_fd_);
}

std::string ExternalTeacher::ProcessFate(IoOutcome outcome) {
  DrainStderr();
  if (!TryReap()) {
    // The teacher closed a pipe: it is probably exiting; give it the shutdown time to do so,
    // so that we can report its exit status. Anything else: kill it now.
    if (outcome == IoOutcome::kClosed) {
      CloseFd(stdin_fd_);
      WaitForExit(options_.shutdown_timeout_s);
    }
    if (!reaped_) {
      KillAndReap();
      return outcome == IoOutcome::kClosed
                 ? "the process closed its pipe but kept running, and was killed"
                 : "the process was killed";
    }
  }
  DrainStderr();
  if (wait_status_ == -1) return "the process has exited";
  return DescribeWaitStatus(wait_status_);
}

Status ExternalTeacher::Fail(const std::string& where, const std::string& cause, IoOutcome outcome,
                             StatusCode code) {
  usable_ = false;
  std::string message = where + ": " + cause + "; " + ProcessFate(outcome);
  CloseFds();
  if (const std::string tail = StderrTail(); !tail.empty()) message += "; stderr: " + tail;
  return {code, message};
}

}  // namespace giftprep::teacher_features

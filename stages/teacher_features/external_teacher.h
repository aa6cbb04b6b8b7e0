// The external teacher: a persistent process, started from the configured argv, that
// speaks the giftprep-teacher/1 protocol (schemas/teacher_protocol/README.md) on its stdin and
// stdout. One ExternalTeacher owns one process; it is used by one thread at a time.
//
// Every read and write runs under a deadline (poll), so a teacher that stops answering or stops
// reading cannot hang the stage. stderr is drained whenever we wait on the process and its last
// lines are quoted in error messages. After any failure other than a teacher `error` reply the
// process is killed and reaped at once and usable() turns false: the caller starts a fresh one.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"
#include "stages/teacher_features/teacher.h"

namespace giftprep::teacher_features {

inline constexpr std::string_view kTeacherProtocol = "giftprep-teacher/1";
// The longest timeout accepted: deadlines stay inside steady_clock's range.
inline constexpr double kMaxTimeoutS = 1e9;

// teacher_features.external.* in giftprep.yaml.
struct ExternalTeacherOptions {
  std::vector<std::string> command;   // argv, run without a shell; argv[0] is looked up in PATH
  std::filesystem::path working_dir;  // empty: the current folder
  double startup_timeout_s = 600;     // for the hello (loading a 1B-parameter model takes a while)
  double frame_timeout_s = 300;       // per frame: sending it and receiving the reply
  double shutdown_timeout_s = 5;      // after closing stdin, before SIGKILL

  // Names the field, the value and the rule on failure.
  [[nodiscard]] Status Validate() const;
};

class ExternalTeacher : public Teacher {
 public:
  // Spawns the process and reads its hello. Errors name the command and what was expected.
  static StatusOr<std::unique_ptr<ExternalTeacher>> Start(const ExternalTeacherOptions& options);

  // Closes the teacher's stdin, waits shutdown_timeout_s for it to exit, then SIGKILLs it; the
  // process is always reaped.
  ~ExternalTeacher() override;
  ExternalTeacher(const ExternalTeacher&) = delete;
  ExternalTeacher& operator=(const ExternalTeacher&) = delete;

  const TeacherDescription& Description() const override { return description_; }
  [[nodiscard]] Status BeginEpisode(const std::string& episode_id, int64_t frames,
                                    const std::vector<TeacherView>& views) override;
  [[nodiscard]] Status Infer(const TeacherFrame& frame, TeacherOutput& out) override;

  // False once the process has failed (anything but a teacher `error` reply, or a caller error
  // caught before anything was sent); the process is then already killed and reaped.
  bool usable() const { return usable_; }
  // The child's pid while it runs (tests check that it is reaped); -1 once reaped.
  pid_t pid() const { return pid_; }

 private:
  struct TensorSpec;
  struct ViewShape {
    std::string name;
    int64_t height = 0;
    int64_t width = 0;
  };
  using Clock = std::chrono::steady_clock;
  enum class IoOutcome { kOk, kTimeout, kClosed, kError };
  struct IoResult {
    IoOutcome outcome = IoOutcome::kOk;
    int error = 0;  // errno for kError
  };

  ExternalTeacher(ExternalTeacherOptions options, pid_t pid, int stdin_fd, int stdout_fd,
                  int stderr_fd);

  [[nodiscard]] Status ReadHello();
  [[nodiscard]] Status ReadReply(const TeacherFrame& frame, Clock::time_point deadline,
                                 TeacherOutput& out);
  // The reply's header line (type, frame, tensor list); an error reply is returned as
  // TeacherFailed, the process staying in use.
  [[nodiscard]] Status ReadReplyHeader(const TeacherFrame& frame, Clock::time_point deadline,
                                       std::vector<TensorSpec>& specs);
  // The listed tensors' bytes; F16 features are widened into out.features.
  [[nodiscard]] Status ReadReplyPayload(const std::string& where,
                                        const std::vector<TensorSpec>& specs,
                                        const TensorSpec& features, Clock::time_point deadline,
                                        TeacherOutput& out, std::vector<uint8_t>& valid_bytes);
  std::string TimeoutText() const;  // the frame timeout and the option that sets it

  // Low-level I/O. Every wait also drains stderr into the tail buffer.
  IoResult WriteAll(const std::vector<std::pair<const void*, size_t>>& segments,
                    Clock::time_point deadline);
  IoResult ReadLine(std::string& line, Clock::time_point deadline);
  IoResult ReadExact(uint8_t* dst, size_t n, Clock::time_point deadline, size_t& got);
  IoResult FillReadBuffer(Clock::time_point deadline);
  void DrainStderr();

  // Process control.
  bool TryReap();                    // non-blocking; true once the child is reaped
  void WaitForExit(double seconds);  // reap within `seconds` (draining stderr), else leave it
  void KillAndReap();
  void CloseFds();

  // A failure that ends the process: kills and reaps it, marks the teacher unusable and returns
  // `where`: `cause`, plus what became of the process and the last stderr lines.
  // kTimeout and kError kill it at once; kClosed first gives it shutdown_timeout_s to exit, so
  // that its exit status can be reported.
  [[nodiscard]] Status Fail(const std::string& where, const std::string& cause,
                            IoOutcome outcome = IoOutcome::kError,
                            StatusCode code = StatusCode::kStageFailed);
  std::string Where(const std::string& episode_id, int64_t frame) const;  // frame < 0: none
  std::string ProcessFate(IoOutcome outcome);
  std::string StderrTail() const;

  ExternalTeacherOptions options_;
  std::string command_text_;  // argv for messages
  TeacherDescription description_;
  pid_t pid_ = -1;
  int wait_status_ = 0;
  bool reaped_ = false;
  bool usable_ = true;
  int stdin_fd_ = -1;
  int stdout_fd_ = -1;
  int stderr_fd_ = -1;
  std::string read_buffer_;  // stdout bytes read but not consumed yet
  size_t read_pos_ = 0;
  std::string stderr_tail_;
  bool stderr_truncated_ = false;
  std::string episode_id_;  // the episode BeginEpisode last announced
  std::vector<ViewShape> episode_views_;
};

}  // namespace giftprep::teacher_features

#include "pipeline/isolation.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>

namespace giftprep {
namespace {

// Exit code of a child whose `work` threw: still a normal return for the verdict, told apart
// only for the message's sake.
constexpr int kThrewExitCode = 3;

std::string Describe(int wait_status) {
  if (WIFSIGNALED(wait_status)) {
    const int sig = WTERMSIG(wait_status);
    const char* name = ::sigabbrev_np(sig);
    return std::string("crashed (signal ") + std::to_string(sig) +
           (name ? std::string(" SIG") + name : "") + ")";
  }
  return "exited with code " + std::to_string(WEXITSTATUS(wait_status));
}

}  // namespace

Status RunIsolated(const std::function<void()>& work, const std::string& what,
                   const IsolatedRunOptions& options) {
  const pid_t pid = ::fork();
  if (pid < 0) return IoError(what + ": cannot start a checking process: " + std::strerror(errno));
  if (pid == 0) {
    // Die plainly on a crash: handlers installed by the parent (a sanitizer's, a fuzzer's) would
    // report the child's crash as the parent's.
    for (int sig : {SIGSEGV, SIGBUS, SIGABRT, SIGFPE, SIGILL}) ::signal(sig, SIG_DFL);
    int code = 0;
    try {
      work();
    } catch (...) {
      code = kThrewExitCode;
    }
    // No atexit handlers, no stdio flush: the child shares the parent's open files.
    ::_exit(code);
  }
  using Clock = std::chrono::steady_clock;
  const auto deadline = Clock::now() + std::chrono::duration<double>(options.timeout_s);
  auto pause = std::chrono::microseconds(200);
  int wait_status = 0;
  while (true) {
    const pid_t r = ::waitpid(pid, &wait_status, WNOHANG);
    if (r == pid) break;
    if (r < 0 && errno != EINTR) {
      return IoError(what + ": lost the checking process: " + std::strerror(errno));
    }
    if (Clock::now() >= deadline) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &wait_status, 0);
      return InvalidInput(
          what + ": reading it did not finish in " +
          std::to_string(static_cast<int>(options.timeout_s)) +
          " s in a checking process (a corrupt file can make the library loop); gave up");
    }
    std::this_thread::sleep_for(pause);
    pause = std::min(pause * 2, std::chrono::microseconds(20000));
  }
  if (WIFEXITED(wait_status) &&
      (WEXITSTATUS(wait_status) == 0 || WEXITSTATUS(wait_status) == kThrewExitCode)) {
    return Status::Ok();
  }
  return InvalidInput(what + ": the library " + Describe(wait_status) +
                      " in a checking process: the file is corrupt or truncated");
}

}  // namespace giftprep

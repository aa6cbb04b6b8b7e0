#include "pipeline/lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <regex>
#include <thread>

#include "pipeline/fs.h"
#include "pipeline/manifest.h"

namespace giftprep {

namespace fs = std::filesystem;

namespace {

// The holder describes itself inside the lock file it holds, and empties it on release; a holder
// killed before that leaves its text behind, so a reader also checks that the named pid lives.
void WriteHolder(int fd, const std::string& who) {
  if (::ftruncate(fd, 0) != 0) return;
  const std::string text = who + "\n";
  (void)!::pwrite(fd, text.data(), text.size(), 0);
}

void ClearHolder(int fd) { (void)!::ftruncate(fd, 0); }

std::string Holder(const fs::path& path) {
  // A holder writes its text just after it takes the lock: a refusal in between would see an
  // empty file, so an empty one is read again for a moment before giving up on a name.
  auto text = ReadFile(path);
  for (int retry = 0; retry < 20 && text.ok() && text->empty(); ++retry) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    text = ReadFile(path);
  }
  if (!text.ok() || text->empty()) return "another giftprep process";
  std::string s = *text;
  while (!s.empty() && s.back() == '\n') s.pop_back();
  static const std::regex kPid(R"(pid (\d+))");
  std::smatch m;
  if (!std::regex_search(s, m, kPid)) return "another giftprep process";
  const pid_t pid = static_cast<pid_t>(std::stol(m[1].str()));
  if (::kill(pid, 0) != 0 && errno == ESRCH) return "another giftprep process";
  return s;
}

StatusOr<int> LockFile(const fs::path& path, int op, bool wait, const std::string& what) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    return InvalidInput(path.string() + ": cannot open lock file: " + std::strerror(errno));
  }
  while (::flock(fd, op | (wait ? 0 : LOCK_NB)) != 0) {
    if (errno == EINTR) continue;
    const int err = errno;
    ::close(fd);
    if (err == EWOULDBLOCK) {
      return Status(StatusCode::kLocked,
                    what + " is in use by " + Holder(path) +
                        "; wait for it to finish, or pass --wait to queue behind it");
    }
    return IoError(path.string() + ": flock failed: " + std::strerror(err));
  }
  return fd;
}

}  // namespace

WorkspaceLock::WorkspaceLock(WorkspaceLock&& o) noexcept
    : main_fd_(o.main_fd_), shard_fd_(o.shard_fd_), exclusive_(o.exclusive_) {
  o.main_fd_ = o.shard_fd_ = -1;
}

WorkspaceLock& WorkspaceLock::operator=(WorkspaceLock&& o) noexcept {
  if (this != &o) {
    Release();
    main_fd_ = o.main_fd_;
    shard_fd_ = o.shard_fd_;
    exclusive_ = o.exclusive_;
    o.main_fd_ = o.shard_fd_ = -1;
  }
  return *this;
}

WorkspaceLock::~WorkspaceLock() { Release(); }

void WorkspaceLock::Release() {
  if (shard_fd_ >= 0) {
    ClearHolder(shard_fd_);
    ::close(shard_fd_);
  }
  if (main_fd_ >= 0) {
    if (exclusive_) ClearHolder(main_fd_);
    ::close(main_fd_);
  }
  shard_fd_ = main_fd_ = -1;
}

StatusOr<WorkspaceLock> WorkspaceLock::Acquire(const fs::path& state_dir, const std::string& shard,
                                               bool wait) {
  WorkspaceLock lock;
  const fs::path main = state_dir / "lock";
  const std::string who = "giftprep pid " + std::to_string(::getpid()) + " (" +
                          (shard.empty() ? std::string("make") : "make --shard " + shard) +
                          ", started " + NowUtcIso8601() + ")";
  const std::string what = "workspace " + state_dir.parent_path().string();
  if (shard.empty()) {
    GP_ASSIGN_OR_RETURN(lock.main_fd_, LockFile(main, LOCK_EX, wait, what));
    lock.exclusive_ = true;
    WriteHolder(lock.main_fd_, who);
    return lock;
  }
  std::string tag = shard;
  for (char& c : tag) {
    if (c == '/') c = '-';
  }
  // Shared holders cannot all describe themselves in one file; each names itself in its shard's.
  GP_ASSIGN_OR_RETURN(lock.main_fd_, LockFile(main, LOCK_SH, wait, what + " (shard runs)"));
  const fs::path shard_path = state_dir / ("lock.shard-" + tag);
  GP_ASSIGN_OR_RETURN(lock.shard_fd_,
                      LockFile(shard_path, LOCK_EX, wait, what + " shard " + shard));
  WriteHolder(lock.shard_fd_, who);
  return lock;
}

}  // namespace giftprep

#include "pipeline/lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "pipeline/fs.h"
#include "pipeline/manifest.h"

namespace giftprep {

namespace fs = std::filesystem;

WorkspaceLock::WorkspaceLock(WorkspaceLock&& o) noexcept
    : main_fd_(o.main_fd_), shard_fd_(o.shard_fd_), exclusive_(o.exclusive_) {
  o.main_fd_ = o.shard_fd_ = -1;
}

WorkspaceLock& WorkspaceLock::operator=(WorkspaceLock&& o) noexcept {
  if (this != &o) {
    this->~WorkspaceLock();
    main_fd_ = o.main_fd_;
    shard_fd_ = o.shard_fd_;
    exclusive_ = o.exclusive_;
    o.main_fd_ = o.shard_fd_ = -1;
  }
  return *this;
}

WorkspaceLock::~WorkspaceLock() {
  if (shard_fd_ >= 0) ::close(shard_fd_);
  if (main_fd_ >= 0) ::close(main_fd_);
  shard_fd_ = main_fd_ = -1;
}

namespace {

std::string Holder(const fs::path& path) {
  auto text = ReadFile(path.string() + ".holder");
  if (!text.ok() || text->empty()) return "another giftprep process";
  std::string s = *text;
  while (!s.empty() && s.back() == '\n') s.pop_back();
  return s;
}

StatusOr<int> LockFile(const fs::path& path, int op, bool wait, const std::string& what) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0)
    return InvalidInput(path.string() + ": cannot open lock file: " + std::strerror(errno));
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
    WriteFileAtomic(main.string() + ".holder", who + "\n").IgnoreError();  // for messages only
    return lock;
  }
  std::string tag = shard;
  for (char& c : tag) {
    if (c == '/') c = '-';
  }
  GP_ASSIGN_OR_RETURN(lock.main_fd_, LockFile(main, LOCK_SH, wait, what));
  const fs::path shard_path = state_dir / ("lock.shard-" + tag);
  GP_ASSIGN_OR_RETURN(lock.shard_fd_,
                      LockFile(shard_path, LOCK_EX, wait, what + " shard " + shard));
  WriteFileAtomic(shard_path.string() + ".holder", who + "\n").IgnoreError();
  return lock;
}

}  // namespace giftprep

// The workspace lock. A plain `make` (or `clean`) holds `.giftprep/lock` exclusively; a
// `make --shard I/N` holds it shared plus `.giftprep/lock.shard-I-of-N` exclusively, so the shards
// of one Slurm array run side by side while a plain make waits for all of them.
#pragma once

#include <filesystem>
#include <string>

#include "pipeline/status.h"

namespace giftprep {

class WorkspaceLock {
 public:
  WorkspaceLock() = default;
  WorkspaceLock(const WorkspaceLock&) = delete;
  WorkspaceLock& operator=(const WorkspaceLock&) = delete;
  WorkspaceLock(WorkspaceLock&& o) noexcept;
  WorkspaceLock& operator=(WorkspaceLock&& o) noexcept;
  ~WorkspaceLock();

  // `shard` empty: exclusive. `wait`: block until free; otherwise a kLocked error that says who
  // holds it (the holder's text lives in the lock file it holds, and is emptied on release).
  [[nodiscard]] static StatusOr<WorkspaceLock> Acquire(const std::filesystem::path& state_dir,
                                                       const std::string& shard, bool wait);
  bool exclusive() const { return exclusive_; }

 private:
  void Release();

  int main_fd_ = -1;
  int shard_fd_ = -1;
  bool exclusive_ = false;
};

}  // namespace giftprep

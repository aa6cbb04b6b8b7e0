// Progress for long runs: a redrawn bar with rate and ETA on a terminal, a plain line every few
// seconds otherwise (Slurm logs, CI), so both read well.
#pragma once

#include <chrono>
#include <cstddef>
#include <mutex>
#include <ostream>
#include <string>

namespace giftprep {

class Progress {
 public:
  Progress(std::ostream& out, size_t total, bool tty, double interval_s, std::string unit);
  void Update(size_t done, size_t built, size_t failed);
  void Finish();

  // "1:02:03" / "2:03"
  static std::string FormatDuration(double seconds);

 private:
  void Draw(size_t done, size_t built, size_t failed, bool final_line);

  std::mutex mu_;
  std::ostream& out_;
  const size_t total_;
  const bool tty_;
  const double interval_s_;
  const std::string unit_;
  const std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
  bool drawn_ = false;
  size_t last_done_ = 0, last_built_ = 0, last_failed_ = 0;
};

}  // namespace giftprep

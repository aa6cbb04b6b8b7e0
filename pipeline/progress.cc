#include "pipeline/progress.h"

#include <cinttypes>
#include <cmath>
#include <cstdio>

namespace giftprep {

using Clock = std::chrono::steady_clock;

Progress::Progress(std::ostream& out, size_t total, bool tty, double interval_s, std::string unit)
    : out_(out),
      total_(total),
      tty_(tty),
      interval_s_(tty ? 0.1 : interval_s),
      unit_(std::move(unit)),
      start_(Clock::now()),
      last_draw_(start_) {}

std::string Progress::FormatDuration(double seconds) {
  if (seconds < 0 || seconds > 1e8) return "?";
  const int64_t s = std::llround(seconds);
  char buf[32];
  if (s >= 3600) {
    std::snprintf(buf, sizeof(buf), "%" PRId64 ":%02" PRId64 ":%02" PRId64, s / 3600, (s / 60) % 60,
                  s % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%" PRId64 ":%02" PRId64, s / 60, s % 60);
  }
  return buf;
}

void Progress::Update(size_t done, size_t built, size_t failed) {
  std::lock_guard<std::mutex> lock(mu_);
  last_done_ = done;
  last_built_ = built;
  last_failed_ = failed;
  const auto now = Clock::now();
  if (std::chrono::duration<double>(now - last_draw_).count() < interval_s_) return;
  last_draw_ = now;
  Draw(done, built, failed, false);
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mu_);
  if (tty_ && drawn_) out_ << "\r\033[K" << std::flush;  // the summary line replaces the bar
}

void Progress::Draw(size_t done, size_t built, size_t failed, bool /*final_line*/) {
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  const double rate = elapsed > 0 ? static_cast<double>(done) / elapsed : 0;
  const double eta = rate > 0 ? static_cast<double>(total_ - done) / rate : -1;
  const double frac = total_ ? static_cast<double>(done) / static_cast<double>(total_) : 1;
  char stats[160];
  std::snprintf(stats, sizeof(stats), "%zu/%zu %s (%.0f%%), %.1f/s, ETA %s, built %zu, failed %zu",
                done, total_, unit_.c_str(), 100 * frac, rate, FormatDuration(eta).c_str(), built,
                failed);
  if (tty_) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(frac * kWidth);
    std::string bar(static_cast<size_t>(filled), '#');
    bar.resize(kWidth, '.');
    out_ << "\r\033[K[" << bar << "] " << stats << std::flush;
  } else {
    out_ << "progress: " << stats << "\n" << std::flush;
  }
  drawn_ = true;
}

}  // namespace giftprep

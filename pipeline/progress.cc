#include "pipeline/progress.h"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>

namespace giftprep {

using Clock = std::chrono::steady_clock;

namespace {
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }
}  // namespace

Progress::Progress(std::ostream& out, size_t total, bool tty, double interval_s, std::string unit)
    : out_(out),
      total_(total),
      tty_(tty),
      interval_s_(tty ? 0.1 : interval_s),
      unit_(std::move(unit)),
      start_(Clock::now()),
      last_draw_(start_) {}

Progress::~Progress() { Finish(); }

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

void Progress::StartTicker() {
  std::lock_guard<std::mutex> lock(mu_);
  if (ticker_.joinable() || finished_) return;
  ticker_ = std::thread([this] { Tick(); });
}

// Wakes every interval (at most 20 times a second) and draws what is known, so a log shows the
// run is alive while one long item is in progress.
void Progress::Tick() {
  const auto period = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(std::max(interval_s_, 0.05)));
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    if (stop_cv_.wait_for(lock, period, [this] { return stopping_; })) break;
    if (Seconds(Clock::now() - last_draw_) >= interval_s_ * 0.999) Draw();
  }
}

void Progress::Update(size_t done, size_t built, size_t failed) {
  std::lock_guard<std::mutex> lock(mu_);
  auto mine = work_.find(std::this_thread::get_id());
  if (mine != work_.end() && mine->second.committing) work_.erase(mine);
  last_done_ = done;
  last_built_ = built;
  last_failed_ = failed;
  if (Seconds(Clock::now() - last_draw_) < interval_s_) return;
  Draw();
}

void Progress::ReportWork(const std::string& item, uint64_t done, uint64_t total,
                          const std::string& unit) {
  std::lock_guard<std::mutex> lock(mu_);
  Work& w = work_[std::this_thread::get_id()];
  if (w.item != item) w = {item, 0, 0, unit, Clock::now()};
  w.done = std::min(done, total);
  w.total = total;
  w.unit = unit;
}

void Progress::WorkDone() {
  std::lock_guard<std::mutex> lock(mu_);
  auto mine = work_.find(std::this_thread::get_id());
  if (mine == work_.end()) return;
  mine->second.committing = true;
  mine->second.done = mine->second.total;
}

void Progress::AddStageTime(const std::string& stage, double seconds) {
  std::lock_guard<std::mutex> lock(mu_);
  StageTime& t = stage_times_[stage];
  t.seconds += seconds;
  ++t.items;
}

void Progress::Print(const std::string& text) {
  std::lock_guard<std::mutex> lock(mu_);
  if (tty_ && drawn_) out_ << "\r\033[K";
  out_ << text << std::flush;
}

void Progress::Finish() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (finished_) return;
    finished_ = true;
    stopping_ = true;
  }
  stop_cv_.notify_all();
  if (ticker_.joinable()) ticker_.join();
  std::lock_guard<std::mutex> lock(mu_);
  if (tty_ && drawn_) out_ << "\r\033[K" << std::flush;  // the summary line replaces the bar
}

void Progress::Summary() {
  std::lock_guard<std::mutex> lock(mu_);
  if (stage_times_.empty()) return;
  const double elapsed = Seconds(Clock::now() - start_);
  out_ << "progress: done, " << last_done_ << "/" << total_ << " " << unit_ << " in "
       << FormatDuration(elapsed) << ", built " << last_built_ << ", failed " << last_failed_
       << "; slowest stage: " << SlowestStage() << "\n"
       << std::flush;
}

// "replay (12.3 s in all, 41.0 ms per item over 300 items)"
std::string Progress::SlowestStage() const {
  auto slowest = std::max_element(
      stage_times_.begin(), stage_times_.end(),
      [](const auto& a, const auto& b) { return a.second.seconds < b.second.seconds; });
  const StageTime& t = slowest->second;
  char buf[160];
  std::snprintf(buf, sizeof(buf), " (%.1f s in all, %.1f ms per item over %zu items)", t.seconds,
                1000 * t.seconds / static_cast<double>(t.items), t.items);
  return slowest->first + buf;
}

// The share of an episode that the items in progress stand for, summed over them.
double Progress::WorkFraction() const {
  double sum = 0;
  for (const auto& [id, w] : work_) {
    // Short of a whole item: one in progress is not counted done until it is committed.
    if (w.total > 0) {
      sum += std::min(0.99, static_cast<double>(w.done) / static_cast<double>(w.total));
    }
  }
  return sum;
}

// "; replay demos/ep_3 120/300 frames 45.0 frames/s" for each item in progress.
std::string Progress::WorkText() const {
  std::string text;
  const auto now = Clock::now();
  for (const auto& [id, w] : work_) {
    const double s = Seconds(now - w.started);
    char buf[96];
    if (w.committing) {  // the rest of the episode (commit, later stages) is under way
      std::snprintf(buf, sizeof(buf), " %" PRIu64 "/%" PRIu64 " %s done, episode finishing", w.done,
                    w.total, w.unit.c_str());
    } else {
      std::snprintf(buf, sizeof(buf), " %" PRIu64 "/%" PRIu64 " %s %.1f %s/s", w.done, w.total,
                    w.unit.c_str(), s > 0 ? static_cast<double>(w.done) / s : 0.0, w.unit.c_str());
    }
    text += "; " + w.item + buf;
  }
  return text;
}

void Progress::Draw() {
  last_draw_ = Clock::now();
  const double elapsed = Seconds(last_draw_ - start_);
  // Items in progress count by the fraction of their frames done, so the ETA moves while one
  // long episode is being worked on.
  const double done =
      std::min(static_cast<double>(total_), static_cast<double>(last_done_) + WorkFraction());
  const double rate = elapsed > 0 ? done / elapsed : 0;
  const double eta = rate > 0 ? (static_cast<double>(total_) - done) / rate : -1;
  const double frac = total_ ? done / static_cast<double>(total_) : 1;
  char stats[160];
  std::snprintf(stats, sizeof(stats), "%zu/%zu %s (%.0f%%), %.1f/s, ETA %s, built %zu, failed %zu",
                last_done_, total_, unit_.c_str(), 100 * frac, rate, FormatDuration(eta).c_str(),
                last_built_, last_failed_);
  const std::string work = WorkText();
  if (tty_) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(frac * kWidth);
    std::string bar(static_cast<size_t>(filled), '#');
    bar.resize(kWidth, '.');
    out_ << "\r\033[K[" << bar << "] " << stats << work << std::flush;
  } else {
    out_ << "progress: " << stats << work << "\n" << std::flush;
  }
  drawn_ = true;
}

}  // namespace giftprep

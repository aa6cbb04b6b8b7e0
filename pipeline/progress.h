// Progress for long runs: a redrawn bar with rate and ETA on a terminal, a plain line every few
// seconds otherwise (Slurm logs, CI), so both read well. With the ticker started, a line is drawn
// every interval even while no item finishes, and long items report their own progress (frames
// done of a total), which shows on the line and enters the ETA. Summary names the slowest stage.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <ostream>
#include <string>
#include <thread>

namespace giftprep {

class Progress {
 public:
  Progress(std::ostream& out, size_t total, bool tty, double interval_s, std::string unit);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Draws every interval from now on, whether or not Update is called (0.1 s on a terminal).
  void StartTicker();
  // `done` items counted; the calling thread's finished work, if any, is now among them.
  void Update(size_t done, size_t built, size_t failed);

  // Progress inside the item the calling thread works on: `done` of `total` `unit` (frames).
  // `item` names it on the line ("replay demos/ep_3").
  void ReportWork(const std::string& item, uint64_t done, uint64_t total, const std::string& unit);
  // The calling thread's item has done its work and is being committed: it stays on the line
  // ("committing") and in the ETA until the next Update from that thread counts it.
  void WorkDone();
  // Time one item of `stage` took, for the summary.
  void AddStageTime(const std::string& stage, double seconds);

  // Writes a line of its own (a warning, a failure) to the stream, clearing the bar first: the
  // ticker draws from another thread, so everything written there goes through here.
  void Print(const std::string& text);
  // Stops the ticker and clears the bar.
  void Finish();
  // "progress: done, ...; slowest stage: ..." when stage times were added; after Finish.
  void Summary();

  // "1:02:03" / "2:03"
  static std::string FormatDuration(double seconds);

 private:
  struct Work {
    std::string item;
    uint64_t done = 0;
    uint64_t total = 0;
    std::string unit;
    std::chrono::steady_clock::time_point started;
    bool committing = false;  // its work is done, the item not yet counted
  };
  struct StageTime {
    double seconds = 0;
    size_t items = 0;
  };

  void Tick();
  // Callers hold mu_.
  void Draw();
  std::string WorkText() const;
  double WorkFraction() const;
  std::string SlowestStage() const;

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
  std::map<std::thread::id, Work> work_;
  std::map<std::string, StageTime> stage_times_;
  std::thread ticker_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  bool finished_ = false;
};

}  // namespace giftprep

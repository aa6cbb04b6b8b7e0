// The JSONL run log: one line per decision that did work (run, failed, blocked), one per stage for
// what was up to date, and start and end lines. `.giftprep/runs/<UTC>-<pid>[-shard-I-N].jsonl`.
#pragma once

#include <cstdio>
#include <filesystem>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/status.h"

namespace giftprep {

class RunLog {
 public:
  RunLog() = default;
  ~RunLog();
  RunLog(const RunLog&) = delete;
  RunLog& operator=(const RunLog&) = delete;

  [[nodiscard]] Status Open(const std::filesystem::path& dir, const std::string& tag);
  void Write(nlohmann::json record);  // adds "t" (UTC); no-op when not open
  const std::filesystem::path& path() const { return path_; }

 private:
  std::mutex mu_;
  std::FILE* file_ = nullptr;
  std::filesystem::path path_;
};

}  // namespace giftprep

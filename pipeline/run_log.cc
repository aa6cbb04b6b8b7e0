#include "pipeline/run_log.h"

#include <unistd.h>

#include <chrono>
#include <ctime>

#include "pipeline/manifest.h"

namespace giftprep {

RunLog::~RunLog() {
  if (file_) std::fclose(file_);
}

Status RunLog::Open(const std::filesystem::path& dir, const std::string& tag) {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char stamp[32];
  std::strftime(stamp, sizeof(stamp), "%Y%m%dT%H%M%SZ", &tm);
  path_ = dir / (std::string(stamp) + "-" + std::to_string(::getpid()) + tag + ".jsonl");
  file_ = std::fopen(path_.c_str(), "w");
  if (!file_) return IoError(path_.string() + ": cannot create run log");
  return Status::Ok();
}

void RunLog::Write(nlohmann::json record) {
  if (!file_) return;
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  record["t"] = std::chrono::duration<double>(now).count();
  // Messages quote data that need not be UTF-8: invalid bytes become U+FFFD.
  const std::string line =
      record.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  std::lock_guard<std::mutex> lock(mu_);
  std::fwrite(line.data(), 1, line.size(), file_);
  std::fflush(file_);
}

}  // namespace giftprep

#include "pipeline/parallel.h"

#include <algorithm>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace giftprep {

Status ParallelFor(size_t n, size_t jobs, const std::function<void(size_t)>& fn,
                   const std::atomic<bool>* stop) {
  std::atomic<size_t> next{0};
  std::mutex mu;
  std::string error;
  auto keep_first = [&](std::string message) {
    std::lock_guard<std::mutex> lock(mu);
    if (error.empty()) error = std::move(message);
  };
  auto work = [&] {
    while (stop == nullptr || !stop->load()) {
      const size_t i = next.fetch_add(1);
      if (i >= n) break;
      try {
        fn(i);
      } catch (const std::exception& e) {
        keep_first(std::string("uncaught exception: ") + e.what());
      } catch (...) {
        keep_first("uncaught exception of unknown type");
      }
    }
  };
  const size_t workers = std::max<size_t>(1, std::min(jobs, n));
  std::vector<std::thread> threads;
  for (size_t w = 1; w < workers; ++w) threads.emplace_back(work);
  work();
  for (auto& t : threads) t.join();
  return error.empty() ? Status::Ok() : Internal(error);
}

}  // namespace giftprep

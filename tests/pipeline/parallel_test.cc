// ParallelFor: every item runs once, a stop flag ends the run early, and an exception in one item
// becomes the returned error while the other items still run.
#include "pipeline/parallel.h"

#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <vector>

namespace giftprep {
namespace {

TEST(ParallelFor, RunsEveryItemOnce) {
  for (size_t jobs : {1, 3, 16}) {
    std::vector<std::atomic<int>> runs(40);
    ASSERT_TRUE(ParallelFor(runs.size(), jobs, [&](size_t i) { ++runs[i]; }).ok());
    for (size_t i = 0; i < runs.size(); ++i) EXPECT_EQ(runs[i].load(), 1) << i << " jobs " << jobs;
  }
}

TEST(ParallelFor, NoItemStartsOnceStopIsSet) {
  std::atomic<bool> stop{false};
  std::vector<int> runs(10, 0);
  ASSERT_TRUE(ParallelFor(
                  runs.size(), 1,
                  [&](size_t i) {
                    ++runs[i];
                    if (i == 3) stop = true;
                  },
                  &stop)
                  .ok());
  EXPECT_EQ(runs, (std::vector<int>{1, 1, 1, 1, 0, 0, 0, 0, 0, 0}));
}

TEST(ParallelFor, AnExceptionFailsTheCallAndTheOtherItemsStillRun) {
  for (size_t jobs : {1, 4}) {
    std::vector<std::atomic<int>> runs(20);
    const Status s = ParallelFor(runs.size(), jobs, [&](size_t i) {
      ++runs[i];
      if (i == 5) throw std::runtime_error("item 5 broke");
    });
    EXPECT_EQ(s.code(), StatusCode::kInternal);
    EXPECT_EQ(s.message(), "uncaught exception: item 5 broke");
    for (size_t i = 0; i < runs.size(); ++i) EXPECT_EQ(runs[i].load(), 1) << i << " jobs " << jobs;
  }
}

TEST(ParallelFor, NothingToDoIsOk) {
  EXPECT_TRUE(ParallelFor(0, 4, [](size_t) { FAIL() << "no item should run"; }).ok());
}

}  // namespace
}  // namespace giftprep

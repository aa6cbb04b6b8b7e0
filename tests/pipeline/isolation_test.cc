// RunIsolated: a crash, an abort or a hang in the checked work costs the child, not the caller.
#include "pipeline/isolation.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <stdexcept>
#include <thread>
#include <vector>

namespace giftprep {
namespace {

TEST(RunIsolatedTest, WorkThatReturnsIsOk) {
  EXPECT_TRUE(RunIsolated([] {}, "nothing").ok());
  // What the work concludes is not the verdict: the caller learns it from its own run.
  EXPECT_TRUE(RunIsolated([] { throw std::runtime_error("bad field"); }, "throws").ok());
}

TEST(RunIsolatedTest, WritesInTheChildDoNotReachTheCaller) {
  int value = 1;
  ASSERT_TRUE(RunIsolated([&value] { value = 2; }, "writes").ok());
  EXPECT_EQ(value, 1);
}

TEST(RunIsolatedTest, ACrashIsAnErrorNamingWhatWasRead) {
  const Status s = RunIsolated([] { std::raise(SIGSEGV); }, "demo.hdf5: reading /data");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_NE(s.message().find("demo.hdf5: reading /data"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("crashed (signal 11 SIGSEGV)"), std::string::npos) << s.message();

  const Status aborted = RunIsolated([] { std::abort(); }, "x");
  ASSERT_FALSE(aborted.ok());
  EXPECT_NE(aborted.message().find("SIGABRT"), std::string::npos) << aborted.message();
}

TEST(RunIsolatedTest, AnExitIsAnError) {
  const Status s = RunIsolated([] { std::_Exit(7); }, "x");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("exited with code 7"), std::string::npos) << s.message();
}

TEST(RunIsolatedTest, AHangIsKilledAtTheTimeout) {
  const Status s = RunIsolated(
      [] {
        while (true) std::this_thread::sleep_for(std::chrono::seconds(1));
      },
      "loops.hdf5", {.timeout_s = 0.3});
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("loops.hdf5"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("did not finish"), std::string::npos) << s.message();
}

// Another thread busy in the caller does not stop the child.
TEST(RunIsolatedTest, WorksFromAMultiThreadedProcess) {
  std::atomic<bool> stop = false;
  std::thread busy([&stop] {
    while (!stop) std::vector<int> v(1000);
  });
  for (int i = 0; i < 20; ++i) EXPECT_TRUE(RunIsolated([] { std::vector<int> v(100); }, "x").ok());
  stop = true;
  busy.join();
}

}  // namespace
}  // namespace giftprep

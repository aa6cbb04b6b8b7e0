#include "pipeline/progress.h"

#include <gtest/gtest.h>

#include <sstream>
#include <thread>

namespace giftprep {
namespace {

TEST(Progress, PlainLinesCarryCountsRateAndEta) {
  std::ostringstream out;
  Progress p(out, 4, /*tty=*/false, /*interval_s=*/1e-9, "episodes");
  p.Update(1, 3, 0);
  p.Update(2, 6, 1);
  p.Finish();
  const std::string s = out.str();
  EXPECT_NE(s.find("progress: 1/4 episodes (25%), "), std::string::npos) << s;
  EXPECT_NE(s.find("progress: 2/4 episodes (50%), "), std::string::npos) << s;
  EXPECT_NE(s.find("/s, ETA "), std::string::npos) << s;
  EXPECT_NE(s.find("built 6, failed 1\n"), std::string::npos) << s;
  EXPECT_EQ(s.find('\r'), std::string::npos) << "no terminal control in plain mode";
}

TEST(Progress, PlainLinesAreRateLimited) {
  std::ostringstream out;
  Progress p(out, 1000, false, /*interval_s=*/3600, "episodes");
  for (size_t i = 1; i <= 1000; ++i) p.Update(i, i, 0);
  EXPECT_EQ(out.str(), "");
}

TEST(Progress, TerminalBarRedrawsInPlace) {
  std::ostringstream out;
  Progress p(out, 10, /*tty=*/true, 10, "episodes");
  p.Update(5, 5, 0);  // the first draw waits for the redraw interval (0.1 s)
  std::this_thread::sleep_for(std::chrono::milliseconds(120));
  p.Update(5, 5, 0);
  p.Finish();
  const std::string s = out.str();
  EXPECT_NE(s.find("\r\033[K[###############...............] 5/10 episodes (50%)"), std::string::npos)
      << s;
  EXPECT_TRUE(s.ends_with("\r\033[K")) << "the bar is cleared for the summary line";
}

TEST(Progress, FormatsDurations) {
  EXPECT_EQ(Progress::FormatDuration(65), "1:05");
  EXPECT_EQ(Progress::FormatDuration(3725), "1:02:05");
  EXPECT_EQ(Progress::FormatDuration(-1), "?");
}

}  // namespace
}  // namespace giftprep

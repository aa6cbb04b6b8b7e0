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
  EXPECT_NE(s.find("\r\033[K[###############...............] 5/10 episodes (50%)"),
            std::string::npos)
      << s;
  EXPECT_TRUE(s.ends_with("\r\033[K")) << "the bar is cleared for the summary line";
}

// Slurm logs: a line every interval while nothing finishes, so a long item still shows life.
TEST(Progress, PlainLinesComeEveryIntervalEvenWhenNoItemFinishes) {
  std::ostringstream out;
  Progress p(out, 10, /*tty=*/false, /*interval_s=*/0.05, "episodes");
  p.StartTicker();
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  p.Finish();
  const std::string s = out.str();
  size_t lines = 0;
  for (size_t at = s.find("progress: 0/10 episodes (0%)"); at != std::string::npos;
       at = s.find("progress: 0/10 episodes (0%)", at + 1)) {
    ++lines;
  }
  EXPECT_GE(lines, 3u) << s;
  const size_t before = s.size();
  std::this_thread::sleep_for(std::chrono::milliseconds(120));
  EXPECT_EQ(out.str().size(), before) << "the ticker outlived Finish";
}

TEST(Progress, TheBarIsDrawnFromTheFirstSecond) {
  std::ostringstream out;
  Progress p(out, 10, /*tty=*/true, 10, "episodes");
  p.StartTicker();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  p.Finish();
  EXPECT_NE(out.str().find("\r\033[K[..............................] 0/10 episodes (0%)"),
            std::string::npos)
      << out.str();
}

TEST(Progress, WorkInsideAnItemShowsOnTheLineAndMovesTheEta) {
  std::ostringstream out;
  Progress p(out, 4, /*tty=*/false, /*interval_s=*/1e-9, "episodes");
  p.Update(0, 0, 0);
  EXPECT_NE(out.str().find("ETA ?,"), std::string::npos) << "no rate yet: " << out.str();
  p.ReportWork("replay demos/ep_0", 150, 300, "frames");
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  p.Update(0, 0, 0);
  std::string s = out.str();
  const std::string last = s.substr(s.rfind("progress: "));
  EXPECT_NE(last.find("0/4 episodes (12%)"), std::string::npos) << last;  // half an episode
  EXPECT_EQ(last.find("ETA ?"), std::string::npos) << "frames give a rate: " << last;
  EXPECT_NE(last.find("; replay demos/ep_0 150/300 frames "), std::string::npos) << last;
  EXPECT_NE(last.find(" frames/s\n"), std::string::npos) << last;
  p.WorkDone();
  p.Update(1, 1, 0);
  s = out.str();
  EXPECT_EQ(s.substr(s.rfind("progress: ")).find("replay"), std::string::npos) << s;
  p.Finish();
}

// Between an item's last frame and the count of its episode (commit, the episode's later
// stages), the line keeps the item as finishing instead of falling back to 0%.
TEST(Progress, WorkDoneStaysOnTheLineUntilTheEpisodeIsCounted) {
  std::ostringstream out;
  Progress p(out, 1, /*tty=*/false, /*interval_s=*/1e-9, "episodes");
  p.ReportWork("replay demos/ep_0", 482, 482, "frames");
  p.WorkDone();
  std::thread other([&] { p.Update(0, 0, 0); });  // a draw from another thread: not counted
  other.join();
  std::string s = out.str();
  std::string last = s.substr(s.rfind("progress: "));
  EXPECT_NE(last.find("0/1 episodes (99%)"), std::string::npos) << last;
  EXPECT_EQ(last.find("ETA ?"), std::string::npos) << last;
  EXPECT_NE(last.find("; replay demos/ep_0 482/482 frames done, episode finishing\n"),
            std::string::npos)
      << last;
  p.Update(1, 1, 0);  // the worker counts its episode
  s = out.str();
  last = s.substr(s.rfind("progress: "));
  EXPECT_NE(last.find("1/1 episodes (100%)"), std::string::npos) << last;
  EXPECT_EQ(last.find("replay"), std::string::npos) << last;
  p.Finish();
}

TEST(Progress, TheSummaryNamesTheSlowestStage) {
  std::ostringstream out;
  Progress p(out, 2, /*tty=*/false, 3600, "episodes");
  p.AddStageTime("alpha", 0.25);
  p.AddStageTime("alpha", 0.25);
  p.AddStageTime("replay", 1.5);
  p.Update(2, 3, 0);
  p.Finish();
  p.Summary();
  EXPECT_NE(out.str().find("progress: done, 2/2 episodes in 0:00, built 3, failed 0; slowest "
                           "stage: replay (1.5 s in all, 1500.0 ms per item over 1 items)\n"),
            std::string::npos)
      << out.str();
}

TEST(Progress, NoSummaryWithoutStageTimes) {
  std::ostringstream out;
  Progress p(out, 2, false, 3600, "episodes");
  p.Finish();
  p.Summary();
  EXPECT_EQ(out.str(), "");
}

TEST(Progress, FormatsDurations) {
  EXPECT_EQ(Progress::FormatDuration(65), "1:05");
  EXPECT_EQ(Progress::FormatDuration(3725), "1:02:05");
  EXPECT_EQ(Progress::FormatDuration(-1), "?");
}

}  // namespace
}  // namespace giftprep

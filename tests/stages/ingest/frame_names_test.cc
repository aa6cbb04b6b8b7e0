// Frame file names from episode.json's frame_name_format: parsed, never given to printf.
#include "stages/ingest/frame_names.h"

#include <gtest/gtest.h>

#include <string>

namespace giftprep::ingest {
namespace {

std::string NameOf(const std::string& format, int64_t frame) {
  auto p = ParseFrameNamePattern(format);
  EXPECT_TRUE(p.ok()) << format << ": " << p.status().message();
  return p.ok() ? p->Name(frame) : "";
}

TEST(FrameNamePattern, FormatsLikePrintfForTheIntegerConversions) {
  EXPECT_EQ(NameOf("%06d.png", 42), "000042.png");
  EXPECT_EQ(NameOf("%d.png", 42), "42.png");
  EXPECT_EQ(NameOf("frame_%4d.jpg", 7), "frame_   7.jpg");
  EXPECT_EQ(NameOf("%03d", 12345), "12345");  // the width is a minimum
  EXPECT_EQ(NameOf("rgb_%%_%05d.png", 3), "rgb_%_00003.png");
  EXPECT_EQ(NameOf("%012d.png", 1), "000000000001.png");
}

TEST(FrameNamePattern, RefusesEverythingElse) {
  for (const char* bad : {"%n%n.png", "%s.png", "%06d_%06d.png", "frame.png", "%x.png", "%lld.png",
                          "%013d.png", "%-6d.png", "../%06d.png", "a/%d.png", "%d\\x.png", "%"}) {
    auto p = ParseFrameNamePattern(bad);
    EXPECT_FALSE(p.ok()) << bad;
    if (!p.ok()) {
      EXPECT_NE(p.status().message().find(bad), std::string::npos);
    }
  }
  EXPECT_FALSE(ParseFrameNamePattern(std::string("%d\0.png", 7)).ok());
}

}  // namespace
}  // namespace giftprep::ingest

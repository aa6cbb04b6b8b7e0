#include "pipeline/hash.h"

#include <gtest/gtest.h>

#include "tests/support/process.h"

namespace giftprep {
namespace {

TEST(Hash, DigestIs32LowercaseHex) {
  const std::string d = HashBytes("abc");
  ASSERT_EQ(d.size(), 32u);
  EXPECT_EQ(d.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_NE(d, HashBytes("abd"));
  EXPECT_EQ(d, HashBytes("abc"));
}

TEST(Hash, FieldsAreLengthPrefixed) {
  Hasher a, b;
  a.AddField("ab").AddField("c");
  b.AddField("a").AddField("bc");
  EXPECT_NE(a.HexDigest(), b.HexDigest());
}

TEST(Hash, FileDigestEqualsBytesDigest) {
  testing::TempDir dir;
  const std::string content(3 << 20, 'x');  // spans several read blocks
  testing::WriteText(dir.path() / "f.bin", content);
  auto d = HashFile(dir.path() / "f.bin");
  ASSERT_TRUE(d.ok()) << d.status().message();
  EXPECT_EQ(*d, HashBytes(content));
}

TEST(Hash, MissingFileNamesThePath) {
  auto d = HashFile("/nonexistent/giftprep/file.bin");
  ASSERT_FALSE(d.ok());
  EXPECT_NE(d.status().message().find("/nonexistent/giftprep/file.bin"), std::string::npos);
}

}  // namespace
}  // namespace giftprep

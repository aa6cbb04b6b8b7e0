// Reading JSON from outside the workspace: the size and nesting bounds of ReadJsonFile and
// ReadFileAtMost, and the errors that name the file.
#include "pipeline/json_file.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/fs.h"
#include "tests/support/process.h"

namespace giftprep {
namespace {

namespace fs = std::filesystem;

std::string Nested(int levels) {
  return std::string(static_cast<size_t>(levels), '[') +
         std::string(static_cast<size_t>(levels), ']');
}

TEST(ReadJsonFile, ReadsADocumentWithinTheLimits) {
  testing::TempDir dir;
  const fs::path file = dir.path() / "info.json";
  testing::WriteText(file, R"({"fps": 20, "deep": )" + Nested(3) + "}");
  auto doc = ReadJsonFile(file, {.max_bytes = 1024, .max_depth = 4, .what = "metadata file"});
  ASSERT_TRUE(doc.ok()) << doc.status().message();
  EXPECT_EQ((*doc)["fps"], 20);
}

TEST(ReadJsonFile, RefusesALargerFileNamingItAndTheLimit) {
  testing::TempDir dir;
  const fs::path file = dir.path() / "info.json";
  testing::WriteText(file, R"({"pad": ")" + std::string(size_t{2} << 20, 'x') + R"("})");
  auto doc = ReadJsonFile(file, {.max_bytes = size_t{1} << 20, .what = "metadata file"});
  ASSERT_FALSE(doc.ok());
  EXPECT_EQ(doc.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(doc.status().message(), file.string() + ": " + std::to_string((size_t{2} << 20) + 11) +
                                        " bytes, more than the 1 MiB a metadata file may be");
}

TEST(ReadJsonFile, RefusesDeeperNesting) {
  testing::TempDir dir;
  const fs::path file = dir.path() / "ep_meta.json";
  testing::WriteText(file, Nested(5));
  EXPECT_TRUE(ReadJsonFile(file, {.max_depth = 5}).ok());
  auto doc = ReadJsonFile(file, {.max_depth = 4});
  ASSERT_FALSE(doc.ok());
  EXPECT_EQ(doc.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(doc.status().message(), file.string() + ": nests deeper than 4 levels");
}

TEST(ReadJsonFile, NotJsonMissingAndFoldersAreErrorsNamingThePath) {
  testing::TempDir dir;
  const fs::path broken = dir.path() / "broken.json";
  testing::WriteText(broken, "{\"a\": ");
  auto not_json = ReadJsonFile(broken, JsonFileLimits{});
  EXPECT_EQ(not_json.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(not_json.status().message(), broken.string() + ": not valid JSON");

  auto missing = ReadJsonFile(dir.path() / "none.json", JsonFileLimits{});
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(missing.status().message(), (dir.path() / "none.json").string() + ": no such file");

  fs::create_directories(dir.path() / "folder.json");
  auto folder = ReadFileAtMost(dir.path() / "folder.json", 1024, "metadata file");
  EXPECT_EQ(folder.status().code(), StatusCode::kNotFound);
}

TEST(ReadFileAtMost, ReturnsTheBytesUpToTheLimit) {
  testing::TempDir dir;
  const fs::path file = dir.path() / "exact.txt";
  testing::WriteText(file, std::string(64, 'a'));
  auto text = ReadFileAtMost(file, 64, "file");
  ASSERT_TRUE(text.ok()) << text.status().message();
  EXPECT_EQ(text->size(), 64u);
  auto over = ReadFileAtMost(file, 63, "file");
  EXPECT_EQ(over.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(over.status().message(),
            file.string() + ": 64 bytes, more than the 63 bytes a file may be");
}

TEST(ReadFileAtMost, AFifoIsRefusedWithoutWaitingForAWriter) {
  testing::TempDir dir;
  const fs::path fifo = dir.path() / "info.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  auto text = ReadFileAtMost(fifo, 1024, "metadata file");
  EXPECT_EQ(text.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(text.status().message(), fifo.string() + ": not a regular file");
}

}  // namespace
}  // namespace giftprep

// The files of an RGB-D episode folder read one at a time, without the CLI or the sample world:
// the mask decoders, and episode.json / camera.json / robot.jsonl through the ingest stage itself.
// Every input here is one a fuzzer (tests/fuzz) found, kept as it was found.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/stage.h"
#include "stages/ingest/ingest_stage.h"
#include "stages/ingest/masks.h"
#include "tests/fuzz/fuzz_support.h"
#include "tests/support/process.h"

namespace giftprep::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

TEST(CocoRle, DecodesTheCompressedString) {
  // pycocotools' encoding of the runs [3, 2, 1].
  auto counts = DecodeCocoRleString("321");
  ASSERT_TRUE(counts.ok()) << counts.status().message();
  EXPECT_EQ(*counts, (std::vector<uint32_t>{3, 2, 1}));
}

// Found by tests/fuzz masks: episode.json's `masks` is a number, which escaped OpenMaskReader as
// nlohmann's type_error ("cannot use value() with number") instead of naming the field.
TEST(OpenMaskReader, MasksThatIsNotAnObjectIsAnErrorNamingTheField) {
  const std::string input(
      "{\"masks\": 1}\n=== "
      "masks/000003png\n\x89\xd0NG\x0d\n\x1a\n://"
      "\x0dIHDR\x00\x00\x00\x04\x00\x00\x00\x01\x04\x00\x00\x00\x00\x19\xa7\xbd\x10\x00\x00\x00ng\n"
      "\x89\xd0NG\x0d\n\x1a\n://"
      "\x0dIHDR\x00\x00\x00\x04\x00\x00\x00\x01\x04\x00\x00\x00\x00\x19\xa7\xbd\x10\x00\x00\x00\x0b"
      "IDATx\x9c"
      "c\x10"
      "b\x00\x00\x00'\x00\x13O\x9f%\xae\x00\x00\x00\x00\x00IEND\xae"
      "B`\x82",
      141);
  const auto files = fuzz::SplitFiles(input, "spec.json");
  const json masks = json::parse(files.at(0).second)["masks"];
  testing::TempDir dir;
  for (size_t i = 1; i < files.size(); ++i) {
    (void)fuzz::WriteBytes(dir.path() / files[i].first, files[i].second);
  }
  auto reader = OpenMaskReader(dir.path(), masks, {{"cup", 1}}, 1, 2, 2, "episode.json: masks");
  ASSERT_FALSE(reader.ok());
  EXPECT_EQ(reader.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(
      reader.status().message(),
      "episode.json: masks: expected an object such as {\"format\": \"palette_png\"}, got number");
}

}  // namespace
}  // namespace giftprep::ingest

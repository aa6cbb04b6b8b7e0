// The files of an RGB-D episode folder read one at a time, without the CLI or the sample world:
// the mask decoders, and episode.json / camera.json / robot.jsonl through the ingest stage itself.
// Every input here is one a fuzzer (tests/fuzz) found, kept as it was found.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <tuple>
#include <vector>

#include "pipeline/stage.h"
#include "stages/ingest/ingest_stage.h"
#include "stages/ingest/masks.h"
#include "tests/fuzz/fuzz_support.h"
#include "tests/fuzz/rgbd_folder.h"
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

// episode.json / camera.json fields of the wrong JSON type escaped the stage as nlohmann's
// type_error, which the engine reports as "uncaught exception: ..." without the file or the key.
// Hand-made from the fuzz seed tests/fuzz/corpus/rgbd_episode/coco_rle, one field changed each.
TEST(IngestStage, FieldsOfTheWrongTypeAreErrorsNamingTheFileAndKey) {
  const std::string seed =
      testing::ReadText(std::filesystem::path(std::getenv("GIFTPREP_SOURCE_DIR")) /
                        "tests/fuzz/corpus/rgbd_episode/coco_rle");
  const std::vector<std::tuple<std::string, std::string, std::string>> cases = {
      {"\"schema\": \"giftprep.rgbd_episode\"", "\"schema\": 1", "episode.json: schema"},
      {"\"episode_name\": \"seed\"", "\"episode_name\": [1]", "episode.json.episode_name"},
      {"\"fps\": 10", "\"fps\": \"10\"", "episode.json: fps"},
      {"\"instruction\": \"put", "\"instruction\": {}, \"x\": \"put", "episode.json.instruction"},
      {"\"depth\": {", "\"depth\": 5, \"d\": {", "episode.json.depth: expected an object"},
      {"\"distortion\": {", "\"distortion\": 0, \"d\": {", "camera.json.distortion"},
      {"\"extrinsics\": {", "\"extrinsics\": \"static\", \"e\": {", "camera.json.extrinsics"},
      {"\"kind\": \"fixture\"", "\"kind\": null", ""},
  };
  for (const auto& [from, to, expected] : cases) {
    std::string input = seed;
    const size_t at = input.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    input.replace(at, from.size(), to);
    testing::TempDir dir;
    const Status s = fuzz::IngestPackedFolder(input, dir.path());
    if (expected.empty()) {
      EXPECT_TRUE(s.ok()) << to << ": " << s.message();
    } else {
      EXPECT_EQ(s.code(), StatusCode::kInvalidInput) << to << ": " << s.message();
      EXPECT_NE(s.message().find(expected), std::string::npos) << to << ": " << s.message();
    }
  }
}

// Found by tests/fuzz rgbd_episode (its harness's imwrite threw on the name): frames named with an
// extension no image codec knows are missing frames, named as such. Hand-made from the seed
// coco_rle with that one field changed.
TEST(IngestStage, FramesWithAnUnknownImageExtensionAreNamedMissing) {
  std::string input = testing::ReadText(std::filesystem::path(std::getenv("GIFTPREP_SOURCE_DIR")) /
                                        "tests/fuzz/corpus/rgbd_episode/coco_rle");
  const std::string from = "\"frame_name_format\": \"%06d.png\"";
  const size_t at = input.find(from);
  ASSERT_NE(at, std::string::npos);
  input.replace(at, from.size(), "\"frame_name_format\": \"%06d.gnp\"");
  testing::TempDir dir;
  const Status s = fuzz::IngestPackedFolder(input, dir.path());
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput) << s.message();
  EXPECT_NE(s.message().find("rgb/000000.gnp is missing"), std::string::npos) << s.message();
}

// A count of more than 7 characters shifted a 64-bit value by 5 x 13 bits (undefined; UBSan stops
// there), and a run above 2^32 - 1 was truncated to a wrong one. Hand-made.
TEST(CocoRle, OverlongCountsAreErrors) {
  auto shifted = DecodeCocoRleString("ooooooooooooo0");
  ASSERT_FALSE(shifted.ok());
  EXPECT_NE(shifted.status().message().find("more than 7 characters"), std::string::npos)
      << shifted.status().message();
  auto big = DecodeCocoRleString("oooooo?");  // 2^34 - 1
  ASSERT_FALSE(big.ok());
  EXPECT_NE(big.status().message().find("above 2^32 - 1"), std::string::npos)
      << big.status().message();
}

}  // namespace
}  // namespace giftprep::ingest

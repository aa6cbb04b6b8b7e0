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

}  // namespace
}  // namespace giftprep::ingest

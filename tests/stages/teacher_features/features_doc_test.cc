// features.json: what the stage writes reads back the same; bad fields name the file and key.
#include "stages/teacher_features/features_doc.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

namespace giftprep::teacher_features {
namespace {

using nlohmann::json;

FeaturesDoc SampleDoc() {
  FeaturesDoc d;
  d.episode_id = "world/pick_0";
  d.teacher_id = "builtin-geometry-v1";
  d.teacher = "builtin";
  d.teacher_grid_height = 37;
  d.teacher_grid_width = 37;
  d.dim = 64;
  d.grid_height = 16;
  d.grid_width = 16;
  d.views = {"agentview", "wrist"};
  d.resample = "bilinear";
  d.dtype = DType::kBF16;
  d.frames = 4;
  d.per_view["agentview"] = {3, 0.01171875};
  d.per_view["wrist"] = {0, 0.0};
  d.max_abs = 70000.5;
  d.fp16_overflow = Fp16Overflow{2, 70000.5};
  return d;
}

void ExpectError(const json& j, const std::string& part) {
  auto read = ParseFeaturesDoc(j, "tf/features.json");
  ASSERT_FALSE(read.ok()) << "accepted: " << j.dump();
  EXPECT_NE(read.status().message().find("tf/features.json: " + part), std::string::npos)
      << read.status().message();
}

TEST(FeaturesDoc, WhatIsWrittenReadsBackTheSame) {
  const json written = ToJson(SampleDoc());
  auto read = ParseFeaturesDoc(written, "features.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_EQ(ToJson(*read), written);
  EXPECT_EQ(read->dtype, DType::kBF16);
  ASSERT_TRUE(read->fp16_overflow.has_value());
  EXPECT_EQ(read->fp16_overflow->frame, 2);
  EXPECT_EQ(written["teacher_grid"], json({37, 37}));
}

TEST(FeaturesDoc, NoOverflowIsNull) {
  FeaturesDoc d = SampleDoc();
  d.fp16_overflow.reset();
  EXPECT_TRUE(ToJson(d)["fp16_overflow"].is_null());
  auto read = ParseFeaturesDoc(ToJson(d), "features.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_FALSE(read->fp16_overflow.has_value());
}

TEST(FeaturesDoc, AnInfiniteMaximumIsWrittenAsNullAndReadBackInfinite) {
  FeaturesDoc d = SampleDoc();
  d.max_abs = std::numeric_limits<double>::infinity();
  const json reparsed = json::parse(ToJson(d).dump());
  EXPECT_TRUE(reparsed["max_abs"].is_null());
  auto read = ParseFeaturesDoc(reparsed, "features.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_TRUE(std::isinf(read->max_abs));
}

TEST(FeaturesDoc, TheHeaderHasNoPerFrameFields) {
  const json header = HeaderJson(SampleDoc());
  EXPECT_FALSE(header.contains("per_view"));
  EXPECT_FALSE(header.contains("max_abs"));
  EXPECT_FALSE(header.contains("fp16_overflow"));
  EXPECT_EQ(header["frames"], 4);
}

TEST(FeaturesDoc, BadFieldsNameTheirKey) {
  json j = ToJson(SampleDoc());
  j["dtype"] = "F32";
  ExpectError(j, "dtype: 'F32' is neither F16 nor BF16");
  j = ToJson(SampleDoc());
  j["dim"] = 0;
  ExpectError(j, "dim: 0 is not 1..65536");
  j = ToJson(SampleDoc());
  j["grid"] = {16, 0};
  ExpectError(j, "grid: [16,0] is not [h, w]");
  j = ToJson(SampleDoc());
  j["teacher_grid"] = "37x37";
  ExpectError(j, "teacher_grid: expected an array");
  j = ToJson(SampleDoc());
  j["per_view"]["agentview"].erase("invalid_fraction");
  ExpectError(j, "per_view.agentview.invalid_fraction: required key is missing");
  j = ToJson(SampleDoc());
  j["fp16_overflow"] = {{"frame", "two"}, {"max_abs", 1.0}};
  ExpectError(j, "fp16_overflow.frame: expected an integer");
  j = ToJson(SampleDoc());
  j["schema"] = "giftprep.cache";
  ExpectError(j, "schema: 'giftprep.cache' is not giftprep.teacher_features");
}

}  // namespace
}  // namespace giftprep::teacher_features

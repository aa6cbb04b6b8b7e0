// ingest options: the section is a mapping without keys.
#include "stages/ingest/ingest_options.h"

#include <gtest/gtest.h>

#include "pipeline/yaml_schema.h"

namespace giftprep::ingest {
namespace {

using nlohmann::json;

TEST(IngestOptions, TheSectionIsAMappingWithoutKeys) {
  const json schema = IngestOptionsSchema();
  EXPECT_EQ(schema["properties"], json::object());
  EXPECT_EQ(schema["additionalProperties"], false);
  EXPECT_EQ(SchemaDefaults(schema).dump(), "{}");
  EXPECT_TRUE(ParseIngestOptions(json::object()).ok());
  EXPECT_EQ(ParseIngestOptions(json::array()).status().message(),
            "ingest: expected a mapping, got []");
}

}  // namespace
}  // namespace giftprep::ingest

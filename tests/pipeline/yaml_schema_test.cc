#include "pipeline/yaml_schema.h"

#include <gtest/gtest.h>

namespace giftprep {
namespace {

using nlohmann::json;

const json kSchema = json::parse(R"({
  "type": "object", "additionalProperties": false, "required": ["version"],
  "properties": {
    "version": {"type": "integer"},
    "affordance": {"type": "object", "additionalProperties": false, "properties": {
      "slots": {"type": "integer", "minimum": 1, "maximum": 16, "default": 4},
      "layout": {"type": "string", "enum": ["columns", "columns_interleaved", "rows"],
                 "default": "columns"},
      "threshold": {"type": "number", "exclusiveMinimum": 0, "default": 0.5},
      "symmetric": {"type": "boolean", "default": false}}},
    "names": {"type": "array", "minItems": 1, "maxItems": 3, "items": {"type": "string"}}
  }})");

StatusOr<json> Validate(const std::string& yaml) {
  auto node = ParseYaml(yaml, "giftprep.yaml");
  if (!node.ok()) return node.status();
  return ValidateYaml(*node, kSchema, "giftprep.yaml");
}

std::string ErrorOf(const std::string& yaml) {
  auto r = Validate(yaml);
  EXPECT_FALSE(r.ok()) << "accepted: " << yaml;
  return r.ok() ? "" : r.status().message();
}

TEST(YamlSchema, FillsDefaultsIncludingAbsentSections) {
  auto r = Validate("version: 1\n");
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ((*r)["affordance"]["slots"], 4);
  EXPECT_EQ((*r)["affordance"]["layout"], "columns");
  EXPECT_EQ((*r)["affordance"]["symmetric"], false);
}

TEST(YamlSchema, ExplicitDefaultEqualsImplicit) {
  auto a = Validate("version: 1\n");
  auto b = Validate("version: 1\naffordance:\n  slots: 4\n");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->dump(), b->dump());
}

TEST(YamlSchema, RangeErrorNamesFileLineKeyValueAndRule) {
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  slots: 0\n"),
            "giftprep.yaml:3: affordance.slots: 0 is not in [1, 16]");
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  threshold: 0\n"),
            "giftprep.yaml:3: affordance.threshold: 0 must be greater than 0");
}

TEST(YamlSchema, UnknownKeySuggestsTheClosest) {
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  slot: 5\n"),
            "giftprep.yaml:3: affordance.slot: unknown key (did you mean 'slots'?)");
  const std::string far = ErrorOf("version: 1\nzzzzzzzz: 1\n");
  EXPECT_NE(far.find("zzzzzzzz: unknown key; known keys: affordance, names, version"),
            std::string::npos)
      << far;
}

TEST(YamlSchema, WrongTypesAreNamed) {
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  slots: four\n"),
            "giftprep.yaml:3: affordance.slots: expected an integer, got \"four\"");
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  slots: \"4\"\n"),
            "giftprep.yaml:3: affordance.slots: expected an integer, got the string \"4\"");
  EXPECT_EQ(ErrorOf("version: 1\naffordance: [1, 2]\n"),
            "giftprep.yaml:2: affordance: expected a mapping, got a list");
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  symmetric: maybe\n"),
            "giftprep.yaml:3: affordance.symmetric: expected true or false, got \"maybe\"");
}

TEST(YamlSchema, EnumAndListRules) {
  EXPECT_EQ(ErrorOf("version: 1\naffordance:\n  layout: column\n"),
            "giftprep.yaml:3: affordance.layout: 'column' is not one of columns, "
            "columns_interleaved, rows (did you mean 'columns'?)");
  EXPECT_EQ(ErrorOf("version: 1\nnames: []\n"),
            "giftprep.yaml:2: names: needs at least 1 entries, has 0");
  EXPECT_EQ(ErrorOf("version: 1\nnames: [a, b, c, d]\n"),
            "giftprep.yaml:2: names: takes at most 3 entries, has 4");
  EXPECT_EQ(ErrorOf("version: 1\nnames: [a, [b]]\n"),
            "giftprep.yaml:2: names[1]: expected a string, got a list");
}

TEST(YamlSchema, MissingRequiredKey) {
  EXPECT_EQ(ErrorOf("affordance: {}\n"), "giftprep.yaml:1: version: required key is missing");
}

TEST(YamlSchema, MalformedYamlGivesLineAndColumn) {
  const std::string e = ErrorOf("version: 1\naffordance:\n  slots: [1, 2\n");
  EXPECT_TRUE(e.starts_with("giftprep.yaml:")) << e;
  EXPECT_NE(e.find("malformed YAML"), std::string::npos) << e;
}

TEST(YamlSchema, NumbersKeepIntegers) {
  auto r = Validate("version: 1\naffordance:\n  threshold: 2\n");
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE((*r)["affordance"]["threshold"].is_number_integer());
  r = Validate("version: 1\naffordance:\n  threshold: 0.25\n");
  ASSERT_TRUE(r.ok());
  EXPECT_DOUBLE_EQ((*r)["affordance"]["threshold"].get<double>(), 0.25);
}

TEST(ClosestMatch, OnlySuggestsNearWords) {
  EXPECT_EQ(ClosestMatch("afordance", {"affordance", "replay"}), "affordance");
  EXPECT_EQ(ClosestMatch("xyz", {"affordance", "replay"}), "");
}

}  // namespace
}  // namespace giftprep

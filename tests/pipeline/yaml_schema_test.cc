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

// An untyped section (any keys) under the root, where aliases could build anything.
const json kOpenSchema = json::parse(R"({"type": "object", "properties": {
  "version": {"type": "integer"}}, "additionalProperties": true})");

StatusOr<json> ValidateOpen(const std::string& yaml) {
  auto node = ParseYaml(yaml, "giftprep.yaml");
  if (!node.ok()) return node.status();
  return ValidateYaml(*node, kOpenSchema, "giftprep.yaml");
}

TEST(YamlSchema, AliasExpansionIsBounded) {
  // Nine levels of ten aliases each: 10^9 values from a document of a few hundred bytes.
  std::string doc = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i <= 9; ++i) {
    const std::string prev = "*a" + std::to_string(i - 1);
    doc += "a" + std::to_string(i) + ": &a" + std::to_string(i) + " [";
    for (int j = 0; j < 10; ++j) doc += (j ? ", " : "") + prev;
    doc += "]\n";
  }
  auto r = ValidateOpen(doc);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("expands to more than 100000 values"), std::string::npos)
      << r.status().message();
  EXPECT_TRUE(r.status().message().starts_with("giftprep.yaml:")) << r.status().message();
  // A few aliases, as a user writes them to share a block, are fine.
  r = ValidateOpen("base: &b {k: 1, m: [1, 2]}\nfirst: *b\nsecond: *b\n");
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ((*r)["second"]["m"][1], 2);
}

TEST(YamlSchema, DeepNestingIsAnErrorNotAStackOverflow) {
  const std::string deep = "deep: " + std::string(100, '[') + std::string(100, ']') + "\n";
  auto r = ValidateOpen(deep);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("nested"), std::string::npos) << r.status().message();
  // An alias to the mapping that holds it would make the tree endless.
  r = ValidateOpen("loop: &self {again: *self}\n");
  EXPECT_FALSE(r.ok());
}

TEST(ClosestMatch, OnlySuggestsNearWords) {
  EXPECT_EQ(ClosestMatch("afordance", {"affordance", "replay"}), "affordance");
  EXPECT_EQ(ClosestMatch("xyz", {"affordance", "replay"}), "");
}

}  // namespace
}  // namespace giftprep

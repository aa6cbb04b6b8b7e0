// The field table: one declaration per field gives the schema (types, bounds, defaults from the
// struct), the parse (the same bounds) and the write-back.
#include "pipeline/options.h"

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "pipeline/yaml_schema.h"

namespace giftprep::options {
namespace {

using nlohmann::json;

enum class Color { kRed, kBlue };

struct Item {
  std::string name;
  int weight = 1;
};

struct Toy {
  int count = 3;
  double ratio = 0.25;
  double threshold = 0;
  bool enabled = true;
  std::string label = "x";
  std::vector<int> groups;
  std::map<std::string, std::string> aliases;
  Color color = Color::kBlue;
  struct Inner {
    double low_m = 0.1;
  } inner;
  std::vector<Item> items;
};

FieldTable<Item> ItemTable() {
  FieldTable<Item> t("");
  t.Field("name", &Item::name, {.required = true});
  t.Field("weight", &Item::weight, {.min = 0});
  return t;
}

FieldTable<Toy> ToyTable() {
  FieldTable<Toy> t("toy", "A toy section.");
  t.Field("count", &Toy::count, {.doc = "How many.", .min = 1, .max = 16});
  t.Field("ratio", &Toy::ratio, {.max = 1, .above = 0});
  t.Field("threshold", &Toy::threshold, {.min = 0, .max = 1, .integer_default = true});
  t.Field("enabled", &Toy::enabled);
  t.Field("label", &Toy::label, {.one_of = {"x", "y"}});
  t.Field("groups", &Toy::groups, {.min = 0, .max = 5});
  t.Field("aliases", &Toy::aliases);
  t.Choice("color", &Toy::color, {{"red", Color::kRed}, {"blue", Color::kBlue}});
  t.Group("inner", "Nested values.");
  t.Field("inner.low_m", [](auto& o) -> auto& { return o.inner.low_m; }, {.min = 0});
  t.Records("items", &Toy::items, ItemTable());
  return t;
}

TEST(FieldTable, SchemaCarriesTypesBoundsAndTheStructDefaults) {
  const json schema = ToyTable().Schema();
  EXPECT_EQ(schema["type"], "object");
  EXPECT_EQ(schema["additionalProperties"], false);
  EXPECT_EQ(schema["description"], "A toy section.");
  const json& p = schema["properties"];
  EXPECT_EQ(p["count"], json::parse(R"({"type": "integer", "minimum": 1, "maximum": 16,
                                        "default": 3, "description": "How many."})"));
  EXPECT_EQ(p["ratio"].dump(),
            R"({"default":0.25,"exclusiveMinimum":0.0,"maximum":1.0,"type":"number"})");
  // The default keeps the JSON type it was declared with: 0, not 0.0.
  EXPECT_EQ(p["threshold"]["default"].dump(), "0");
  EXPECT_EQ(p["enabled"], json::parse(R"({"type": "boolean", "default": true})"));
  EXPECT_EQ(p["label"], json::parse(R"({"type": "string", "enum": ["x", "y"], "default": "x"})"));
  EXPECT_EQ(p["groups"], json::parse(R"({"type": "array", "default": [],
                                         "items": {"type": "integer", "minimum": 0, "maximum": 5}})"));
  EXPECT_EQ(p["aliases"], json::parse(R"({"type": "object", "default": {},
                                          "additionalProperties": {"type": "string"}})"));
  EXPECT_EQ(p["color"], json::parse(R"({"type": "string", "enum": ["red", "blue"],
                                        "default": "blue"})"));
  EXPECT_EQ(p["inner"], json::parse(R"({"type": "object", "additionalProperties": false,
                                        "description": "Nested values.",
                                        "properties": {"low_m": {"type": "number", "minimum": 0.0,
                                                                 "default": 0.1}}})"));
  const json& item = p["items"]["items"];
  EXPECT_EQ(item["required"], json::array({"name"}));
  EXPECT_FALSE(item["properties"]["name"].contains("default"));
  EXPECT_EQ(p["items"]["default"], json::array());
}

TEST(FieldTable, ResolvedDefaultsParseToTheStructDefaults) {
  const FieldTable<Toy> table = ToyTable();
  const json defaults = SchemaDefaults(table.Schema());
  auto parsed = table.Parse(defaults);
  ASSERT_TRUE(parsed.ok()) << parsed.status().message();
  EXPECT_EQ(table.ToJson(*parsed), table.ToJson(Toy{}));
  EXPECT_EQ(table.ToJson(Toy{}), defaults);
}

TEST(FieldTable, ParseReadsEveryKind) {
  const json section = json::parse(R"({
      "count": 5, "ratio": 1, "threshold": 0.5, "enabled": false, "label": "y",
      "groups": [1, 2], "aliases": {"a*": "b"}, "color": "red", "inner": {"low_m": 2},
      "items": [{"name": "n", "weight": 4}, {"name": "m"}]})");
  auto o = ToyTable().Parse(section);
  ASSERT_TRUE(o.ok()) << o.status().message();
  EXPECT_EQ(o->count, 5);
  EXPECT_EQ(o->ratio, 1.0);
  EXPECT_EQ(o->threshold, 0.5);
  EXPECT_FALSE(o->enabled);
  EXPECT_EQ(o->label, "y");
  EXPECT_EQ(o->groups, (std::vector<int>{1, 2}));
  EXPECT_EQ(o->aliases.at("a*"), "b");
  EXPECT_EQ(o->color, Color::kRed);
  EXPECT_EQ(o->inner.low_m, 2.0);
  ASSERT_EQ(o->items.size(), 2U);
  EXPECT_EQ(o->items[0].weight, 4);
  EXPECT_EQ(o->items[1].name, "m");
  EXPECT_EQ(o->items[1].weight, 1);  // absent: the default
  EXPECT_EQ(ToyTable().ToJson(*o)["items"][0], json::parse(R"({"name": "n", "weight": 4})"));
}

// Each failure names the full field, the value and the rule, worded as the schema validator
// words the same rule.
TEST(FieldTable, ParseAppliesTheSchemasRules) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"count": 0})", "toy.count: 0 is not in [1, 16]"},
      {R"({"count": 2.5})", "toy.count: expected an integer, got 2.5"},
      {R"({"count": 3000000000})", "toy.count: 3000000000 is not in [1, 16]"},
      {R"({"ratio": 0})", "toy.ratio: 0 must be greater than 0"},
      {R"({"ratio": 1.5})", "toy.ratio: 1.5 is above the maximum 1"},
      {R"({"inner": {"low_m": -1}})", "toy.inner.low_m: -1 is below the minimum 0"},
      {R"({"label": "z"})", "toy.label: 'z' is not one of x, y"},
      {R"({"color": "green"})", "toy.color: 'green' is not one of red, blue"},
      {R"({"groups": [1, 6]})", "toy.groups[1]: 6 is not in [0, 5]"},
      {R"({"enabled": 1})", "toy.enabled: expected true or false, got 1"},
      {R"({"aliases": {"a": 1}})", "toy.aliases.a: expected a string, got 1"},
      {R"({"items": [{"weight": 2}]})", "toy.items[0].name: required key is missing"},
      {R"({"items": [{"name": "n", "weight": -1}]})",
       "toy.items[0].weight: -1 is below the minimum 0"},
      {R"([1])", "toy: expected a mapping, got [1]"},
  };
  for (const auto& [text, message] : cases) {
    SCOPED_TRACE(text);
    auto o = ToyTable().Parse(json::parse(text));
    ASSERT_FALSE(o.ok());
    EXPECT_EQ(o.status().code(), StatusCode::kInvalidInput);
    EXPECT_EQ(o.status().message(), message);
  }
}

TEST(FieldTable, IntegersOutsideTheMembersTypeAreRefused) {
  struct Small {
    int8_t v = 0;
  };
  FieldTable<Small> t("s");
  t.Field("v", &Small::v);
  EXPECT_EQ(t.Parse(json::parse(R"({"v": 300})")).status().message(), "s.v: 300 is out of range");
  EXPECT_EQ(t.Parse(json::parse(R"({"v": -7})"))->v, -7);
}

TEST(CrossFieldRules, NameBothFieldsAndValues) {
  EXPECT_TRUE(CheckAtMost("a.low", 0.3, "a.high", 0.3).ok());
  EXPECT_EQ(CheckAtMost("a.low", 0.7, "a.high", 0.3).message(),
            "a.low: 0.7 must be <= a.high (0.3)");
  EXPECT_TRUE(CheckBelow("a.low", 0.1, "a.high", 0.3).ok());
  EXPECT_EQ(CheckBelow("a.low", 0.3, "a.high", 0.3).message(), "a.low: 0.3 must be < a.high (0.3)");
}

}  // namespace
}  // namespace giftprep::options

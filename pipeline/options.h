// Typed stage options, each field declared once. A stage keeps its config section as a plain
// struct whose default member initialisers are the defaults, and lists its fields in a
// FieldTable: key, member, bounds, description. From that one list come
//   - the section's JSON Schema (the engine fills defaults and checks types and ranges from it
//     when the workspace opens), with each default read from a default-constructed struct;
//   - Parse, which reads a resolved section back into the struct and applies the same bounds;
//   - ToJson, the struct written back in the resolved section's shape.
// Rules that relate two fields live in the struct's own Validate(), written with the helpers at
// the end, so their messages name every field involved, its value and the rule.
//
//   struct CacheOptions { int64_t shards = 64; };
//   const FieldTable<CacheOptions> table = FieldTable<CacheOptions>("cache", "The cache.")
//       .Field("shards", &CacheOptions::shards, {.doc = "Shard folders.", .min = 1, .max = 99999});
//
// Members are named by a member pointer or, inside nested structs, by a generic accessor
// `[](auto& o) -> auto& { return o.estimator.icp.loss_scale_m; }` (it must accept a const struct).
#pragma once

#include <algorithm>
#include <concepts>
#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"

namespace giftprep::options {

// What a field allows, in JSON Schema terms. For a list the bounds apply to each item.
struct FieldSpec {
  std::string doc;                  // "description"; empty = none
  std::optional<double> min;        // "minimum"
  std::optional<double> max;        // "maximum"
  std::optional<double> above;      // "exclusiveMinimum"
  std::vector<std::string> one_of;  // "enum", for a string kept as a string
  bool required = false;            // no default: the key must be written
  // A number field whose default has been an integer in the resolved config since it was first
  // released (0, not 0.0): the resolved config enters fingerprints, so its JSON type must stay.
  bool integer_default = false;
};

// "0.7", "1e-06": numbers in messages, as the schema validator writes them.
std::string FormatNumber(double v);

// The bounds as schema keywords, written as integers for an integer field.
nlohmann::json BoundsSchema(const FieldSpec& spec, bool integer);
// "F: 0 is not in [1, 16]" and the like, worded as the schema validator words them (bounds of an
// integer field as integers), when the number `v` is outside the spec's bounds.
[[nodiscard]] Status CheckBounds(const nlohmann::json& v, const FieldSpec& spec, bool integer,
                                 const std::string& field);

// How one value type is written in the schema, read from JSON and written back. Specialise it
// next to a struct whose member has a type this file does not know (an Eigen vector).
template <typename V>
struct Codec;

template <>
struct Codec<bool> {
  static nlohmann::json Schema(const FieldSpec&) { return {{"type", "boolean"}}; }
  static nlohmann::json ToJson(bool v) { return v; }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec&,
                                   const std::string& field, bool& out) {
    if (!j.is_boolean()) return InvalidInput(field + ": expected true or false, got " + j.dump());
    out = j.get<bool>();
    return Status::Ok();
  }
};

template <typename I>
requires(std::integral<I> && !std::same_as<I, bool>) struct Codec<I> {
  static nlohmann::json Schema(const FieldSpec& spec) {
    nlohmann::json s = BoundsSchema(spec, /*integer=*/true);
    s["type"] = "integer";
    return s;
  }
  static nlohmann::json ToJson(I v) { return v; }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec& spec,
                                   const std::string& field, I& out) {
    if (!j.is_number_integer())
      return InvalidInput(field + ": expected an integer, got " + j.dump());
    GP_RETURN_IF_ERROR(CheckBounds(j, spec, /*integer=*/true, field));
    const bool fits = j.is_number_unsigned() ? std::in_range<I>(j.get<uint64_t>())
                                             : std::in_range<I>(j.get<int64_t>());
    if (!fits) return InvalidInput(field + ": " + j.dump() + " is out of range");
    out = j.get<I>();
    return Status::Ok();
  }
};

template <>
struct Codec<double> {
  static nlohmann::json Schema(const FieldSpec& spec) {
    nlohmann::json s = BoundsSchema(spec, /*integer=*/false);
    s["type"] = "number";
    return s;
  }
  static nlohmann::json ToJson(double v) { return v; }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec& spec,
                                   const std::string& field, double& out) {
    if (!j.is_number()) return InvalidInput(field + ": expected a number, got " + j.dump());
    GP_RETURN_IF_ERROR(CheckBounds(j, spec, /*integer=*/false, field));
    out = j.get<double>();
    return Status::Ok();
  }
};

template <>
struct Codec<std::string> {
  static nlohmann::json Schema(const FieldSpec& spec) {
    nlohmann::json s = {{"type", "string"}};
    if (!spec.one_of.empty()) s["enum"] = spec.one_of;
    return s;
  }
  static nlohmann::json ToJson(const std::string& v) { return v; }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec& spec,
                                   const std::string& field, std::string& out);
};

template <typename V>
struct Codec<std::vector<V>> {
  static nlohmann::json Schema(const FieldSpec& spec) {
    return {{"type", "array"}, {"items", Codec<V>::Schema(spec)}};
  }
  static nlohmann::json ToJson(const std::vector<V>& v) {
    nlohmann::json out = nlohmann::json::array();
    for (const V& item : v) out.push_back(Codec<V>::ToJson(item));
    return out;
  }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec& spec,
                                   const std::string& field, std::vector<V>& out) {
    if (!j.is_array()) return InvalidInput(field + ": expected a list, got " + j.dump());
    std::vector<V> items(j.size());
    for (size_t i = 0; i < j.size(); ++i) {
      GP_RETURN_IF_ERROR(
          Codec<V>::Read(j[i], spec, field + "[" + std::to_string(i) + "]", items[i]));
    }
    out = std::move(items);
    return Status::Ok();
  }
};

template <typename V>
struct Codec<std::map<std::string, V>> {
  static nlohmann::json Schema(const FieldSpec& spec) {
    return {{"type", "object"}, {"additionalProperties", Codec<V>::Schema(spec)}};
  }
  static nlohmann::json ToJson(const std::map<std::string, V>& m) {
    nlohmann::json out = nlohmann::json::object();
    for (const auto& [k, v] : m) out[k] = Codec<V>::ToJson(v);
    return out;
  }
  [[nodiscard]] static Status Read(const nlohmann::json& j, const FieldSpec& spec,
                                   const std::string& field, std::map<std::string, V>& out) {
    if (!j.is_object()) return InvalidInput(field + ": expected a mapping, got " + j.dump());
    std::map<std::string, V> m;
    for (const auto& [k, v] : j.items())
      GP_RETURN_IF_ERROR(Codec<V>::Read(v, spec, field + "." + k, m[k]));
    out = std::move(m);
    return Status::Ok();
  }
};

template <typename Options>
class FieldTable {
 public:
  // The type of the member an accessor names.
  template <typename F>
  using Member = std::remove_cvref_t<std::invoke_result_t<F, Options&>>;

  // `section`: the config section ("affordance"), the prefix of every field in messages; empty
  // for the item table of a list of records, whose prefix comes with each item.
  explicit FieldTable(std::string section, std::string doc = "")
      : section_(std::move(section)), doc_(std::move(doc)) {}

  // A description for the nested mapping `key` (its fields create it).
  FieldTable& Group(const std::string& key, std::string doc) {
    groups_[key] = std::move(doc);
    return *this;
  }

  // A field of a type Codec knows (bool, integers, double, string, lists and string maps of them).
  template <typename F>
  FieldTable& Field(std::string key, F member, FieldSpec spec = {}) {
    using V = Member<F>;
    nlohmann::json schema = Codec<V>::Schema(spec);
    if (!spec.required) {
      nlohmann::json d = Codec<V>::ToJson(std::invoke(member, Defaults()));
      schema["default"] = spec.integer_default ? nlohmann::json(d.get<int64_t>()) : d;
    }
    auto read = [member, spec](const nlohmann::json& j, const std::string& field, Options& o) {
      return Codec<V>::Read(j, spec, field, std::invoke(member, o));
    };
    auto write = [member](const Options& o) { return Codec<V>::ToJson(std::invoke(member, o)); };
    return Add(std::move(key), std::move(schema), spec, read, write);
  }

  // A C++ enum written as one of `names` in the config.
  template <typename F, typename E = Member<F>>
  FieldTable& Choice(std::string key, F member, std::vector<std::pair<std::string, E>> names,
                     FieldSpec spec = {}) {
    for (const auto& [name, unused] : names) spec.one_of.push_back(name);
    nlohmann::json schema = Codec<std::string>::Schema(spec);
    auto name_of = [names](E v) {
      for (const auto& [name, value] : names) {
        if (value == v) return name;
      }
      return std::string("?");
    };
    if (!spec.required) schema["default"] = name_of(std::invoke(member, Defaults()));
    auto read = [member, spec, names](const nlohmann::json& j, const std::string& field,
                                      Options& o) -> Status {
      std::string name;
      GP_RETURN_IF_ERROR(Codec<std::string>::Read(j, spec, field, name));
      for (const auto& [n, value] : names) {
        if (n == name) std::invoke(member, o) = value;
      }
      return Status::Ok();
    };
    auto write = [member, name_of](const Options& o) {
      return nlohmann::json(name_of(std::invoke(member, o)));
    };
    return Add(std::move(key), std::move(schema), spec, read, write);
  }

  // A list of records, each item a mapping described by `items` (copied).
  template <typename F, typename Item>
  FieldTable& Records(std::string key, F member, const FieldTable<Item>& items,
                      FieldSpec spec = {}) {
    nlohmann::json schema = {{"type", "array"}, {"items", items.Schema()}};
    auto write = [member, items](const Options& o) {
      nlohmann::json out = nlohmann::json::array();
      for (const Item& item : std::invoke(member, o)) out.push_back(items.ToJson(item));
      return out;
    };
    if (!spec.required) schema["default"] = write(Defaults());
    auto read = [member, items](const nlohmann::json& j, const std::string& field,
                                Options& o) -> Status {
      if (!j.is_array()) return InvalidInput(field + ": expected a list, got " + j.dump());
      std::vector<Item> out(j.size());
      for (size_t i = 0; i < j.size(); ++i) {
        GP_RETURN_IF_ERROR(items.ReadInto(j[i], field + "[" + std::to_string(i) + "]", out[i]));
      }
      std::invoke(member, o) = std::move(out);
      return Status::Ok();
    };
    return Add(std::move(key), std::move(schema), spec, read, write);
  }

  // The section's JSON Schema: a mapping without unknown keys, defaults from Options{}.
  nlohmann::json Schema() const {
    nlohmann::json root = ObjectSchema(doc_);
    for (const auto& [key, doc] : groups_) Node(root, key) = ObjectSchema(doc);
    for (const Entry& e : entries_) {
      const auto [parent, name] = Split(e.key);
      nlohmann::json& object = parent.empty() ? root : Node(root, parent);
      object["properties"][name] = e.schema;
      if (e.required) object["required"].push_back(name);
    }
    return root;
  }

  // Reads a resolved section (every key filled by the schema's defaults); a key it lacks keeps
  // its default. Types and bounds are checked as the schema checks them.
  [[nodiscard]] StatusOr<Options> Parse(const nlohmann::json& section) const {
    Options out;
    GP_RETURN_IF_ERROR(ReadInto(section, section_, out));
    return out;
  }

  [[nodiscard]] Status ReadInto(const nlohmann::json& object, const std::string& prefix,
                                Options& out) const {
    if (!object.is_object())
      return InvalidInput(prefix + ": expected a mapping, got " + object.dump());
    for (const Entry& e : entries_) {
      const std::string field = prefix.empty() ? e.key : prefix + "." + e.key;
      const nlohmann::json& value = LookupDotted(object, e.key);
      if (value.is_null()) {
        if (e.required) return InvalidInput(field + ": required key is missing");
        continue;
      }
      GP_RETURN_IF_ERROR(e.read(value, field, out));
    }
    return Status::Ok();
  }

  // The options in the shape of the resolved section.
  nlohmann::json ToJson(const Options& o) const {
    nlohmann::json out = nlohmann::json::object();
    for (const Entry& e : entries_) {
      const auto [parent, name] = Split(e.key);
      nlohmann::json* object = &out;
      for (const std::string& part : Parts(parent)) object = &(*object)[part];
      (*object)[name] = e.write(o);
    }
    return out;
  }

 private:
  struct Entry {
    std::string key;  // dotted, relative to the section
    nlohmann::json schema;
    bool required = false;
    std::function<Status(const nlohmann::json&, const std::string&, Options&)> read;
    std::function<nlohmann::json(const Options&)> write;
  };

  static const Options& Defaults() {
    static const Options kDefaults{};
    return kDefaults;
  }

  template <typename Read, typename Write>
  FieldTable& Add(std::string key, nlohmann::json schema, const FieldSpec& spec, Read read,
                  Write write) {
    if (!spec.doc.empty()) schema["description"] = spec.doc;
    entries_.push_back({std::move(key), std::move(schema), spec.required, read, write});
    return *this;
  }

  static nlohmann::json ObjectSchema(const std::string& doc) {
    nlohmann::json s = {{"type", "object"},
                        {"additionalProperties", false},
                        {"properties", nlohmann::json::object()}};
    if (!doc.empty()) s["description"] = doc;
    return s;
  }

  static std::vector<std::string> Parts(const std::string& dotted) {
    std::vector<std::string> parts;
    for (size_t start = 0; start < dotted.size();) {
      const size_t dot = std::min(dotted.find('.', start), dotted.size());
      parts.push_back(dotted.substr(start, dot - start));
      start = dot + 1;
    }
    return parts;
  }

  // "closure.command_open_below" -> {"closure", "command_open_below"}.
  static std::pair<std::string, std::string> Split(const std::string& dotted) {
    const size_t dot = dotted.rfind('.');
    if (dot == std::string::npos) return {"", dotted};
    return {dotted.substr(0, dot), dotted.substr(dot + 1)};
  }

  // The object schema of the nested mapping `dotted` under `root`, created as needed.
  static nlohmann::json& Node(nlohmann::json& root, const std::string& dotted) {
    nlohmann::json* node = &root;
    for (const std::string& part : Parts(dotted)) {
      nlohmann::json& child = (*node)["properties"][part];
      if (child.is_null()) child = ObjectSchema("");
      node = &child;
    }
    return *node;
  }

  std::string section_;
  std::string doc_;
  std::map<std::string, std::string> groups_;
  std::vector<Entry> entries_;
};

// Cross-field rules. Each names both fields with their values:
//   "affordance.closure.command_open_below: 0.7 must be <= affordance.closure.command_close_above
//   (0.3)"
[[nodiscard]] Status CheckAtMost(const std::string& low_field, double low,
                                 const std::string& high_field, double high);
[[nodiscard]] Status CheckBelow(const std::string& low_field, double low,
                                const std::string& high_field, double high);

}  // namespace giftprep::options

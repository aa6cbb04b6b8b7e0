#include "pipeline/yaml_schema.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <sstream>

namespace giftprep {

using nlohmann::json;

namespace {

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> prev(b.size() + 1);
  std::vector<size_t> cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      cur[j] =
          std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

std::string FormatNumber(const json& v) {
  if (v.is_number_integer() || v.is_number_unsigned()) return v.dump();
  std::ostringstream os;
  os << v.get<double>();
  return os.str();
}

class Validator {
 public:
  explicit Validator(std::string file) : file_(std::move(file)) {}

  Status Fail(const YAML::Node& node, const std::string& path, const std::string& what) const {
    std::string where = file_;
    if (node.IsDefined() && node.Mark().line >= 0)
      where += ":" + std::to_string(node.Mark().line + 1);
    return InvalidInput(where + ": " + (path.empty() ? "(document)" : path) + ": " + what);
  }

  StatusOr<json> Convert(const YAML::Node& node, const json& schema, const std::string& path) {
    GP_RETURN_IF_ERROR(Visit(node, path));
    const DepthGuard guard(depth_);
    const std::string type = schema.value("type", "");
    json out;
    if (type == "object") {
      GP_ASSIGN_OR_RETURN(out, ConvertObject(node, schema, path));
    } else if (type == "array") {
      GP_ASSIGN_OR_RETURN(out, ConvertArray(node, schema, path));
    } else if (type.empty()) {
      GP_ASSIGN_OR_RETURN(out, ConvertUntyped(node, path));
    } else {
      GP_ASSIGN_OR_RETURN(out, ConvertScalar(node, schema, type, path));
    }
    GP_RETURN_IF_ERROR(CheckEnum(node, schema, out, path));
    return out;
  }

 private:
  struct DepthGuard {
    explicit DepthGuard(size_t& depth) : depth(depth) { ++depth; }
    ~DepthGuard() { --depth; }
    DepthGuard(const DepthGuard&) = delete;
    DepthGuard& operator=(const DepthGuard&) = delete;
    size_t& depth;
  };

  // Aliases make a small document stand for a huge (or, through an anchor inside itself, an
  // endless) tree; each converted value counts, so such a document is an error, not a hang.
  Status Visit(const YAML::Node& node, const std::string& path) {
    if (++values_ > kMaxYamlValues) {
      return Fail(node, path,
                  "the document expands to more than " + std::to_string(kMaxYamlValues) +
                      " values (aliases repeating a large anchor?)");
    }
    if (depth_ >= kMaxYamlDepth) {
      return Fail(node, path, "nested more than " + std::to_string(kMaxYamlDepth) + " levels deep");
    }
    return Status::Ok();
  }

  static std::string Describe(const YAML::Node& node) {
    if (node.IsMap()) return "a mapping";
    if (node.IsSequence()) return "a list";
    if (node.IsNull()) return "nothing (null)";
    if (node.Tag() == "!") return "the string \"" + node.Scalar() + "\"";
    return "\"" + node.Scalar() + "\"";
  }

  StatusOr<json> ConvertObject(const YAML::Node& node, const json& schema,
                               const std::string& path) {
    if (node.IsNull()) return SchemaDefaults(schema);  // "affordance:" with nothing under it
    if (!node.IsMap()) return Fail(node, path, "expected a mapping, got " + Describe(node));
    const json props = schema.value("properties", json::object());
    const json additional =
        schema.contains("additionalProperties") ? schema["additionalProperties"] : json(true);
    json out = json::object();
    for (const auto& kv : node) {
      const auto key = kv.first.as<std::string>();
      const std::string child_path = path.empty() ? key : path + "." + key;
      if (out.contains(key)) return Fail(kv.first, child_path, "key given twice");
      if (props.contains(key)) {
        GP_ASSIGN_OR_RETURN(out[key], Convert(kv.second, props[key], child_path));
      } else if (additional.is_object()) {
        GP_ASSIGN_OR_RETURN(out[key], Convert(kv.second, additional, child_path));
      } else if (additional.is_boolean() && additional.get<bool>()) {
        GP_ASSIGN_OR_RETURN(out[key], ConvertUntyped(kv.second, child_path));
      } else {
        std::vector<std::string> names;
        for (const auto& [name, unused] : props.items()) names.push_back(name);
        std::string msg = "unknown key";
        const std::string guess = ClosestMatch(key, names);
        if (!guess.empty()) {
          msg += " (did you mean '" + guess + "'?)";
        } else if (!names.empty()) {
          std::string all;
          for (const auto& n : names) all += (all.empty() ? "" : ", ") + n;
          msg += "; known keys: " + all;
        }
        return Fail(kv.first, child_path, msg);
      }
    }
    for (const auto& req : schema.value("required", json::array())) {
      const std::string key = req.get<std::string>();
      if (!out.contains(key)) {
        return Fail(node, path.empty() ? key : path + "." + key, "required key is missing");
      }
    }
    for (const auto& [key, sub] : props.items()) {
      if (out.contains(key)) continue;
      json d = SchemaDefaults(sub);
      if (!d.is_null()) out[key] = std::move(d);
    }
    return out;
  }

  StatusOr<json> ConvertArray(const YAML::Node& node, const json& schema, const std::string& path) {
    if (!node.IsSequence()) return Fail(node, path, "expected a list, got " + Describe(node));
    json out = json::array();
    const json items = schema.value("items", json::object());
    for (size_t i = 0; i < node.size(); ++i) {
      GP_ASSIGN_OR_RETURN(json v, Convert(node[i], items, path + "[" + std::to_string(i) + "]"));
      out.push_back(std::move(v));
    }
    if (schema.contains("minItems") && out.size() < schema["minItems"].get<size_t>()) {
      return Fail(node, path,
                  "needs at least " + schema["minItems"].dump() + " entries, has " +
                      std::to_string(out.size()));
    }
    if (schema.contains("maxItems") && out.size() > schema["maxItems"].get<size_t>()) {
      return Fail(node, path,
                  "takes at most " + schema["maxItems"].dump() + " entries, has " +
                      std::to_string(out.size()));
    }
    return out;
  }

  StatusOr<json> ConvertUntyped(const YAML::Node& node, const std::string& path) {
    GP_RETURN_IF_ERROR(Visit(node, path));
    const DepthGuard guard(depth_);
    if (node.IsMap()) {
      json out = json::object();
      for (const auto& kv : node) {
        const auto key = kv.first.as<std::string>();
        GP_ASSIGN_OR_RETURN(out[key], ConvertUntyped(kv.second, path + "." + key));
      }
      return out;
    }
    if (node.IsSequence()) {
      json out = json::array();
      for (size_t i = 0; i < node.size(); ++i) {
        GP_ASSIGN_OR_RETURN(json v, ConvertUntyped(node[i], path + "[" + std::to_string(i) + "]"));
        out.push_back(std::move(v));
      }
      return out;
    }
    if (node.IsNull()) return json();
    const std::string& s = node.Scalar();
    if (node.Tag() != "!") {
      if (auto b = ParseBool(s)) return json(*b);
      if (auto i = ParseInt(s)) return json(*i);
      if (auto d = ParseDouble(s)) return json(*d);
    }
    return json(s);
  }

  static std::optional<bool> ParseBool(const std::string& s) {
    if (s == "true" || s == "True" || s == "TRUE") return true;
    if (s == "false" || s == "False" || s == "FALSE") return false;
    return std::nullopt;
  }
  static std::optional<int64_t> ParseInt(const std::string& s) {
    if (s.empty()) return std::nullopt;
    errno = 0;
    char* end = nullptr;
    const auto v = std::strtoll(s.c_str(), &end, 10);  // NOLINT(google-runtime-int): its API
    if (errno != 0 || *end != '\0') return std::nullopt;
    return static_cast<int64_t>(v);
  }
  static std::optional<double> ParseDouble(const std::string& s) {
    if (s.empty()) return std::nullopt;
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(s.c_str(), &end);
    if (errno != 0 || *end != '\0' || !std::isfinite(v)) return std::nullopt;
    return v;
  }

  StatusOr<json> ConvertScalar(const YAML::Node& node, const json& schema, const std::string& type,
                               const std::string& path) {
    const bool plain_scalar = node.IsScalar() && node.Tag() != "!";
    json out;
    if (type == "string") {
      if (!node.IsScalar()) return Fail(node, path, "expected a string, got " + Describe(node));
      out = node.Scalar();
    } else if (type == "boolean") {
      auto b = plain_scalar ? ParseBool(node.Scalar()) : std::nullopt;
      if (!b) return Fail(node, path, "expected true or false, got " + Describe(node));
      out = *b;
    } else if (type == "integer") {
      auto i = plain_scalar ? ParseInt(node.Scalar()) : std::nullopt;
      if (!i) return Fail(node, path, "expected an integer, got " + Describe(node));
      out = *i;
    } else if (type == "number") {
      auto d = plain_scalar ? ParseDouble(node.Scalar()) : std::nullopt;
      if (!d) return Fail(node, path, "expected a number, got " + Describe(node));
      if (auto i = ParseInt(node.Scalar())) {
        out = *i;
      } else {
        out = *d;
      }
    } else {
      return Internal("schema at " + path + " has unsupported type '" + type + "'");
    }
    if (out.is_number()) GP_RETURN_IF_ERROR(CheckRange(node, schema, out, path));
    return out;
  }

  Status CheckRange(const YAML::Node& node, const json& schema, const json& v,
                    const std::string& path) const {
    const double x = v.get<double>();
    const bool has_min = schema.contains("minimum");
    const bool has_max = schema.contains("maximum");
    const bool below = has_min && x < schema["minimum"].get<double>();
    const bool above = has_max && x > schema["maximum"].get<double>();
    if (below || above) {
      if (has_min && has_max) {
        return Fail(node, path,
                    FormatNumber(v) + " is not in [" + FormatNumber(schema["minimum"]) + ", " +
                        FormatNumber(schema["maximum"]) + "]");
      }
      return Fail(
          node, path,
          FormatNumber(v) + (below ? " is below the minimum " + FormatNumber(schema["minimum"])
                                   : " is above the maximum " + FormatNumber(schema["maximum"])));
    }
    if (schema.contains("exclusiveMinimum") && x <= schema["exclusiveMinimum"].get<double>()) {
      return Fail(
          node, path,
          FormatNumber(v) + " must be greater than " + FormatNumber(schema["exclusiveMinimum"]));
    }
    return Status::Ok();
  }

  Status CheckEnum(const YAML::Node& node, const json& schema, const json& v,
                   const std::string& path) const {
    if (!schema.contains("enum")) return Status::Ok();
    std::vector<std::string> names;
    for (const auto& e : schema["enum"]) {
      if (e == v) return Status::Ok();
      names.push_back(e.is_string() ? e.get<std::string>() : e.dump());
    }
    std::string all;
    for (const auto& n : names) all += (all.empty() ? "" : ", ") + n;
    const std::string shown = v.is_string() ? v.get<std::string>() : v.dump();
    std::string msg = "'" + shown + "' is not one of " + all;
    const std::string guess = v.is_string() ? ClosestMatch(shown, names) : "";
    if (!guess.empty()) msg += " (did you mean '" + guess + "'?)";
    return Fail(node, path, msg);
  }

  std::string file_;
  size_t values_ = 0;
  size_t depth_ = 0;
};

}  // namespace

json SchemaDefaults(const json& schema) {
  if (schema.contains("default")) return schema["default"];
  if (schema.value("type", "") != "object" || !schema.contains("properties")) return {};
  if (!schema.value("required", json::array()).empty()) return {};
  json out = json::object();
  for (const auto& [key, sub] : schema["properties"].items()) {
    json d = SchemaDefaults(sub);
    if (!d.is_null()) out[key] = std::move(d);
  }
  return out;
}

std::string ClosestMatch(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_d = std::max<size_t>(2, word.size() / 3) + 1;
  for (const auto& c : candidates) {
    const size_t d = EditDistance(word, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  return best;
}

StatusOr<YAML::Node> ParseYaml(const std::string& text, const std::string& file_label) {
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return InvalidInput(file_label + ":" + std::to_string(e.mark.line + 1) + ":" +
                        std::to_string(e.mark.column + 1) + ": malformed YAML: " + e.msg);
  }
}

StatusOr<json> ValidateYaml(const YAML::Node& node, const json& schema,
                            const std::string& file_label, const std::string& path_prefix) {
  Validator v(file_label);
  try {
    return v.Convert(node, schema, path_prefix);
  } catch (const YAML::Exception& e) {
    return InvalidInput(file_label + ":" + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

}  // namespace giftprep

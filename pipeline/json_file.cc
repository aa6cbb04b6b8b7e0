#include "pipeline/json_file.h"

#include <memory>
#include <utility>
#include <vector>

#include "pipeline/fs.h"

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

StatusOr<json> ReadJsonFile(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  json doc = json::parse(text, nullptr, false);
  if (doc.is_discarded()) return InvalidInput(path.string() + ": not valid JSON");
  return doc;
}

StatusOr<json> ReadJsonFile(const fs::path& path, const JsonFileLimits& limits) {
  GP_ASSIGN_OR_RETURN(std::string text, ReadFileAtMost(path, limits.max_bytes, limits.what));
  json doc = json::parse(text, nullptr, false);
  if (doc.is_discarded()) return InvalidInput(path.string() + ": not valid JSON");
  if (!JsonDepthWithin(doc, limits.max_depth)) {
    return InvalidInput(path.string() + ": nests deeper than " + std::to_string(limits.max_depth) +
                        " levels");
  }
  return doc;
}

bool JsonDepthWithin(const json& doc, size_t max_depth) {
  std::vector<std::pair<const json*, size_t>> stack = {{&doc, 0}};
  while (!stack.empty()) {
    const auto [node, depth] = stack.back();
    stack.pop_back();
    if (!node->is_structured()) continue;
    if (depth + 1 > max_depth) return false;
    for (const json& child : *node) stack.emplace_back(&child, depth + 1);
  }
  return true;
}

Status CheckSchema(const json& doc, const std::string& where, std::string_view schema,
                   int version) {
  JsonFields f(doc, where);
  const auto name = f.Get<std::string>("schema");
  const auto found = f.Get<int64_t>("schema_version");
  GP_RETURN_IF_ERROR(f.status());
  if (name != schema) {
    return InvalidInput(where + ": schema: '" + name + "' is not " + std::string(schema));
  }
  if (found != version) {
    return InvalidInput(where + ": schema_version: " + std::to_string(found) + " is not " +
                        std::to_string(version) +
                        " (written by another giftprep: rebuild it with `giftprep make`)");
  }
  return Status::Ok();
}

namespace {
const json& NullJson() {
  static const json kNull;
  return kNull;
}
const json& EmptyObject() {
  static const json kEmpty = json::object();
  return kEmpty;
}
}  // namespace

JsonFields::JsonFields(const json& object, std::string where, std::string key_path)
    : JsonFields(&object, std::move(where), std::move(key_path), std::make_shared<Shared>()) {}

JsonFields::JsonFields(const json* object, std::string where, std::string key_path,
                       std::shared_ptr<Shared> shared)
    : object_(object),
      where_(std::move(where)),
      key_path_(std::move(key_path)),
      shared_(std::move(shared)) {
  if (!object_->is_object()) {
    const std::string what = key_path_.empty() ? "the document" : key_path_;
    if (shared_->first_error.ok()) {
      shared_->first_error = InvalidInput(where_ + ": " + what + ": expected an object, got " +
                                          std::string(object_->type_name()));
    }
    object_ = &NullJson();
  }
}

std::string JsonFields::PathOf(std::string_view key) const {
  if (key_path_.empty()) return std::string(key);
  return key_path_ + "." + std::string(key);
}

void JsonFields::Fail(std::string_view key, const std::string& rule) {
  if (!shared_->first_error.ok()) return;
  shared_->first_error = InvalidInput(where_ + ": " + PathOf(key) + ": " + rule);
}

void JsonFields::TypeError(std::string_view key, std::string_view expected, const json& got) {
  Fail(key, "expected " + std::string(expected) + ", got " + std::string(got.type_name()));
}

const json* JsonFields::Find(std::string_view key, bool required) {
  if (object_->is_object()) {
    auto it = object_->find(key);
    if (it != object_->end() && !(required && it->is_null())) return &*it;
    if (it != object_->end()) {
      TypeError(key, "a value", *it);
      return nullptr;
    }
  }
  if (required) Fail(key, "required key is missing");
  return nullptr;
}

const json& JsonFields::Raw(std::string_view key) const {
  if (!object_->is_object()) return NullJson();
  auto it = object_->find(key);
  return it == object_->end() ? NullJson() : *it;
}

JsonFields JsonFields::Object(std::string_view key) {
  const json* v = Find(key, true);
  return {v == nullptr ? &EmptyObject() : v, where_, PathOf(key), shared_};
}

std::vector<JsonFields> JsonFields::Objects(std::string_view key) {
  std::vector<JsonFields> out;
  const json* v = Find(key, true);
  if (v == nullptr) return out;
  if (!v->is_array()) {
    TypeError(key, "an array", *v);
    return out;
  }
  for (size_t i = 0; i < v->size(); ++i) {
    out.push_back(
        JsonFields(&(*v)[i], where_, PathOf(key) + "[" + std::to_string(i) + "]", shared_));
  }
  return out;
}

int64_t JsonFields::IntInRange(std::string_view key, int64_t lo, int64_t hi) {
  const bool was_ok = status().ok();
  const auto v = Get<int64_t>(key);
  if (was_ok && !status().ok()) return lo;  // missing or not an integer
  if (v < lo || v > hi) {
    Fail(key, std::to_string(v) + " is not " + std::to_string(lo) + ".." + std::to_string(hi));
    return lo;
  }
  return v;
}

std::array<int64_t, 2> JsonFields::GridSize(std::string_view key, int64_t max_side) {
  const auto grid = Get<std::vector<int64_t>>(key);
  if (!status().ok()) return {0, 0};
  if (grid.size() != 2 || grid[0] < 1 || grid[1] < 1 || grid[0] > max_side || grid[1] > max_side) {
    Fail(key, json(grid).dump() + " is not [h, w] with 1 <= h, w <= " + std::to_string(max_side));
    return {0, 0};
  }
  return {grid[0], grid[1]};
}

Status JsonFields::status() const { return shared_->first_error; }

}  // namespace giftprep

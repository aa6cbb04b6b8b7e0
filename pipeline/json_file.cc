#include "pipeline/json_file.h"

#include <memory>
#include <utility>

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

Status JsonFields::status() const { return shared_->first_error; }

}  // namespace giftprep

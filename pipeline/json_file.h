// Reading artifact JSON: a file's document, and its fields with errors that name the file and the
// key. `doc.at("key")` throws on a missing key and surfaces as an uncaught exception; these
// readers turn every missing or mistyped field into an InvalidInput status instead.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "pipeline/status.h"

namespace giftprep {

// The JSON document in `path`; InvalidInput naming the file when it is not JSON.
[[nodiscard]] StatusOr<nlohmann::json> ReadJsonFile(const std::filesystem::path& path);

// Bounds for a JSON file from outside the workspace (a dataset's metadata): its size, and the
// nesting of its arrays and objects (nlohmann's serialiser recurses, so a document that may be
// dumped later is checked when it is read).
struct JsonFileLimits {
  size_t max_bytes = size_t{64} << 20;
  size_t max_depth = 64;
  std::string_view what = "JSON file";  // how size errors name the file: "a <what> may be"
};

// The JSON document in `path` within `limits`: InvalidInput naming the file when it is larger,
// nests deeper or is not JSON; NotFound when it is not a regular file.
[[nodiscard]] StatusOr<nlohmann::json> ReadJsonFile(const std::filesystem::path& path,
                                                    const JsonFileLimits& limits);

// Whether no array or object in `doc` is nested deeper than `max_depth` (a scalar is depth 0).
// nlohmann's serialiser recurses: a document from outside is checked before it is dumped.
bool JsonDepthWithin(const nlohmann::json& doc, size_t max_depth);

// Checks an artifact document's `schema` name and `schema_version`: InvalidInput naming `where`
// and the key when either is missing, of another type or another value (a version other than
// `version` was written by another giftprep, and is rebuilt by `giftprep make`).
[[nodiscard]] Status CheckSchema(const nlohmann::json& doc, const std::string& where,
                                 std::string_view schema, int version);

// Typed reads of one JSON object's fields. The first failure is kept (later reads return
// defaults), so a parser reads every field and checks `status()` once:
//
//   JsonFields f(doc, "out/replay/x/episode.json");
//   doc.fps = f.Get<double>("fps");
//   GP_RETURN_IF_ERROR(f.status());
//
// Errors read "<where>: <key path>: expected <type>, got <type>" or "...: required key is
// missing". Nested objects and array elements extend the key path ("cameras[1].K").
class JsonFields {
 public:
  // `object` must outlive this reader. A value that is not an object fails at once.
  JsonFields(const nlohmann::json& object, std::string where, std::string key_path = "");

  // The field converted to T (std::string, bool, an integer type, double, or std::vector of
  // those); T{} and a recorded failure when it is absent, null or of another type.
  template <typename T>
  T Get(std::string_view key);
  // Absent or null: nullopt; of another type: nullopt and a recorded failure.
  template <typename T>
  std::optional<T> Optional(std::string_view key);
  // The field as it is (any type), null when absent; never fails.
  const nlohmann::json& Raw(std::string_view key) const;
  // A reader of the object in `key` / of each object in the array `key`. Failures go to this
  // reader, so one `status()` covers them all.
  JsonFields Object(std::string_view key);
  std::vector<JsonFields> Objects(std::string_view key);

  // An integer in [lo, hi]; `lo` and a recorded failure ("dim: 0 is not 1..65536") otherwise.
  int64_t IntInRange(std::string_view key, int64_t lo, int64_t hi);
  // A grid size [rows, columns], both in [1, max_side]; {0, 0} and a recorded failure otherwise.
  // Bounding the sides keeps shapes computed from a file's numbers from overflowing.
  std::array<int64_t, 2> GridSize(std::string_view key, int64_t max_side);

  // Records a failure of a rule the caller checks ("cameras[0].width: must be > 0").
  void Fail(std::string_view key, const std::string& rule);
  [[nodiscard]] Status status() const;

 private:
  struct Shared {
    Status first_error;
  };
  JsonFields(const nlohmann::json* object, std::string where, std::string key_path,
             std::shared_ptr<Shared> shared);
  std::string PathOf(std::string_view key) const;
  const nlohmann::json* Find(std::string_view key, bool required);
  void TypeError(std::string_view key, std::string_view expected, const nlohmann::json& got);
  template <typename T>
  bool Convert(const nlohmann::json& value, std::string_view key, T& out);

  const nlohmann::json* object_;
  std::string where_;
  std::string key_path_;
  std::shared_ptr<Shared> shared_;
};

template <typename T>
bool JsonFields::Convert(const nlohmann::json& value, std::string_view key, T& out) {
  if constexpr (std::is_same_v<T, std::string>) {
    if (!value.is_string()) return TypeError(key, "a string", value), false;
    out = value.get<std::string>();
  } else if constexpr (std::is_same_v<T, bool>) {
    if (!value.is_boolean()) return TypeError(key, "true or false", value), false;
    out = value.get<bool>();
  } else if constexpr (std::is_integral_v<T>) {
    if (!value.is_number_integer()) return TypeError(key, "an integer", value), false;
    constexpr auto kMax = static_cast<uint64_t>(std::numeric_limits<T>::max());
    constexpr auto kMin = static_cast<int64_t>(std::numeric_limits<T>::min());
    bool fits = false;
    if (value.is_number_unsigned()) {
      fits = value.get<uint64_t>() <= kMax;
    } else {
      const auto i = value.get<int64_t>();
      fits = i >= kMin && (i < 0 || static_cast<uint64_t>(i) <= kMax);
    }
    if (!fits) return Fail(key, "the integer " + value.dump() + " is out of range"), false;
    out = value.get<T>();
  } else if constexpr (std::is_floating_point_v<T>) {
    if (!value.is_number()) return TypeError(key, "a number", value), false;
    out = value.get<T>();
  } else {
    // std::vector of one of the above.
    if (!value.is_array()) return TypeError(key, "an array", value), false;
    out.clear();
    for (size_t i = 0; i < value.size(); ++i) {
      typename T::value_type v{};
      if (!Convert(value[i], std::string(key) + "[" + std::to_string(i) + "]", v)) return false;
      out.push_back(std::move(v));
    }
  }
  return true;
}

template <typename T>
T JsonFields::Get(std::string_view key) {
  T out{};
  const nlohmann::json* v = Find(key, true);
  if (v != nullptr && !Convert(*v, key, out)) out = T{};
  return out;
}

template <typename T>
std::optional<T> JsonFields::Optional(std::string_view key) {
  const nlohmann::json* v = Find(key, false);
  if (v == nullptr || v->is_null()) return std::nullopt;
  T out{};
  if (!Convert(*v, key, out)) return std::nullopt;
  return out;
}

}  // namespace giftprep

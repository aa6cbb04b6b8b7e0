// Validates a YAML document against a JSON Schema (the subset giftprep's schemas use) and converts
// it to JSON with every default filled in, so a stage reads resolved values and writing a default
// explicitly changes no fingerprint.
//
// Supported keywords: type (object, array, string, integer, number, boolean), properties,
// additionalProperties (false or a schema), required, default, enum, minimum, maximum,
// exclusiveMinimum, items, minItems, description. Errors read
//   giftprep.yaml:12: affordance.slots: 0 is not in [1, 16]
// and unknown keys get a "did you mean".
#pragma once

#include <yaml-cpp/yaml.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep {

// Bounds on what one document may expand to once its aliases are followed: no configuration comes
// near them, and a document beyond them is refused before it costs the process its memory or stack.
inline constexpr size_t kMaxYamlValues = 100000;
inline constexpr size_t kMaxYamlDepth = 64;

[[nodiscard]] StatusOr<nlohmann::json> ValidateYaml(const YAML::Node& node,
                                                    const nlohmann::json& schema,
                                                    const std::string& file_label,
                                                    const std::string& path_prefix = "");

// The defaults a schema implies for an absent value (objects are built from their properties).
nlohmann::json SchemaDefaults(const nlohmann::json& schema);

// The closest candidate within a small edit distance, or "" if none is close.
std::string ClosestMatch(const std::string& word, const std::vector<std::string>& candidates);

// Loads YAML text; a syntax error becomes "FILE:LINE:COL: malformed YAML: ...".
[[nodiscard]] StatusOr<YAML::Node> ParseYaml(const std::string& text,
                                             const std::string& file_label);

}  // namespace giftprep

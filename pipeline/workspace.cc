#include "pipeline/workspace.h"

#include <unistd.h>

#include <algorithm>
#include <map>
#include <memory>
#include <optional>
#include <set>

#include "pipeline/fs.h"
#include "pipeline/yaml_schema.h"

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

Status ValidateEpisodeId(const std::string& id) {
  if (id.empty()) return InvalidInput("episode id is empty");
  size_t start = 0;
  while (true) {
    const size_t slash = id.find('/', start);
    const std::string part = id.substr(start, slash == std::string::npos ? slash : slash - start);
    if (part.empty() || part == "." || part == ".." ||
        part.find_first_not_of(
            "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-") !=
            std::string::npos) {
      return InvalidInput("episode id '" + id + "' is not a relative path of [A-Za-z0-9._-] parts");
    }
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return Status::Ok();
}

namespace {

// Splits "replay.end_effectors[1].arm" into {"replay", "end_effectors", "[1]", "arm"}.
std::vector<std::string> FieldPath(const std::string& field) {
  std::vector<std::string> parts;
  std::string part;
  for (const char c : field) {
    if (c == '.' || c == '[') {
      if (!part.empty()) parts.push_back(part);
      part = c == '[' ? "[" : "";
    } else {
      part += c;
    }
  }
  if (!part.empty()) parts.push_back(part);
  return parts;
}

// The line of the key a message starts with ("affordance.closure.command_open_below: ..."), as
// ":LINE", or "" when the file does not write that key (its default was used). Nodes are read
// through const references and rebound with reset(), never assigned: assigning a yaml-cpp node
// writes into the document.
std::string LineOfField(const YAML::Node& doc, const std::string& message) {
  const size_t colon = message.find(": ");
  if (colon == std::string::npos) return "";
  YAML::Node node = doc;
  int line = -1;
  for (const std::string& part : FieldPath(message.substr(0, colon))) {
    const YAML::Node& parent = node;
    std::optional<YAML::Node> child;
    if (part.starts_with("[") && parent.IsSequence()) {
      const std::string digits = part.substr(1, part.size() - 2);
      if (part.ends_with("]") && !digits.empty() &&
          digits.find_first_not_of("0123456789") == std::string::npos &&
          std::stoul(digits) < parent.size()) {
        child.emplace(parent[std::stoul(digits)]);
        line = child->Mark().line;
      }
    } else if (parent.IsMap()) {
      for (const auto& kv : parent) {
        if (child || !kv.first.IsScalar() || kv.first.Scalar() != part) continue;
        child.emplace(kv.second);
        line = kv.first.Mark().line;  // the key's line: a block value starts below it
      }
    }
    if (!child) return "";
    node.reset(*child);
  }
  return line < 0 ? "" : ":" + std::to_string(line + 1);
}

// Each stage's own rules for its section (one field against another, the rules its run-time parse
// applies), after the schema has filled in the defaults: a bad value is refused before any work.
Status ValidateStageOptions(const YAML::Node& doc, const json& config,
                            const std::string& file_label, const Registry& registry) {
  for (const Stage* stage : registry.TopoOrder()) {
    const Status s = stage->ValidateOptions(config);
    if (!s.ok()) {
      return InvalidInput(file_label + LineOfField(doc, s.message()) + ": " + s.message());
    }
  }
  return Status::Ok();
}

StatusOr<json> ValidateConfigDocument(const YAML::Node& doc, const std::string& file_label,
                                      const Registry& registry) {
  if (!doc.IsMap()) {
    return InvalidInput(file_label + ": " +
                        (doc.IsNull() ? std::string("is empty") : std::string("is not a mapping")) +
                        "; a workspace file holds at least `version: 1` and `sources:` "
                        "(`giftprep init` writes one)");
  }
  json schema = registry.ConfigSchema();
  // Source entries differ per kind: the first pass takes them as they are, the second validates
  // each against its kind's schema so errors still point at the right line.
  json common_item = json::parse(R"({"type":"object","additionalProperties":true})");
  schema["properties"]["sources"]["items"] = common_item;
  GP_ASSIGN_OR_RETURN(json config, ValidateYaml(doc, schema, file_label));

  const YAML::Node sources = doc["sources"];
  const json item_variants = registry.ConfigSchema()["properties"]["sources"]["items"]["anyOf"];
  std::set<std::string> names;
  for (size_t i = 0; i < sources.size(); ++i) {
    const std::string field = "sources[" + std::to_string(i) + "]";
    const YAML::Node kind_node = sources[i]["kind"];
    // An absent key is an invalid node: asking it anything but IsDefined() throws.
    const std::string kind =
        kind_node.IsDefined() && kind_node.IsScalar() ? kind_node.Scalar() : "";
    json variant;
    for (const auto& v : item_variants) {
      if (v["properties"]["kind"]["const"] == kind) variant = v;
    }
    if (variant.is_null()) {
      if (!kind_node.IsDefined()) {
        return InvalidInput(file_label + ":" + std::to_string(sources[i].Mark().line + 1) + ": " +
                            field + ".kind: required key is missing");
      }
      std::string msg = file_label + ":" + std::to_string(kind_node.Mark().line + 1) + ": " +
                        field + ".kind: '" + kind + "' is not a known source kind";
      const std::string guess = ClosestMatch(kind, registry.SourceKinds());
      if (!guess.empty()) msg += " (did you mean '" + guess + "'?)";
      std::string all;
      for (const auto& k : registry.SourceKinds()) all += (all.empty() ? "" : ", ") + k;
      return InvalidInput(msg + "; known kinds: " + all);
    }
    variant["properties"]["kind"] = {{"type", "string"}};
    YAML::Node item = sources[i];
    GP_ASSIGN_OR_RETURN(json resolved, ValidateYaml(item, variant, file_label, field));
    config["sources"][i] = std::move(resolved);
    const std::string name = config["sources"][i]["name"].get<std::string>();
    if (!names.insert(name).second) {
      return InvalidInput(file_label + ":" + std::to_string(item["name"].Mark().line + 1) + ": " +
                          field + ".name: '" + name + "' is used by an earlier source");
    }
    if (Status s = ValidateEpisodeId(name); !s.ok()) {
      return InvalidInput(file_label + ": " + field + ".name: '" + name +
                          "' may hold only [A-Za-z0-9._-] and '/'");
    }
  }
  GP_RETURN_IF_ERROR(ValidateStageOptions(doc, config, file_label, registry));
  return config;
}

}  // namespace

StatusOr<json> ValidateConfigText(const std::string& text, const std::string& file_label,
                                  const Registry& registry) {
  GP_ASSIGN_OR_RETURN(YAML::Node doc, ParseYaml(text, file_label));
  // The checks above name the line and key; this is the guard for a shape they did not foresee,
  // so that no document aborts the process.
  try {
    return ValidateConfigDocument(doc, file_label, registry);
  } catch (const YAML::Exception& e) {
    return InvalidInput(file_label + ": unexpected document structure: " + e.what());
  } catch (const json::exception& e) {
    return InvalidInput(file_label + ": unexpected document structure: " + e.what());
  }
}

StatusOr<Workspace> OpenWorkspace(const fs::path& dir_or_file, const Registry& registry) {
  Workspace ws;
  std::error_code ec;
  const fs::path given = dir_or_file.empty() ? fs::current_path() : dir_or_file;
  if (fs::is_directory(given, ec)) {
    ws.root = fs::absolute(given).lexically_normal();
    ws.config_path = ws.root / kConfigFileName;
  } else {
    ws.config_path = fs::absolute(given).lexically_normal();
    ws.root = ws.config_path.parent_path();
  }
  auto text = ReadFile(ws.config_path);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound) {
      return NotFound(ws.config_path.string() +
                      ": no workspace file here (create one with `giftprep init`)");
    }
    return text.status();
  }
  GP_ASSIGN_OR_RETURN(ws.config, ValidateConfigText(*text, ws.config_path.string(), registry));
  ws.state_dir = ws.root / ".giftprep";
  ws.output_dir = ws.root / ws.config["output_dir"].get<std::string>();

  std::map<const EpisodeSource*, std::string> field_of;  // for the duplicate-id message
  for (size_t i = 0; i < ws.config["sources"].size(); ++i) {
    const json& source = ws.config["sources"][i];
    const std::string field = ws.config_path.string() + ": sources[" + std::to_string(i) + "]";
    const SourceAdapter* adapter = registry.FindSourceAdapter(source["kind"].get<std::string>());
    const fs::path path = (ws.root / source["path"].get<std::string>()).lexically_normal();
    GP_ASSIGN_OR_RETURN(std::vector<EpisodeRef> refs, adapter->List(source, path, field));
    std::shared_ptr<const EpisodeSource> shared =
        EpisodeSource::Make(source["name"].get<std::string>(), source, ws.root);
    field_of[shared.get()] = field;
    ws.episodes.reserve(ws.episodes.size() + refs.size());
    for (auto& ref : refs) {
      if (Status s = ValidateEpisodeId(ref.id); !s.ok()) {
        return InvalidInput(field + ": " + ref.source_path.string() + ": " + s.message());
      }
      ref.source = shared;
      ws.episodes.push_back(std::move(ref));
    }
  }
  std::sort(ws.episodes.begin(), ws.episodes.end(),
            [](const EpisodeRef& a, const EpisodeRef& b) { return a.id < b.id; });
  // Sorted, so a repeated id sits next to itself.
  const auto repeated =
      std::adjacent_find(ws.episodes.begin(), ws.episodes.end(),
                         [](const EpisodeRef& a, const EpisodeRef& b) { return a.id == b.id; });
  if (repeated != ws.episodes.end()) {
    return InvalidInput(field_of[repeated->source.get()] + ": episode id '" + repeated->id +
                        "' appears twice");
  }
  return ws;
}

Status PrepareStateDirs(const Workspace& ws) {
  for (const fs::path& dir : {ws.state_dir, ws.ManifestDir(), ws.DatasetRecordDir(), ws.RunLogDir(),
                              ws.StagingDir(), ws.output_dir}) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec || !fs::is_directory(dir)) {
      return InvalidInput("workspace " + ws.root.string() + " is not writable: cannot create " +
                          dir.string() + (ec ? ": " + ec.message() : ""));
    }
    if (::access(dir.c_str(), W_OK) != 0) {
      return InvalidInput("workspace " + ws.root.string() + " is not writable: " + dir.string());
    }
  }
  return Status::Ok();
}

}  // namespace giftprep

#include "stages/replay/robocasa_meta.h"

#include <algorithm>
#include <array>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>

#include "pipeline/json_file.h"

namespace giftprep::replay {
namespace {

using nlohmann::json;

constexpr size_t kMaxObjects = 4096;
constexpr size_t kMaxCameras = 256;
// RoboCasa's ep_meta nests a few levels (object_cfgs[].placement.sample_region_kwargs...).
constexpr size_t kMaxDepth = 32;

struct ObjectCfg {
  std::string name;
  std::string category;
};

std::vector<ObjectCfg> ReadObjects(JsonFields& meta) {
  std::vector<ObjectCfg> out;
  const json& list = meta.Raw("object_cfgs");
  if (list.is_null()) return out;
  if (!list.is_array()) {
    meta.Fail("object_cfgs", "expected an array");
    return out;
  }
  if (list.size() > kMaxObjects) {
    meta.Fail("object_cfgs", "holds " + std::to_string(list.size()) + " entries, more than " +
                                 std::to_string(kMaxObjects));
    return out;
  }
  for (JsonFields& cfg : meta.Objects("object_cfgs")) {
    ObjectCfg o;
    o.name = cfg.Get<std::string>("name");
    if (!cfg.Raw("info").is_null())
      o.category = cfg.Object("info").Optional<std::string>("cat").value_or("");
    if (o.name.empty()) cfg.Fail("name", "must not be empty");
    out.push_back(std::move(o));
  }
  return out;
}

// `{key}` placeholders replaced from `subs`; unknown ones are kept and listed in `unresolved`.
std::string ResolvePlaceholders(const std::string& lang,
                                const std::map<std::string, std::string>& subs,
                                std::vector<std::string>* unresolved) {
  std::string out;
  for (size_t i = 0; i < lang.size();) {
    const size_t open = lang.find('{', i);
    if (open == std::string::npos) {
      out += lang.substr(i);
      break;
    }
    const size_t close = lang.find('}', open);
    if (close == std::string::npos) {
      out += lang.substr(i);
      break;
    }
    out += lang.substr(i, open - i);
    const std::string key = lang.substr(open + 1, close - open - 1);
    if (auto it = subs.find(key); it != subs.end()) {
      out += it->second;
    } else {
      out += lang.substr(open, close - open + 1);
      unresolved->push_back(key);
    }
    i = close + 1;
  }
  return out;
}

std::string Instruction(JsonFields& meta, const std::vector<ObjectCfg>& objects,
                        std::vector<std::string>* warnings) {
  std::string lang = meta.Optional<std::string>("lang").value_or("");
  if (lang.find('{') == std::string::npos) return lang;
  std::map<std::string, std::string> subs;
  for (const ObjectCfg& o : objects) {
    if (o.category.empty()) continue;
    subs[o.name] = RoboCasaObjectLang(o.category);
    subs[o.name + "_lang"] = subs[o.name];
  }
  std::vector<std::string> unresolved;
  std::string out = ResolvePlaceholders(lang, subs, &unresolved);
  for (const std::string& key : unresolved) {
    warnings->push_back("lang: placeholder {" + key + "} names no object of object_cfgs; kept");
  }
  return out;
}

// fixture_refs values, in key order, each once.
std::vector<std::string> ReferencedFixtures(JsonFields& meta) {
  std::vector<std::string> out;
  const json& refs = meta.Raw("fixture_refs");
  if (refs.is_null()) return out;
  if (!refs.is_object()) {
    meta.Fail("fixture_refs", "expected an object {reference: fixture name}");
    return out;
  }
  JsonFields f = meta.Object("fixture_refs");
  for (const auto& [ref, value] : refs.items()) {
    const auto name = f.Get<std::string>(ref);
    if (!name.empty() && std::find(out.begin(), out.end(), name) == out.end()) out.push_back(name);
  }
  return out;
}

std::vector<EntitySpec> Entities(JsonFields& meta, const std::vector<ObjectCfg>& objects) {
  std::vector<EntitySpec> relevant;
  std::vector<EntitySpec> others;
  for (const ObjectCfg& o : objects) {
    const bool target = o.name == "obj";
    EntitySpec spec{o.name, "object", o.category, !o.name.starts_with("distr_"), ""};
    if (target) {
      relevant.insert(relevant.begin(), std::move(spec));
    } else {
      (spec.relevant ? relevant : others).push_back(std::move(spec));
    }
  }
  std::set<std::string> listed;
  for (const auto& s : relevant) listed.insert(s.name);
  for (const auto& s : others) listed.insert(s.name);
  for (const std::string& fixture : ReferencedFixtures(meta)) {
    if (listed.insert(fixture).second) relevant.push_back({fixture, "fixture", "", true, ""});
  }
  const json& fixtures = meta.Raw("fixtures");
  if (fixtures.is_object()) {
    for (const auto& [name, cfg] : fixtures.items()) {
      if (!listed.insert(name).second) continue;
      const bool has_cls = cfg.is_object() && cfg.contains("cls") && cfg["cls"].is_string();
      std::string cls = has_cls ? cfg["cls"].get<std::string>() : "";
      others.push_back({name, "fixture", cls, false, ""});
    }
  } else if (!fixtures.is_null()) {
    meta.Fail("fixtures", "expected an object {fixture name: {cls}}");
  }
  relevant.insert(relevant.end(), others.begin(), others.end());
  return relevant;
}

template <size_t N>
std::array<double, N> Numbers(JsonFields& cam, const char* key) {
  std::array<double, N> out{};
  const auto values = cam.Get<std::vector<double>>(key);
  if (values.size() != N) {
    cam.Fail(key,
             "expected " + std::to_string(N) + " numbers, found " + std::to_string(values.size()));
    return out;
  }
  std::copy(values.begin(), values.end(), out.begin());
  return out;
}

// Attribute values as RoboCasa writes them: strings, numbers, or flat lists of numbers; nullopt
// for anything else.
std::optional<std::string> AttributeText(const json& value) {
  if (value.is_string()) return value.get<std::string>();
  if (value.is_number()) return value.dump();
  if (!value.is_array()) return std::nullopt;
  std::string out;
  for (const json& v : value) {
    if (!v.is_number()) return std::nullopt;
    out += (out.empty() ? "" : " ") + v.dump();
  }
  return out;
}

std::vector<CameraPlacement> Cameras(JsonFields& meta) {
  std::vector<CameraPlacement> out;
  const json& cams = meta.Raw("cam_configs");
  if (cams.is_null()) return out;
  if (!cams.is_object()) {
    meta.Fail("cam_configs", "expected an object {camera name: config}");
    return out;
  }
  if (cams.size() > kMaxCameras) {
    meta.Fail("cam_configs", "holds " + std::to_string(cams.size()) + " cameras, more than " +
                                 std::to_string(kMaxCameras));
    return out;
  }
  JsonFields all = meta.Object("cam_configs");
  for (const auto& [name, cfg] : cams.items()) {
    JsonFields cam = all.Object(name);
    CameraPlacement placement;
    placement.name = name;
    placement.pos = Numbers<3>(cam, "pos");
    placement.quat_wxyz = Numbers<4>(cam, "quat");
    placement.parent_body = cam.Optional<std::string>("parent_body").value_or("");
    const json& attribs = cam.Raw("camera_attribs");
    if (attribs.is_object()) {
      for (const auto& [key, value] : attribs.items()) {
        const std::optional<std::string> text = AttributeText(value);
        if (!text) {
          cam.Object("camera_attribs").Fail(key, "expected a string, number or number list");
          continue;
        }
        placement.attributes.emplace_back(key, *text);
      }
    } else if (!attribs.is_null()) {
      cam.Fail("camera_attribs", "expected an object {attribute: value}");
    }
    if (name.empty()) all.Fail(name, "a camera needs a name");
    out.push_back(std::move(placement));
  }
  return out;
}

}  // namespace

std::string RoboCasaObjectLang(const std::string& category) {
  std::string lang = category;
  std::replace(lang.begin(), lang.end(), '_', ' ');
  static const std::map<std::string, std::string> kSpecial = {
      {"kettle electric", "electric kettle"},
      {"kettle non electric", "kettle"},
      {"bread flat", "bread"},
      {"oil and vinegar bottle", "oil/vinegar bottle"},
      {"salt and pepper shaker", "salt/pepper shaker"},
      {"jug wide opening", "jug"}};
  if (auto it = kSpecial.find(lang); it != kSpecial.end()) return it->second;
  return lang;
}

json DescribeRoboCasaEpMeta(const RoboCasaEpisodeMeta& meta) {
  json objects = json::array();
  json fixtures = json::array();
  for (const EntitySpec& e : meta.entities) {
    json entry = {{"name", e.name}, {"category", e.category}, {"relevant", e.relevant}};
    (e.kind == "fixture" ? fixtures : objects).push_back(std::move(entry));
  }
  json cameras = json::array();
  for (const CameraPlacement& c : meta.cameras) {
    cameras.push_back({{"name", c.name}, {"parent_body", c.parent_body}});
  }
  return {{"instruction", meta.instruction},
          {"objects", objects},
          {"fixtures", fixtures},
          {"camera_configs", cameras}};
}

StatusOr<RoboCasaEpisodeMeta> ParseRoboCasaEpMeta(std::string_view text,
                                                  const std::string& origin) {
  const json doc = json::parse(text.begin(), text.end(), nullptr, false);
  if (doc.is_discarded()) return InvalidInput(origin + ": ep_meta is not JSON");
  if (!doc.is_object()) return InvalidInput(origin + ": ep_meta is not a JSON object");
  if (!JsonDepthWithin(doc, kMaxDepth)) {
    return InvalidInput(origin + ": ep_meta nests deeper than " + std::to_string(kMaxDepth) +
                        " levels");
  }
  JsonFields meta(doc, origin);
  RoboCasaEpisodeMeta out;
  const std::vector<ObjectCfg> objects = ReadObjects(meta);
  out.instruction = Instruction(meta, objects, &out.warnings);
  out.entities = Entities(meta, objects);
  out.cameras = Cameras(meta);
  GP_RETURN_IF_ERROR(meta.status());
  return out;
}

}  // namespace giftprep::replay

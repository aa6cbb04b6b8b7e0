#include "pipeline/manifest.h"

#include <simdjson.h>

#include <ctime>

#include "pipeline/hash.h"

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

FingerprintPrefix::FingerprintPrefix(const FingerprintParts& declared) {
  Hasher& h = declared_;
  h.AddField("giftprep.fingerprint/1").AddField(declared.stage);
  h.AddField(std::to_string(declared.code_version));
  h.AddField(declared.schema_version);
  h.AddField("config").AddField(std::to_string(declared.config.size()));
  for (const auto& [k, v] : declared.config) h.AddField(k).AddField(v);
}

std::string FingerprintPrefix::Finish(const Pairs& upstream, std::string_view source_digest,
                                      std::string_view episodes_digest, const Pairs& inputs) const {
  thread_local Hasher h;  // a worker checks thousands of items: no state allocated for each
  h.ContinueFrom(declared_);
  h.AddField("upstream").AddField(std::to_string(upstream.size()));
  for (const auto& [k, v] : upstream) h.AddField(k).AddField(v);
  h.AddField(source_digest).AddField(episodes_digest);
  // Added only when present, so the fingerprints of stages without extra inputs are unchanged.
  if (!inputs.empty()) {
    h.AddField("inputs").AddField(std::to_string(inputs.size()));
    for (const auto& [path, digest] : inputs) h.AddField(path).AddField(digest);
  }
  return h.HexDigest();
}

std::string FingerprintParts::Fingerprint() const {
  FingerprintPrefix::Pairs up(upstream.begin(), upstream.end());
  FingerprintPrefix::Pairs in;
  in.reserve(inputs.size());
  for (const auto& [path, record] : inputs) in.emplace_back(path, record.digest);
  return FingerprintPrefix(*this).Finish(up, source_digest, episodes_digest, in);
}

std::string OutputDigest(const std::vector<OutputRecord>& outputs) {
  Hasher h;
  h.AddField(std::to_string(outputs.size()));
  for (const auto& o : outputs) h.AddField(o.path).AddField(o.digest);
  return h.HexDigest();
}

namespace {
std::string Shorten(const std::string& s) { return s.size() <= 40 ? s : s.substr(0, 37) + "..."; }

// "config K a→b" reasons; when a key holds a whole section, one per changed leaf inside it
// ("config replay.width 128→96" rather than two truncated section dumps).
void ExplainConfigChange(const std::string& key, const json& was, const json& now,
                         std::vector<std::string>* reasons) {
  if (was.is_object() && now.is_object()) {
    for (const auto& [k, v] : now.items()) {
      if (!was.contains(k)) {
        reasons->push_back("config " + key + "." + k + " added " + Shorten(v.dump()));
      } else if (was[k] != v) {
        ExplainConfigChange(key + "." + k, was[k], v, reasons);
      }
    }
    for (const auto& [k, v] : was.items()) {
      if (!now.contains(k)) reasons->push_back("config " + key + "." + k + " removed");
    }
    return;
  }
  reasons->push_back("config " + key + " " + Shorten(was.dump()) + "→" + Shorten(now.dump()));
}
}  // namespace

std::vector<std::string> ExplainPartsChange(const FingerprintParts& was,
                                            const FingerprintParts& now) {
  std::vector<std::string> reasons;
  if (was.code_version != now.code_version) {
    reasons.push_back("code version " + std::to_string(was.code_version) + "→" +
                      std::to_string(now.code_version));
  }
  if (was.schema_version != now.schema_version) {
    reasons.push_back("schema " + was.schema_version + "→" + now.schema_version);
  }
  for (const auto& [k, v] : now.config) {
    auto it = was.config.find(k);
    if (it == was.config.end()) {
      reasons.push_back("config " + k + " newly read");
    } else if (it->second != v) {
      const json was_value = json::parse(it->second, nullptr, false);
      const json now_value = json::parse(v, nullptr, false);
      if (was_value.is_discarded() || now_value.is_discarded()) {
        reasons.push_back("config " + k + " " + Shorten(it->second) + "→" + Shorten(v));
      } else {
        ExplainConfigChange(k, was_value, now_value, &reasons);
      }
    }
  }
  for (const auto& [k, v] : was.config) {
    if (!now.config.contains(k)) reasons.push_back("config " + k + " no longer read");
  }
  for (const auto& [k, v] : now.upstream) {
    auto it = was.upstream.find(k);
    if (it == was.upstream.end() || it->second != v)
      reasons.push_back("upstream " + k + " changed");
  }
  for (const auto& [k, v] : was.upstream) {
    if (!now.upstream.contains(k)) reasons.push_back("upstream " + k + " removed");
  }
  if (was.source_digest != now.source_digest) reasons.emplace_back("source changed");
  for (const auto& [path, in] : now.inputs) {
    auto it = was.inputs.find(path);
    if (it == was.inputs.end()) {
      reasons.push_back("input " + path + " newly read");
    } else if (it->second.digest != in.digest) {
      reasons.push_back("input " + path + " changed");
    }
  }
  for (const auto& [path, in] : was.inputs) {
    if (!now.inputs.contains(path)) reasons.push_back("input " + path + " no longer read");
  }
  if (was.episodes_digest != now.episodes_digest) reasons.emplace_back("episode inputs changed");
  return reasons;
}

namespace {

// Records are read with simdjson (a no-op `make` over 10,000 episodes reads ~60k stage entries:
// building nlohmann trees for them was 80% of its time) and written with nlohmann.
using simdjson::dom::element;

std::string Str(element e) { return std::string(std::string_view(e)); }

FileStat StatFromDom(element e) {
  FileStat s;
  s.exists = true;
  s.size = uint64_t(e["size"]);
  s.mtime_ns = int64_t(e["mtime_ns"]);
  s.inode = uint64_t(e["inode"]);
  return s;
}

std::map<std::string, std::string> StringMap(element e) {
  std::map<std::string, std::string> out;
  for (auto [k, v] : simdjson::dom::object(e)) out.emplace(std::string(k), Str(v));
  return out;
}

std::string OptionalStr(element e, const char* key) {
  element v;
  return e[key].get(v) == simdjson::SUCCESS ? Str(v) : std::string();
}

FingerprintParts PartsFromDom(const std::string& stage, element e) {
  FingerprintParts p;
  p.stage = stage;
  p.code_version = static_cast<int>(int64_t(e["code_version"]));
  p.schema_version = Str(e["schema_version"]);
  p.config = StringMap(e["config"]);
  p.upstream = StringMap(e["upstream"]);
  p.source_digest = OptionalStr(e, "source_digest");
  p.episodes_digest = OptionalStr(e, "episodes_digest");
  element inputs;
  if (e["inputs"].get(inputs) == simdjson::SUCCESS) {
    for (auto [k, v] : simdjson::dom::object(inputs)) {
      const std::string path(k);
      p.inputs[path] = {path, StatFromDom(v), Str(v["digest"])};
    }
  }
  return p;
}

StageRecord StageFromDom(const std::string& stage, element e) {
  StageRecord r;
  r.ok = std::string_view(e["state"]) == "ok";
  r.fingerprint = Str(e["fingerprint"]);
  r.parts = PartsFromDom(stage, e["parts"]);
  for (element o : simdjson::dom::array(e["outputs"])) {
    r.outputs.push_back({Str(o["path"]), StatFromDom(o), Str(o["digest"])});
  }
  r.output_digest = Str(e["output_digest"]);
  element v;
  if (e["duration_s"].get(v) == simdjson::SUCCESS) r.duration_s = double(v);
  r.finished_at = OptionalStr(e, "finished_at");
  if (e["warnings"].get(v) == simdjson::SUCCESS) {
    for (element w : simdjson::dom::array(v)) r.warnings.push_back(Str(w));
  }
  r.error = OptionalStr(e, "error");
  if (e["episode_inputs"].get(v) == simdjson::SUCCESS) r.episode_inputs = StringMap(v);
  return r;
}

// One parser per thread: it keeps its buffers between records.
simdjson::dom::parser& Parser() {
  thread_local simdjson::dom::parser parser;
  return parser;
}

json StatToJson(const FileStat& s) {
  return {{"size", s.size}, {"mtime_ns", s.mtime_ns}, {"inode", s.inode}};
}
json PartsToJson(const FingerprintParts& p) {
  json j = {{"code_version", p.code_version},
            {"schema_version", p.schema_version},
            {"config", p.config},
            {"upstream", p.upstream}};
  if (!p.source_digest.empty()) j["source_digest"] = p.source_digest;
  if (!p.episodes_digest.empty()) j["episodes_digest"] = p.episodes_digest;
  if (!p.inputs.empty()) {
    json inputs = json::object();
    for (const auto& [path, in] : p.inputs) {
      json ij = StatToJson(in.stat);
      ij["digest"] = in.digest;
      inputs[path] = std::move(ij);
    }
    j["inputs"] = std::move(inputs);
  }
  return j;
}

}  // namespace

json ToJson(const StageRecord& r) {
  json outs = json::array();
  for (const auto& o : r.outputs) {
    json oj = StatToJson(o.stat);
    oj["path"] = o.path;
    oj["digest"] = o.digest;
    outs.push_back(std::move(oj));
  }
  json j = {{"state", r.ok ? "ok" : "failed"},  {"fingerprint", r.fingerprint},
            {"parts", PartsToJson(r.parts)},    {"outputs", std::move(outs)},
            {"output_digest", r.output_digest}, {"duration_s", r.duration_s},
            {"finished_at", r.finished_at}};
  if (!r.warnings.empty()) j["warnings"] = r.warnings;
  if (!r.error.empty()) j["error"] = r.error;
  if (!r.episode_inputs.empty()) j["episode_inputs"] = r.episode_inputs;
  return j;
}

json ToJson(const EpisodeRecord& r) {
  json stages = json::object();
  for (const auto& [name, s] : r.stages) stages[name] = ToJson(s);
  json source = StatToJson(r.source.stat);
  source["path"] = r.source.path;
  source["digest"] = r.source.digest;
  return {
      {"schema", kManifestSchema}, {"episode", r.episode}, {"source", source}, {"stages", stages}};
}

fs::path EpisodeRecordPath(const fs::path& manifest_dir, const std::string& episode_id) {
  return manifest_dir / (episode_id + ".json");
}

namespace {

StatusOr<EpisodeRecord> ParseEpisodeRecord(const fs::path& path, const std::string& text) {
  try {
    const element j = Parser().parse(text);
    if (std::string_view(j["schema"]) != kManifestSchema) {
      return InvalidInput(path.string() + ": schema: expected " + kManifestSchema);
    }
    EpisodeRecord r;
    r.episode = Str(j["episode"]);
    const element src = j["source"];
    r.source.path = Str(src["path"]);
    r.source.digest = Str(src["digest"]);
    r.source.stat = StatFromDom(src);
    for (auto [name, sj] : simdjson::dom::object(j["stages"])) {
      const std::string stage(name);
      r.stages[stage] = StageFromDom(stage, sj);
    }
    return r;
  } catch (const simdjson::simdjson_error& e) {
    return InvalidInput(path.string() + ": corrupt manifest record: " + e.what());
  }
}

std::string RecordText(const EpisodeRecord& record) {
  return ToJson(record).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

}  // namespace

StatusOr<std::optional<EpisodeRecord>> LoadEpisodeRecord(const fs::path& manifest_dir,
                                                         const std::string& episode_id,
                                                         FileStat* identity) {
  const fs::path path = EpisodeRecordPath(manifest_dir, episode_id);
  auto text = ReadFile(path, simdjson::SIMDJSON_PADDING, identity);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound) return std::optional<EpisodeRecord>();
    return text.status();
  }
  GP_ASSIGN_OR_RETURN(EpisodeRecord r, ParseEpisodeRecord(path, *text));
  return std::optional<EpisodeRecord>(std::move(r));
}

// Records hold error messages, which quote data (a file name, an attribute value) that need not
// be UTF-8: invalid bytes are written as U+FFFD instead of failing the dump (and the engine).
Status StoreEpisodeRecord(const fs::path& manifest_dir, const EpisodeRecord& record,
                          const fs::path& temp_dir) {
  return StoreEpisodeRecord(manifest_dir, record, StoreOptions{.temp_dir = temp_dir});
}

Status StoreEpisodeRecord(const fs::path& manifest_dir, const EpisodeRecord& record,
                          const StoreOptions& options) {
  const fs::path path = EpisodeRecordPath(manifest_dir, record.episode);
  GP_RETURN_IF_ERROR(MakeDirs(path.parent_path()));
  std::string text = RecordText(record);
  GP_RETURN_IF_ERROR(WriteFileAtomic(
      path, text,
      {.temp_dir = options.temp_dir, .durable = options.durable, .identity = options.identity}));
  if (options.as_stored) {
    text.reserve(text.size() + simdjson::SIMDJSON_PADDING);
    GP_ASSIGN_OR_RETURN(*options.as_stored, ParseEpisodeRecord(path, text));
  }
  return Status::Ok();
}

StatusOr<std::optional<StageRecord>> LoadDatasetRecord(const fs::path& dataset_dir,
                                                       const std::string& stage) {
  const fs::path path = dataset_dir / (stage + ".json");
  auto text = ReadFile(path, simdjson::SIMDJSON_PADDING);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound) return std::optional<StageRecord>();
    return text.status();
  }
  try {
    return std::optional<StageRecord>(StageFromDom(stage, Parser().parse(*text)));
  } catch (const simdjson::simdjson_error& e) {
    return InvalidInput(path.string() + ": corrupt dataset record: " + e.what());
  }
}

Status StoreDatasetRecord(const fs::path& dataset_dir, const std::string& stage,
                          const StageRecord& record, const fs::path& temp_dir, bool durable) {
  GP_RETURN_IF_ERROR(MakeDirs(dataset_dir));
  return WriteFileAtomic(
      dataset_dir / (stage + ".json"),
      ToJson(record).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace),
      {.temp_dir = temp_dir, .durable = durable});
}

std::string NowUtcIso8601() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace giftprep

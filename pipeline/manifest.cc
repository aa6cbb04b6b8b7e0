#include "pipeline/manifest.h"

#include <ctime>

#include "pipeline/hash.h"

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

std::string FingerprintParts::Fingerprint() const {
  Hasher h;
  h.AddField("giftprep.fingerprint/1").AddField(stage).AddField(std::to_string(code_version));
  h.AddField(schema_version);
  h.AddField("config").AddField(std::to_string(config.size()));
  for (const auto& [k, v] : config) h.AddField(k).AddField(v);
  h.AddField("upstream").AddField(std::to_string(upstream.size()));
  for (const auto& [k, v] : upstream) h.AddField(k).AddField(v);
  h.AddField(source_digest).AddField(episodes_digest);
  return h.HexDigest();
}

std::string OutputDigest(const std::vector<OutputRecord>& outputs) {
  Hasher h;
  h.AddField(std::to_string(outputs.size()));
  for (const auto& o : outputs) h.AddField(o.path).AddField(o.digest);
  return h.HexDigest();
}

namespace {
std::string Shorten(const std::string& s) { return s.size() <= 40 ? s : s.substr(0, 37) + "..."; }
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
      reasons.push_back("config " + k + " " + Shorten(it->second) + "→" + Shorten(v));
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
  if (was.episodes_digest != now.episodes_digest) reasons.emplace_back("episode inputs changed");
  return reasons;
}

namespace {

json StatToJson(const FileStat& s) {
  return {{"size", s.size}, {"mtime_ns", s.mtime_ns}, {"inode", s.inode}};
}
FileStat StatFromJson(const json& j) {
  FileStat s;
  s.exists = true;
  s.size = j.at("size").get<uint64_t>();
  s.mtime_ns = j.at("mtime_ns").get<int64_t>();
  s.inode = j.at("inode").get<uint64_t>();
  return s;
}

json PartsToJson(const FingerprintParts& p) {
  json j = {{"code_version", p.code_version},
            {"schema_version", p.schema_version},
            {"config", p.config},
            {"upstream", p.upstream}};
  if (!p.source_digest.empty()) j["source_digest"] = p.source_digest;
  if (!p.episodes_digest.empty()) j["episodes_digest"] = p.episodes_digest;
  return j;
}

FingerprintParts PartsFromJson(const std::string& stage, const json& j) {
  FingerprintParts p;
  p.stage = stage;
  p.code_version = j.at("code_version").get<int>();
  p.schema_version = j.at("schema_version").get<std::string>();
  p.config = j.at("config").get<std::map<std::string, std::string>>();
  p.upstream = j.at("upstream").get<std::map<std::string, std::string>>();
  p.source_digest = j.value("source_digest", "");
  p.episodes_digest = j.value("episodes_digest", "");
  return p;
}

StageRecord StageFromJson(const std::string& stage, const json& j) {
  StageRecord r;
  r.ok = j.at("state").get<std::string>() == "ok";
  r.fingerprint = j.at("fingerprint").get<std::string>();
  r.parts = PartsFromJson(stage, j.at("parts"));
  for (const auto& o : j.at("outputs")) {
    r.outputs.push_back(
        {o.at("path").get<std::string>(), StatFromJson(o), o.at("digest").get<std::string>()});
  }
  r.output_digest = j.at("output_digest").get<std::string>();
  r.duration_s = j.value("duration_s", 0.0);
  r.finished_at = j.value("finished_at", "");
  r.warnings = j.value("warnings", std::vector<std::string>{});
  r.error = j.value("error", "");
  if (j.contains("episode_inputs")) {
    r.episode_inputs = j["episode_inputs"].get<std::map<std::string, std::string>>();
  }
  return r;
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

StatusOr<std::optional<EpisodeRecord>> LoadEpisodeRecord(const fs::path& manifest_dir,
                                                         const std::string& episode_id) {
  const fs::path path = EpisodeRecordPath(manifest_dir, episode_id);
  auto text = ReadFile(path);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound) return std::optional<EpisodeRecord>();
    return text.status();
  }
  try {
    const json j = json::parse(*text);
    if (j.at("schema").get<std::string>() != kManifestSchema) {
      return InvalidInput(path.string() + ": schema: expected " + kManifestSchema);
    }
    EpisodeRecord r;
    r.episode = j.at("episode").get<std::string>();
    const json& src = j.at("source");
    r.source.path = src.at("path").get<std::string>();
    r.source.digest = src.at("digest").get<std::string>();
    r.source.stat = StatFromJson(src);
    for (const auto& [name, sj] : j.at("stages").items()) r.stages[name] = StageFromJson(name, sj);
    return std::optional<EpisodeRecord>(std::move(r));
  } catch (const json::exception& e) {
    return InvalidInput(path.string() + ": corrupt manifest record: " + e.what());
  }
}

Status StoreEpisodeRecord(const fs::path& manifest_dir, const EpisodeRecord& record,
                          const fs::path& temp_dir) {
  const fs::path path = EpisodeRecordPath(manifest_dir, record.episode);
  GP_RETURN_IF_ERROR(MakeDirs(path.parent_path()));
  return WriteFileAtomic(path, ToJson(record).dump(1), temp_dir);
}

StatusOr<std::optional<StageRecord>> LoadDatasetRecord(const fs::path& dataset_dir,
                                                       const std::string& stage) {
  const fs::path path = dataset_dir / (stage + ".json");
  auto text = ReadFile(path);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound) return std::optional<StageRecord>();
    return text.status();
  }
  try {
    return std::optional<StageRecord>(StageFromJson(stage, json::parse(*text)));
  } catch (const json::exception& e) {
    return InvalidInput(path.string() + ": corrupt dataset record: " + e.what());
  }
}

Status StoreDatasetRecord(const fs::path& dataset_dir, const std::string& stage,
                          const StageRecord& record, const fs::path& temp_dir) {
  GP_RETURN_IF_ERROR(MakeDirs(dataset_dir));
  return WriteFileAtomic(dataset_dir / (stage + ".json"), ToJson(record).dump(1), temp_dir);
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

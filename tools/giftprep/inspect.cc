#include "tools/giftprep/inspect.h"

#include <vector>

#include "pipeline/json_file.h"
#include "pipeline/manifest.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/affordance_doc.h"
#include "stages/episode/episode_doc.h"
#include "stages/replay/hdf5_source.h"
#include "stages/replay/model_loader.h"
#include "stages/replay/replay_stage.h"

namespace giftprep::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The episode of `workspace` whose source is `file`, or one made up with no source entry.
EpisodeRef EpisodeOfFile(const fs::path& file, const std::optional<Workspace>& workspace,
                         const std::string& demo) {
  std::error_code ec;
  if (workspace) {
    for (const EpisodeRef& e : workspace->episodes) {
      if (fs::equivalent(e.source_path, file, ec)) return e;
    }
  }
  EpisodeRef e;
  e.source = EpisodeSource::Make("(none)", json::object(), {});  // every option its default
  e.source_path = fs::absolute(file, ec);
  e.item = demo;
  return e;
}

// The first demo's model: where it is read from, its cameras, and whether its assets resolve.
json DescribeModel(const fs::path& path, const std::string& demo,
                   const std::optional<Workspace>& workspace) {
  json out = {{"demo", demo}};
  StatusOr<replay::ModelXml> xml = replay::ReadDemoModel(path.string(), demo);
  if (!xml.ok()) {
    out["error"] = xml.status().message();
    return out;
  }
  out["from"] = xml->origin;
  const EpisodeRef episode = EpisodeOfFile(path, workspace, demo);
  replay::ModelLoadOptions options = replay::ReplayModelLoadOptions(episode);
  // A file no source lists: the fix names the entry a workspace would give it.
  if (episode.source_config().empty()) options.source_field = "sources.<name>";
  out["source"] = episode.source_name();
  out["asset_roots"] = options.asset_roots;
  out["missing_assets"] = options.missing_assets;
  StatusOr<replay::LoadedModel> model = replay::LoadModel(xml->xml, options, xml->origin);
  if (!model.ok()) {
    out["assets"] = "do not resolve";
    out["error"] = model.status().message();
    return out;
  }
  out["assets"] = model->dropped_geoms().empty() ? "resolve" : "resolve after dropping geoms";
  out["cameras"] = model->CameraNames();
  out["warnings"] = model->warnings();
  return out;
}

// A stage record as a person reads it: state, when, and the error or the warnings.
json StageSummary(const StageRecord& r) {
  json out = {{"state", r.ok ? "built" : "failed"},
              {"finished_at", r.finished_at},
              {"outputs", r.outputs.size()}};
  if (!r.ok) out["error"] = r.error;
  if (!r.warnings.empty()) out["warnings"] = r.warnings;
  return out;
}

json EpisodeDocSummary(const episode::EpisodeDoc& doc, const std::string& provider) {
  json cameras = json::array();
  for (const episode::CameraDoc& c : doc.cameras) {
    cameras.push_back(c.name + " " + std::to_string(c.width) + "x" + std::to_string(c.height));
  }
  json relevant = json::array();
  for (const episode::EntityDoc& e : doc.entities) {
    if (e.relevant) relevant.push_back(e.name);
  }
  return {{"artifact", provider},
          {"instruction", doc.instruction},
          {"cameras", cameras},
          {"frames_kept", doc.NumFrames()},
          {"source_frames", doc.filters.source_frames},
          {"excluded", doc.excluded ? json(*doc.excluded) : json()},
          {"relevant_entities", relevant}};
}

// The episode's entry of the committed report: status, failing checks and findings.
json ReportEntry(const fs::path& report_json, const std::string& id) {
  StatusOr<json> report = ReadJsonFile(report_json);
  if (!report.ok()) return "no report yet (giftprep report)";
  for (const json& e : report->value("episodes", json::array())) {
    if (e.value("episode_id", "") != id) continue;
    return {{"status", e.value("status", json())},
            {"failing_checks", e.value("failing_checks", json::array())},
            {"findings", e.value("findings", json::array())}};
  }
  return "not in the last report";
}

}  // namespace

StatusOr<json> InspectSafetensors(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(SafetensorsFile file, SafetensorsFile::Open(path));
  json tensors = json::array();
  for (const auto& [name, entry] : file.entries()) {
    tensors.push_back(
        {{"name", name}, {"dtype", std::string(DTypeName(entry.dtype))}, {"shape", entry.shape}});
  }
  json metadata = json::object();
  for (const auto& [key, value] : file.metadata()) {
    json parsed = json::parse(value, nullptr, false);
    // Nested documents (a stage's "metadata", lists) are shown as JSON, scalars as stored.
    metadata[key] = parsed.is_object() || parsed.is_array() ? parsed : json(value);
  }
  std::error_code ec;
  return json{{"kind", "safetensors"},
              {"path", fs::absolute(path, ec).string()},
              {"size", fs::file_size(path, ec)},
              {"tensors", tensors},
              {"metadata", metadata}};
}

StatusOr<json> InspectHdf5(const fs::path& path, const std::optional<Workspace>& workspace) {
  GP_ASSIGN_OR_RETURN(replay::SourceFile source, replay::OpenSource(path.string()));
  json out = replay::DescribeSource(source);
  out["kind"] = "hdf5 source";
  if (!source.demos.empty()) out["model"] = DescribeModel(path, source.demos[0].name, workspace);
  return out;
}

StatusOr<json> InspectEpisode(const Workspace& ws, const Registry& registry,
                              const std::string& episode_id) {
  bool known = false;
  for (const EpisodeRef& e : ws.episodes) known = known || e.id == episode_id;
  GP_ASSIGN_OR_RETURN(std::optional<EpisodeRecord> record,
                      LoadEpisodeRecord(ws.ManifestDir(), episode_id));
  if (!record) {
    return NotFound(episode_id +
                    (known ? ": episode has not been built yet"
                           : ": not a file, and not an episode of " + ws.config_path.string()));
  }
  json out = {{"kind", "episode"}, {"episode_id", episode_id}, {"source", record->source.path}};
  json stages = json::object();
  for (const auto& [stage, r] : record->stages) stages[stage] = StageSummary(r);
  out["stages"] = stages;
  for (const Stage* stage : registry.TopoOrder()) {
    if (!stage->Info().provides_episode) continue;
    const fs::path doc_path =
        ws.output_dir / stage->Info().OutputFolder() / episode_id / episode::kDocFile;
    if (!fs::exists(doc_path)) continue;
    StatusOr<episode::EpisodeDoc> doc = episode::ReadEpisodeDoc(doc_path);
    out["episode"] =
        doc.ok() ? EpisodeDocSummary(*doc, stage->Info().name) : json(doc.status().message());
  }
  const Stage* affordance = registry.FindStage("affordance");
  if (affordance != nullptr) {
    const fs::path aff = ws.output_dir / affordance->Info().OutputFolder() / episode_id /
                         affordance::kAffordanceDocFile;
    StatusOr<affordance::AffordanceDoc> doc = affordance::ReadAffordanceDoc(aff);
    if (doc.ok()) out["anchor"] = affordance::ToJson(doc->anchor);
  }
  const Stage* report = registry.FindStage("report");
  if (report != nullptr) {
    out["report"] =
        ReportEntry(ws.output_dir / report->Info().OutputFolder() / "report.json", episode_id);
  }
  return out;
}

}  // namespace giftprep::cli

// The stage interface. A stage declares what it reads; the engine decides when it runs.
#pragma once

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep {

enum class StageScope { kPerEpisode, kDataset };

struct StageInfo {
  std::string name;
  int code_version = 1;        // bump when the stage's output for the same input would change
  std::string schema_version;  // version of the on-disk format it writes, e.g. "episode/1"
  std::vector<std::string> config_keys;  // dotted paths into the resolved config it reads
  std::vector<std::string> upstream;     // stages whose outputs it reads
  StageScope scope = StageScope::kPerEpisode;
  // Whether the source file's digest enters the fingerprint. The stages that turn a source into
  // the episode artifact read it; later stages read only artifacts, so an unchanged artifact cuts
  // rebuilds off.
  bool reads_source = false;
  // The source kinds (`sources[].kind`) whose episodes the stage is for; empty: every kind. For an
  // episode of another kind the stage is not run, listed or counted, and stages downstream of it
  // see no entry for it among their upstream outputs.
  std::vector<std::string> source_kinds;
  // The stage writes the episode artifact (schemas/episode) of the episodes it is for. Stages
  // that list it upstream find that artifact with RootArtifact, whichever provider wrote it.
  bool provides_episode = false;
  // JSON Schema of the config section named after the stage (null: the stage has no section).
  nlohmann::json options_schema;
  // Folder under <output_dir> its outputs go to; empty = the stage's name. Two stages may share
  // one (the cache's episode files and its index) as long as their file names differ.
  std::string output_folder;
  const std::string& OutputFolder() const { return output_folder.empty() ? name : output_folder; }
  bool AppliesToSourceKind(const std::string& kind) const {
    return source_kinds.empty() ||
           std::find(source_kinds.begin(), source_kinds.end(), kind) != source_kinds.end();
  }
};

// One `sources[]` entry of the workspace, shared by all of its episodes: a workspace of 100,000
// episodes holds it once, not once per episode.
struct EpisodeSource {
  std::string name;         // `sources[].name`
  std::string kind;         // `sources[].kind`
  nlohmann::json config;    // the resolved entry
  std::string config_text;  // config.dump(): what stages that read the source fingerprint
  // The workspace folder: relative paths in `config` are taken relative to it.
  std::filesystem::path workspace_root;

  static std::shared_ptr<const EpisodeSource> Make(std::string name, nlohmann::json config,
                                                   std::filesystem::path workspace_root);
};

struct EpisodeRef {
  std::string id;  // "<source>/<demo>"
  std::filesystem::path source_path;
  // What the episode is inside `source_path` when a file holds several (an HDF5 demo group such
  // as "demo_3"); empty when the file is the episode.
  std::string item;
  // The `sources[]` entry it came from (set by the workspace once an adapter has listed it).
  std::shared_ptr<const EpisodeSource> source;

  // Of `source`; empty values while it is unset.
  const std::string& source_name() const;
  const std::string& source_kind() const;
  const nlohmann::json& source_config() const;
  const std::string& source_config_text() const;
  const std::filesystem::path& workspace_root() const;
};

// What a stage sees of an upstream stage's committed outputs for one episode.
struct UpstreamOutputs {
  std::vector<std::filesystem::path> files;  // absolute paths
  // Each file's path under <output_dir> ("cache/shard-00005/lift/demo_3.safetensors"), as the
  // stage committed it: how messages name a file without knowing the stage's folder layout.
  std::vector<std::string> relative_paths;
  std::vector<std::string> file_digests;  // XXH3-128 of each file, as committed
  std::string digest;                     // combined digest of those files
  bool episode_artifact = false;          // the upstream stage provides the episode artifact
  // The committed file whose path ends with `name`, or an empty path.
  std::filesystem::path Find(const std::string& name) const;
};

// The episode artifact (schemas/episode): the upstream entry of the stage that provides it for
// this episode's source kind (StageInfo::provides_episode), when that entry holds `episode.json`;
// an empty one otherwise.
const UpstreamOutputs& RootArtifact(const std::map<std::string, UpstreamOutputs>& upstream);

class OutputSink {
 public:
  virtual ~OutputSink() = default;
  // A path to write an output to. `relative` is the final path under <output_dir>/<stage>/.
  // The file is staged and only committed (fsync + rename) once the stage returns Ok.
  virtual std::filesystem::path StagePath(const std::string& relative) = 0;
  virtual void Warn(std::string message) = 0;
  // Figures that differ from run to run (timings): written to the run log only, never into an
  // artifact, which must come out byte-identical when its inputs are the same.
  virtual void Metrics(nlohmann::json metrics) { (void)metrics; }
  // Progress inside the item, for stages that take long per episode (frames replayed, poses
  // solved): `done` of `total` `unit`. Shown on the progress line with its rate, and counted in
  // the ETA. Cheap enough to call once per frame.
  virtual void ReportProgress(uint64_t done, uint64_t total, const std::string& unit) {
    (void)done;
    (void)total;
    (void)unit;
  }
};

struct EpisodeContext {
  const EpisodeRef& episode;
  const nlohmann::json& config;  // resolved workspace config, defaults filled in
  const std::map<std::string, UpstreamOutputs>& upstream;
  OutputSink& sink;
  std::string source_digest;  // the source file's digest; empty unless the stage reads the source

  // Path for output `name` of this episode: <output folder>/<episode id>/<name>.
  std::filesystem::path Output(const std::string& name) const {
    return sink.StagePath(episode.id + "/" + name);
  }
  const nlohmann::json& Option(const std::string& dotted_key) const;
};

struct DatasetEpisode {
  EpisodeRef episode;
  bool ok = true;  // false: an upstream stage failed for it (error says why)
  std::string error;
  std::map<std::string, UpstreamOutputs> upstream;
  // False when the stage's last successful run (whose outputs are DatasetContext::previous) saw
  // this episode with the same upstream outputs, and the stage's code and configuration are the
  // same: what that run made of the episode can be reused, so a stage over 100,000 episodes
  // needs to read only the ones that changed.
  bool changed = true;
};

struct DatasetContext {
  const std::vector<DatasetEpisode>& episodes;  // every episode of the catalog, sorted by id
  const nlohmann::json& config;
  OutputSink& sink;
  // The committed outputs of the dataset stages named in `upstream` (cache_index: index.json).
  std::map<std::string, UpstreamOutputs> dataset_upstream = {};
  // This stage's own committed outputs from its last run, still in place while it runs (empty
  // when never built): what a stage that reports changes compares against (the report's drift).
  UpstreamOutputs previous = {};
  std::filesystem::path Output(const std::string& name) const { return sink.StagePath(name); }
  const nlohmann::json& Option(const std::string& dotted_key) const;
};

class Stage {
 public:
  virtual ~Stage() = default;
  virtual const StageInfo& Info() const = 0;
  // Checks the stage's section of the resolved config (defaults filled in) beyond what its JSON
  // Schema can say: one field against another, and the rules its run-time parse applies. Called
  // when the workspace opens, so a bad value is refused before any work. InvalidInput names the
  // field, its value and the rule.
  [[nodiscard]] virtual Status ValidateOptions(const nlohmann::json& /*config*/) const {
    return Status::Ok();
  }
  // Per-episode stages implement RunEpisode, dataset stages RunDataset. Exceptions thrown from
  // dependencies are caught by the engine and reported as this stage's failure.
  [[nodiscard]] virtual Status RunEpisode(EpisodeContext& ctx);
  [[nodiscard]] virtual Status RunDataset(DatasetContext& ctx);
  // Files a per-episode stage reads besides upstream artifacts (a precomputed feature file, a
  // mesh): their content digests enter the fingerprint, so editing one reruns the stage. A file
  // that is missing fails the stage for that episode, naming it.
  virtual std::vector<std::filesystem::path> ExtraInputs(const EpisodeRef& /*episode*/,
                                                         const nlohmann::json& /*config*/) const {
    return {};
  }
};

// Looks up "a.b.c" in a JSON object; returns a null json for a missing path.
const nlohmann::json& LookupDotted(const nlohmann::json& root, const std::string& dotted_key);

}  // namespace giftprep

// The manifest: one small JSON record per episode (plus one per dataset stage) holding, for each
// stage, the fingerprint and its parts, the outputs with their digests and stat identities,
// timing, warnings and failures. Records are written atomically and after the outputs they
// describe, so a crash leaves work stale, never falsely fresh.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/status.h"

namespace giftprep {

inline constexpr char kManifestSchema[] = "giftprep.manifest/1";

struct OutputRecord {
  std::string path;  // relative to the workspace output folder
  FileStat stat;
  std::string digest;
};

// The inputs a fingerprint is made of, kept so `status --explain` can say which one changed.
struct FingerprintParts {
  std::string stage;
  int code_version = 0;
  std::string schema_version;
  std::map<std::string, std::string> config;    // dotted key -> canonical JSON of its value
  std::map<std::string, std::string> upstream;  // upstream stage -> its output digest
  std::string source_digest;                    // empty unless the stage reads the source
  std::string episodes_digest;                  // dataset stages: digest of all episode inputs
  // Files outside the workspace's artifacts that the stage reads (Stage::ExtraInputs), by path.
  // Only path and digest enter the fingerprint; the stat lets the next run skip re-hashing.
  std::map<std::string, OutputRecord> inputs;

  std::string Fingerprint() const;
};

// A fingerprint hashed in two steps: the declared parts (stage, versions, config) once, then for
// each episode what differs between episodes. Equal to FingerprintParts::Fingerprint; a no-op
// make checks 60,000 items with it without re-hashing the configuration of each.
class FingerprintPrefix {
 public:
  using Pairs = std::vector<std::pair<std::string_view, std::string_view>>;
  explicit FingerprintPrefix(const FingerprintParts& declared);
  // `upstream` (stage, output digest) and `inputs` (path, digest) sorted by their first.
  std::string Finish(const Pairs& upstream, std::string_view source_digest,
                     std::string_view episodes_digest, const Pairs& inputs) const;

 private:
  Hasher declared_;
};

struct StageRecord {
  bool ok = true;  // false: the last run failed, `error` says why
  std::string fingerprint;
  FingerprintParts parts;
  std::vector<OutputRecord> outputs;
  std::string output_digest;
  double duration_s = 0;
  std::string finished_at;  // UTC, ISO 8601
  std::vector<std::string> warnings;
  std::string error;
  // The failure was a mistake of the configuration (StatusCode::kInvalidConfig); not stored.
  bool config_error = false;
  // Dataset stages: per-episode input digests, to name the episodes whose inputs changed.
  std::map<std::string, std::string> episode_inputs;
  // OutputSink::Metrics of the last run, for the run log; not stored in the manifest.
  nlohmann::json metrics;
};

struct SourceRecord {
  std::string path;
  FileStat stat;
  std::string digest;
};

struct EpisodeRecord {
  std::string episode;
  SourceRecord source;
  std::map<std::string, StageRecord> stages;
};

// Combined digest of a stage's outputs: what downstream fingerprints see.
std::string OutputDigest(const std::vector<OutputRecord>& outputs);

// Reasons the current parts differ from the recorded ones, e.g. "config alpha.factor 3→4",
// "upstream alpha changed", "code version 1→2", "source changed". Empty if none differ.
std::vector<std::string> ExplainPartsChange(const FingerprintParts& recorded,
                                            const FingerprintParts& current);

std::filesystem::path EpisodeRecordPath(const std::filesystem::path& manifest_dir,
                                        const std::string& episode_id);

// Missing record -> nullopt; unreadable or corrupt record -> error naming the file.
// `identity`, when given, receives the stat identity of the record file that was parsed.
[[nodiscard]] StatusOr<std::optional<EpisodeRecord>> LoadEpisodeRecord(
    const std::filesystem::path& manifest_dir, const std::string& episode_id,
    FileStat* identity = nullptr);
// `temp_dir`: where the temp file of the atomic write goes (see WriteFileAtomic).
[[nodiscard]] Status StoreEpisodeRecord(const std::filesystem::path& manifest_dir,
                                        const EpisodeRecord& record,
                                        const std::filesystem::path& temp_dir = {});

struct StoreOptions {
  std::filesystem::path temp_dir;  // see WriteOptions
  bool durable = true;             // false: the caller makes it durable (SyncFilesystem)
  FileStat* identity = nullptr;    // receives the stat identity of the written record file
  // Receives the record as a later load will read it (text fields that were not UTF-8 are
  // written as U+FFFD, so this can differ from `record`).
  EpisodeRecord* as_stored = nullptr;
};
[[nodiscard]] Status StoreEpisodeRecord(const std::filesystem::path& manifest_dir,
                                        const EpisodeRecord& record, const StoreOptions& options);

[[nodiscard]] StatusOr<std::optional<StageRecord>> LoadDatasetRecord(
    const std::filesystem::path& dataset_dir, const std::string& stage);
[[nodiscard]] Status StoreDatasetRecord(const std::filesystem::path& dataset_dir,
                                        const std::string& stage, const StageRecord& record,
                                        const std::filesystem::path& temp_dir = {},
                                        bool durable = true);

nlohmann::json ToJson(const StageRecord& r);
nlohmann::json ToJson(const EpisodeRecord& r);

std::string NowUtcIso8601();

}  // namespace giftprep

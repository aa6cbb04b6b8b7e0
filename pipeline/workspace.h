// A workspace: the folder holding giftprep.yaml, its resolved config, its episode catalog, and the
// state folder `.giftprep/` (manifest, run logs, lock).
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/registry.h"
#include "pipeline/stage.h"
#include "pipeline/status.h"

namespace giftprep {

inline constexpr char kConfigFileName[] = "giftprep.yaml";

struct Workspace {
  std::filesystem::path root;
  std::filesystem::path config_path;
  nlohmann::json config;  // validated, defaults filled in
  std::filesystem::path state_dir;
  std::filesystem::path output_dir;
  std::vector<EpisodeRef> episodes;  // sorted by id, ids unique

  std::filesystem::path ManifestDir() const { return state_dir / "manifest"; }
  std::filesystem::path DatasetRecordDir() const { return state_dir / "dataset"; }
  std::filesystem::path RunLogDir() const { return state_dir / "runs"; }
  std::filesystem::path StagingDir() const { return state_dir / "staging"; }
  // The binary index of the manifest records, a cache that `make` rewrites (pipeline/index.h).
  std::filesystem::path IndexPath() const { return state_dir / "index.bin"; }
  // Temp files of atomic record writes: swept with the staging folder by an exclusive make.
  std::filesystem::path RecordTempDir() const { return StagingDir() / "records"; }
};

// Validates giftprep.yaml against the registry's schema and lists the episodes. Touches nothing
// on disk, so a bad config leaves the workspace exactly as it was.
[[nodiscard]] StatusOr<Workspace> OpenWorkspace(const std::filesystem::path& dir_or_file,
                                                const Registry& registry);

// Parses and validates config text alone (no catalog). `file_label` names it in errors.
[[nodiscard]] StatusOr<nlohmann::json> ValidateConfigText(const std::string& text,
                                                          const std::string& file_label,
                                                          const Registry& registry);

// Creates the state folders; an unwritable workspace is a clear kInvalidInput error.
[[nodiscard]] Status PrepareStateDirs(const Workspace& ws);

// Episode ids are relative paths: [A-Za-z0-9._-] components joined by '/', none "." or "..".
[[nodiscard]] Status ValidateEpisodeId(const std::string& id);

}  // namespace giftprep

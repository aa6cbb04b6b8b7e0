// Stage and source-adapter registry. The engine knows stages only through this; the CLI binary
// registers the shipped stages, tests register their own.
#pragma once

#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"

namespace giftprep {

// Turns one `sources[]` entry into episodes. `kind` selects the adapter.
class SourceAdapter {
 public:
  virtual ~SourceAdapter() = default;
  virtual std::string Kind() const = 0;
  // JSON Schema properties this kind adds to a source entry (beyond name, kind, path).
  virtual nlohmann::json ExtraProperties() const { return nlohmann::json::object(); }
  // `source` is the validated entry; `path` is its `path` resolved against the workspace;
  // `field` names the entry in errors ("giftprep.yaml: sources[0]").
  [[nodiscard]] virtual StatusOr<std::vector<EpisodeRef>> List(const nlohmann::json& source,
                                                               const std::filesystem::path& path,
                                                               const std::string& field) const = 0;

  // What `giftprep init` finds of this kind in a folder: the episodes a source entry would list,
  // and the `pattern` it needs (empty: the kind takes none).
  struct Detection {
    size_t episodes = 0;
    std::string pattern;
    std::string what;  // "3 HDF5 demo files holding 120 demos"
  };
  // nullopt when `folder` holds nothing of this kind (the default: a kind that cannot tell).
  virtual std::optional<Detection> Detect(const std::filesystem::path& folder) const {
    (void)folder;
    return std::nullopt;
  }
};

// The built-in `files` kind: every file under `path` matching `pattern` is one episode, with id
// "<name>/<relative path without extension>".
std::unique_ptr<SourceAdapter> MakeFilesSourceAdapter();

class Registry {
 public:
  Registry();  // registers the `files` source kind
  [[nodiscard]] Status AddStage(std::unique_ptr<Stage> stage);
  void AddSourceAdapter(std::unique_ptr<SourceAdapter> adapter);

  // Checks upstream names exist, dataset stages have no per-episode dependents, no cycles, source
  // kinds name registered source adapters, and stages that read the episode artifact have exactly
  // one provider of it for each source kind. Call it once every stage and adapter is registered.
  [[nodiscard]] Status Finalize();

  const std::vector<Stage*>& TopoOrder() const { return order_; }  // valid after Finalize
  Stage* FindStage(const std::string& name) const;
  const SourceAdapter* FindSourceAdapter(const std::string& kind) const;
  std::vector<std::string> StageNames() const;
  std::vector<std::string> SourceKinds() const;
  std::vector<const SourceAdapter*> SourceAdapters() const;

  // `targets` plus everything upstream of them, in topological order (all stages if empty).
  [[nodiscard]] StatusOr<std::vector<Stage*>> Closure(
      const std::vector<std::string>& targets) const;

  // The full workspace schema: schemas/config/giftprep.schema.json plus one section per stage.
  nlohmann::json ConfigSchema() const;

 private:
  std::vector<std::unique_ptr<Stage>> stages_;
  std::vector<std::unique_ptr<SourceAdapter>> adapters_;
  std::vector<Stage*> order_;
};

}  // namespace giftprep

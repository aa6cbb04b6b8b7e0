// What `giftprep inspect` shows of a file or an episode: content, not bookkeeping. Each returns
// a JSON object with a "kind"; a file that cannot be read is an error naming it.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "pipeline/registry.h"
#include "pipeline/status.h"
#include "pipeline/workspace.h"

namespace giftprep::cli {

// Tensors (name, dtype, shape) and the header's metadata, JSON values parsed.
[[nodiscard]] StatusOr<nlohmann::json> InspectSafetensors(const std::filesystem::path& path);

// An HDF5 demo file: its layout and demos, where the first demo's model_file comes from, the
// model's cameras and whether its assets resolve, with the asset roots of the workspace source
// that lists the file (`workspace`, when there is one), else the file's folder.
[[nodiscard]] StatusOr<nlohmann::json> InspectHdf5(const std::filesystem::path& path,
                                                   const std::optional<Workspace>& workspace);

// An episode of the workspace: instruction, cameras, frames kept, anchor, each stage's state
// and the report's findings, from what is committed.
[[nodiscard]] StatusOr<nlohmann::json> InspectEpisode(const Workspace& workspace,
                                                      const Registry& registry,
                                                      const std::string& episode_id);

}  // namespace giftprep::cli

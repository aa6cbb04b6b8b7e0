// Paths that an RGB-D episode folder's own files name (episode.json's mesh paths, image and mask
// folders, the labels file; object names that become mask folders). They are data, so each is
// confined: relative, inside the episode folder once symlinks are resolved, and, for a file to
// read, a regular file — never a device such as /dev/zero (which would hang a reader) or a path
// such as /etc/passwd or ../../other_episode.
#pragma once

#include <filesystem>
#include <string>

#include "pipeline/status.h"

namespace giftprep::ingest {

// `relative` under `folder`; InvalidInput naming `field` when it is absolute or leaves the folder.
[[nodiscard]] StatusOr<std::filesystem::path> PathInFolder(const std::filesystem::path& folder,
                                                           const std::string& relative,
                                                           const std::string& field);

// PathInFolder, and an existing regular file (NotFound when missing).
[[nodiscard]] StatusOr<std::filesystem::path> FileInFolder(const std::filesystem::path& folder,
                                                           const std::string& relative,
                                                           const std::string& field);

// A name used as one path component (per-object mask folders): [A-Za-z0-9._-]+, not . or ..
[[nodiscard]] Status CheckComponentName(const std::string& name, const std::string& field);

}  // namespace giftprep::ingest

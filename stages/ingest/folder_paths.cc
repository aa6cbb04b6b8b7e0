#include "stages/ingest/folder_paths.h"

#include <system_error>

#include "pipeline/fs.h"

namespace giftprep::ingest {

namespace fs = std::filesystem;

StatusOr<fs::path> PathInFolder(const fs::path& folder, const std::string& relative,
                                const std::string& field) {
  const fs::path rel(relative);
  if (relative.empty() || rel.is_absolute() || relative.find('\0') != std::string::npos) {
    return InvalidInput(field + ": \"" + relative +
                        "\" must be a non-empty path relative to the episode folder");
  }
  const fs::path root = fs::absolute(folder).lexically_normal();
  const fs::path joined = (root / rel).lexically_normal();
  if (!PathIsWithin(joined, root) || !PathIsWithin(ResolvedPath(joined), ResolvedPath(root))) {
    return InvalidInput(field + ": \"" + relative + "\" leaves the episode folder " +
                        root.string());
  }
  return joined;
}

StatusOr<fs::path> FileInFolder(const fs::path& folder, const std::string& relative,
                                const std::string& field) {
  GP_ASSIGN_OR_RETURN(fs::path path, PathInFolder(folder, relative, field));
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) return NotFound(field + ": " + path.string() + " does not exist");
  if (!fs::is_regular_file(st)) {
    return InvalidInput(field + ": " + path.string() + " is not a regular file");
  }
  return path;
}

Status CheckComponentName(const std::string& name, const std::string& field) {
  const bool ok = !name.empty() && name != "." && name != ".." &&
                  name.find_first_not_of(
                      "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                      "0123456789._-") == std::string::npos;
  if (!ok) {
    return InvalidInput(field + ": \"" + name +
                        "\" may hold only [A-Za-z0-9._-] (it names a folder), and not be . or ..");
  }
  return Status::Ok();
}

}  // namespace giftprep::ingest

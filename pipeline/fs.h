// Filesystem helpers: stat identity, whole-file read, and the atomic commit of files and folders
// (temp name, fsync, rename, fsync of the parent) that crash safety rests on.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/status.h"

namespace giftprep {

// What the stat cache compares: a file whose size, mtime and inode are unchanged is assumed to
// keep its digest; any difference forces a re-hash (never a rebuild on its own).
struct FileStat {
  bool exists = false;
  uint64_t size = 0;
  int64_t mtime_ns = 0;
  uint64_t inode = 0;
  bool SameIdentity(const FileStat& o) const {
    return exists && o.exists && size == o.size && mtime_ns == o.mtime_ns && inode == o.inode;
  }
};

FileStat StatFile(const std::filesystem::path& path);

// A folder held open, so that files under it are looked up from it rather than from the root
// (tens of thousands of stats in a no-op make).
class OpenFolder {
 public:
  explicit OpenFolder(const std::filesystem::path& path);
  ~OpenFolder();
  OpenFolder(const OpenFolder&) = delete;
  OpenFolder& operator=(const OpenFolder&) = delete;
  // StatFile of `path / relative`; without the folder (it could not be opened), by full path.
  FileStat Stat(const std::string& relative) const;
  // StatFile of `path`, looked up from the folder when it lies below it (fewer path components
  // for the kernel to walk than from the root).
  FileStat StatBelow(const std::filesystem::path& path) const;

 private:
  std::filesystem::path path_;
  int fd_ = -1;
};

// `spare_capacity`: extra bytes reserved past the end (simdjson wants padding, saving a copy).
// `identity`, when given, receives the stat identity of the file that was read (taken from the
// open descriptor, so it belongs to exactly the bytes returned).
[[nodiscard]] StatusOr<std::string> ReadFile(const std::filesystem::path& path,
                                             size_t spare_capacity = 0,
                                             FileStat* identity = nullptr);

// A file from outside the workspace, read whole: NotFound when it is not a regular file,
// InvalidInput naming the file and the limit when it holds more than `max_bytes` ("<path>: N
// bytes, more than the <max_bytes> a <what> may be"). At most max_bytes + 1 bytes are read, so a
// huge or growing file costs no more memory than the limit.
[[nodiscard]] StatusOr<std::string> ReadFileAtMost(const std::filesystem::path& path,
                                                   size_t max_bytes, std::string_view what);

struct WriteOptions {
  // Where the temp file goes (same filesystem); empty: next to the target. A killed writer's
  // leftovers then sit where the next exclusive run sweeps them.
  std::filesystem::path temp_dir;
  // false: no fsync of the file or its folder. For writes whose durability comes from a later
  // SyncFilesystem, or that are only a cache: a lost or torn file must then be harmless.
  bool durable = true;
  // When given, receives the stat identity of the file now at `path` (rename keeps mtime and
  // inode, so it is taken from the temp file's descriptor).
  FileStat* identity = nullptr;
};

// Writes bytes to a temp file, fsyncs, renames over `path`, fsyncs the folder (the fsyncs only
// when `options.durable`). The temp file is `<name>.tmp-<host>-<pid>-<n>`.
[[nodiscard]] Status WriteFileAtomic(const std::filesystem::path& path, std::string_view bytes,
                                     const WriteOptions& options);
[[nodiscard]] Status WriteFileAtomic(const std::filesystem::path& path, std::string_view bytes,
                                     const std::filesystem::path& temp_dir = {});

// syncfs(2) on the filesystem holding `path`: every write and rename made on it so far is durable
// when this returns Ok. One call stands for the fsyncs of a whole batch of files and folders.
[[nodiscard]] Status SyncFilesystem(const std::filesystem::path& path);

[[nodiscard]] Status FsyncPath(const std::filesystem::path& path);
[[nodiscard]] Status MakeDirs(const std::filesystem::path& path);

// A unique sibling name for temporary files and folders: "<name>.tmp-<host>-<pid>-<counter>"
// (the host keeps names unique when Slurm nodes share a filesystem).
std::filesystem::path TempSibling(const std::filesystem::path& path);

// True when `path` equals `root` or lies below it, comparing components (both absolute and
// lexically normal; symlinks are the caller's to resolve). Confines paths that data names.
bool PathIsWithin(const std::filesystem::path& path, const std::filesystem::path& root);

// The regular files directly in `folder` (symlinks followed), by name, in no particular order.
// Read with readdir and the entry types it gives, without a path object per entry: a source
// folder of 100,000 episodes is listed on every make.
[[nodiscard]] std::error_code ListRegularFiles(const std::filesystem::path& folder,
                                               std::vector<std::string>& names);

// Calls `visit` for every entry below `root` at any depth, following symlinked folders: datasets
// are often linked into a workspace. A folder reached a second time (a link cycle, two links to
// one dataset) is skipped. Descends into a folder only when `visit` returns true for it, and no
// deeper than kMaxListDepth levels. The error is the first the listing met (the entries before it
// were visited).
inline constexpr int kMaxListDepth = 32;
std::error_code ForEachEntryBelow(
    const std::filesystem::path& root,
    const std::function<bool(const std::filesystem::directory_entry&)>& visit);

// What a source lists as its files: the regular files in `folder` (below it, by
// ForEachEntryBelow, when `recursive`) whose names match the glob `pattern`, hidden ones left
// out, each as (path, path relative to `folder`), in no particular order.
struct ListedFile {
  std::filesystem::path path;
  std::filesystem::path relative;
};
[[nodiscard]] std::error_code ListMatchingFiles(const std::filesystem::path& folder,
                                                const std::string& pattern, bool recursive,
                                                std::vector<ListedFile>& files);

// `path` with symlinks resolved as far as it exists (weakly_canonical), lexically normal; on an
// error, `path` lexically normalised.
std::filesystem::path ResolvedPath(const std::filesystem::path& path);

}  // namespace giftprep

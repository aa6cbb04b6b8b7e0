#include "pipeline/fs.h"

#include <dirent.h>
#include <fcntl.h>
#include <fnmatch.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <set>
#include <system_error>
#include <utility>

namespace giftprep {

namespace fs = std::filesystem;

namespace {
std::string Errno() { return std::strerror(errno); }

FileStat FromStat(const struct stat& st) {
  FileStat out;
  if (!S_ISREG(st.st_mode)) return out;
  out.exists = true;
  out.size = static_cast<uint64_t>(st.st_size);
  out.mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000LL + st.st_mtim.tv_nsec;
  out.inode = static_cast<uint64_t>(st.st_ino);
  return out;
}
}  // namespace

FileStat StatFile(const fs::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return {};
  return FromStat(st);
}

OpenFolder::OpenFolder(const fs::path& path)
    : path_(path), fd_(::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)) {}

OpenFolder::~OpenFolder() {
  if (fd_ >= 0) ::close(fd_);
}

FileStat OpenFolder::Stat(const std::string& relative) const {
  if (fd_ < 0 || relative.empty() || relative.front() == '/') return StatFile(path_ / relative);
  struct stat st {};
  if (::fstatat(fd_, relative.c_str(), &st, 0) != 0) return {};
  return FromStat(st);
}

FileStat OpenFolder::StatBelow(const fs::path& path) const {
  const std::string& folder = path_.native();
  const std::string& full = path.native();
  if (fd_ < 0 || folder.empty() || full.size() <= folder.size() + 1 ||
      full.compare(0, folder.size(), folder) != 0 ||
      (folder.back() != '/' && full[folder.size()] != '/')) {
    return StatFile(path);
  }
  const char* relative = full.c_str() + folder.size() + (folder.back() == '/' ? 0 : 1);
  if (*relative == '/' || std::strstr(relative, "..") != nullptr) return StatFile(path);
  struct stat st {};
  if (::fstatat(fd_, relative, &st, 0) != 0) return {};
  return FromStat(st);
}

StatusOr<std::string> ReadFile(const fs::path& path, size_t spare_capacity, FileStat* identity) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return NotFound(path.string() + ": no such file");
    return IoError(path.string() + ": cannot open: " + Errno());
  }
  // Read straight into the string, sized by fstat, and stop at that size: one read() per small
  // file, which matters when a no-op make reads 10,000 manifest records. Files read this way are
  // replaced by rename, never grown in place; without a size, read until read() returns 0.
  struct stat st {};
  const bool have_stat = ::fstat(fd, &st) == 0;
  const size_t expected = have_stat && st.st_size > 0 ? static_cast<size_t>(st.st_size) : 0;
  if (identity) *identity = have_stat ? FromStat(st) : FileStat{};
  std::string out;
  out.reserve(expected + spare_capacity);
  out.resize(expected > 0 ? expected : 65536);
  size_t filled = 0;
  while (true) {
    if (filled == out.size()) out.resize(out.size() * 2);
    const ssize_t n = ::read(fd, out.data() + filled, out.size() - filled);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string err = Errno();
      ::close(fd);
      return IoError(path.string() + ": read failed: " + err);
    }
    if (n == 0) break;
    filled += static_cast<size_t>(n);
    if (expected > 0 && filled == expected) break;  // records are replaced by rename, not grown
  }
  ::close(fd);
  out.resize(filled);
  return out;
}

StatusOr<std::string> ReadFileAtMost(const fs::path& path, size_t max_bytes,
                                     std::string_view what) {
  const auto too_large = [&](const std::string& size) {
    const std::string limit = max_bytes % (size_t{1} << 20) == 0
                                  ? std::to_string(max_bytes >> 20) + " MiB"
                                  : std::to_string(max_bytes) + " bytes";
    return InvalidInput(path.string() + ": " + size + " bytes, more than the " + limit + " a " +
                        std::string(what) + " may be");
  };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    if (errno == ENOENT || errno == ENOTDIR) return NotFound(path.string() + ": no such file");
    return IoError(path.string() + ": cannot open: " + Errno());
  }
  // The descriptor's own size and type: a file swapped after a check by name cannot pass it.
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return NotFound(path.string() + ": not a regular file");
  }
  if (static_cast<uintmax_t>(st.st_size) > max_bytes) {
    ::close(fd);
    return too_large(std::to_string(st.st_size));
  }
  // Read at most one byte past the limit, whatever the size said (a file growing meanwhile).
  std::string out(max_bytes + 1 < size_t{65536} ? max_bytes + 1 : size_t{65536}, '\0');
  size_t filled = 0;
  while (true) {
    if (filled == out.size()) {
      if (out.size() > max_bytes) break;
      out.resize(std::min(out.size() * 2, max_bytes + 1));
    }
    const ssize_t n = ::read(fd, out.data() + filled, out.size() - filled);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string err = Errno();
      ::close(fd);
      return IoError(path.string() + ": read failed: " + err);
    }
    if (n == 0) break;
    filled += static_cast<size_t>(n);
  }
  ::close(fd);
  if (filled > max_bytes) return too_large("over " + std::to_string(max_bytes));
  out.resize(filled);
  return out;
}

fs::path TempSibling(const fs::path& path) {
  static std::atomic<uint64_t> counter{0};
  static const std::string host = [] {
    char buf[256] = {};
    return ::gethostname(buf, sizeof(buf) - 1) == 0 ? std::string(buf) : std::string("host");
  }();
  return fs::path(path.string() + ".tmp-" + host + "-" + std::to_string(::getpid()) + "-" +
                  std::to_string(counter.fetch_add(1)));
}

Status FsyncPath(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError(path.string() + ": cannot open for fsync: " + Errno());
  const int rc = ::fsync(fd);
  const std::string err = rc != 0 ? Errno() : "";
  ::close(fd);
  if (rc != 0) return IoError(path.string() + ": fsync failed: " + err);
  return Status::Ok();
}

Status MakeDirs(const fs::path& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) return IoError(path.string() + ": cannot create folder: " + ec.message());
  return Status::Ok();
}

Status WriteFileAtomic(const fs::path& path, std::string_view bytes, const WriteOptions& options) {
  const fs::path tmp = options.temp_dir.empty() ? TempSibling(path)
                                                : TempSibling(options.temp_dir / path.filename());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return IoError(tmp.string() + ": cannot create: " + Errno());
  auto fail = [&](const std::string& what) {
    const std::string err = Errno();
    ::close(fd);
    ::unlink(tmp.c_str());
    return IoError(tmp.string() + ": " + what + " failed: " + err);
  };
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return fail("write");
    }
    done += static_cast<size_t>(n);
  }
  if (options.durable && ::fsync(fd) != 0) return fail("fsync");
  if (options.identity) {
    struct stat st {};
    if (::fstat(fd, &st) != 0) return fail("fstat");
    *options.identity = FromStat(st);
  }
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string err = Errno();
    ::unlink(tmp.c_str());
    return IoError(path.string() + ": rename failed: " + err);
  }
  if (!options.durable) return Status::Ok();
  return FsyncPath(path.parent_path().empty() ? fs::path(".") : path.parent_path());
}

Status WriteFileAtomic(const fs::path& path, std::string_view bytes, const fs::path& temp_dir) {
  return WriteFileAtomic(path, bytes, WriteOptions{.temp_dir = temp_dir});
}

Status SyncFilesystem(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError(path.string() + ": cannot open for syncfs: " + Errno());
  const int rc = ::syncfs(fd);
  const std::string err = rc != 0 ? Errno() : "";
  ::close(fd);
  if (rc != 0) return IoError(path.string() + ": syncfs failed: " + err);
  return Status::Ok();
}

bool PathIsWithin(const std::filesystem::path& path, const std::filesystem::path& root) {
  auto pi = path.begin();
  for (const std::filesystem::path& r : root) {
    if (r.empty()) continue;  // a trailing separator
    if (pi == path.end() || *pi != r) return false;
    ++pi;
  }
  return true;
}

std::filesystem::path ResolvedPath(const std::filesystem::path& path) {
  std::error_code ec;
  std::filesystem::path resolved = std::filesystem::weakly_canonical(path, ec);
  return ec ? path.lexically_normal() : resolved.lexically_normal();
}

std::error_code ListRegularFiles(const fs::path& folder, std::vector<std::string>& names) {
  DIR* dir = ::opendir(folder.c_str());
  if (dir == nullptr) return {errno, std::generic_category()};
  const int fd = ::dirfd(dir);
  std::error_code ec;
  while (true) {
    errno = 0;
    const struct dirent* e = ::readdir(dir);
    if (e == nullptr) {
      if (errno != 0) ec = {errno, std::generic_category()};
      break;
    }
    const std::string_view name = e->d_name;
    if (name == "." || name == "..") continue;
    bool regular = e->d_type == DT_REG;
    if (e->d_type == DT_LNK || e->d_type == DT_UNKNOWN) {  // the type of what it names
      struct stat st {};
      regular = ::fstatat(fd, e->d_name, &st, 0) == 0 && S_ISREG(st.st_mode);
    }
    if (regular) names.emplace_back(name);
  }
  ::closedir(dir);
  return ec;
}

std::error_code ForEachEntryBelow(
    const std::filesystem::path& root,
    const std::function<bool(const std::filesystem::directory_entry&)>& visit) {
  std::error_code ec;
  // Folders entered, by device and inode: a folder reached again (a link cycle, or two links to
  // one dataset) is neither visited nor entered twice.
  std::set<std::pair<dev_t, ino_t>> entered;
  auto first_time = [&entered](const fs::path& folder) {
    struct stat st {};
    return ::stat(folder.c_str(), &st) != 0 || entered.emplace(st.st_dev, st.st_ino).second;
  };
  (void)first_time(root);
  for (auto it = fs::recursive_directory_iterator(
           root, fs::directory_options::follow_directory_symlink, ec);
       !ec && it != fs::end(it); it.increment(ec)) {
    std::error_code type_ec;
    if (it->is_directory(type_ec) && !first_time(it->path())) {
      it.disable_recursion_pending();
      continue;
    }
    const bool descend = visit(*it);
    if (!descend || it.depth() + 1 >= kMaxListDepth) it.disable_recursion_pending();
  }
  return ec;
}

std::error_code ListMatchingFiles(const fs::path& folder, const std::string& pattern,
                                  bool recursive, std::vector<ListedFile>& files) {
  auto matches = [&](const std::string& name) {
    return !name.starts_with(".") && ::fnmatch(pattern.c_str(), name.c_str(), 0) == 0;
  };
  if (!recursive) {
    std::vector<std::string> names;
    const std::error_code ec = ListRegularFiles(folder, names);
    files.reserve(files.size() + names.size());
    for (const std::string& name : names) {
      if (matches(name)) files.push_back({folder / name, fs::path(name)});
    }
    return ec;
  }
  return ForEachEntryBelow(folder, [&](const fs::directory_entry& e) {
    if (e.is_regular_file() && matches(e.path().filename().string())) {
      files.push_back({e.path(), e.path().lexically_relative(folder)});  // no syscalls
    }
    return true;
  });
}

}  // namespace giftprep

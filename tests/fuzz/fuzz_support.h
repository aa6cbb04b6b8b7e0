// Helpers shared by the fuzz targets: scratch files for parsers that read from a path, and a
// container that packs several named files into one fuzz input.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace giftprep::fuzz {

// A folder of this process under $TMPDIR (tests/fuzz/run_fuzzer.sh points TMPDIR at a private
// folder it removes afterwards), emptied and reused by every input.
inline std::filesystem::path ScratchDir(const std::string& name) {
  const char* tmp = std::getenv("TMPDIR");
  std::filesystem::path dir = std::filesystem::path(tmp != nullptr ? tmp : "/tmp") /
                              ("giftprep-fuzz-" + std::to_string(::getpid())) / name;
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  std::filesystem::create_directories(dir);
  return dir;
}

// False when the file cannot be written (a packed input may name "a" and then "a/b"): the
// harness skips that file, as if the input had not held it.
inline bool WriteBytes(const std::filesystem::path& path, std::string_view bytes) {
  std::error_code ec;
  std::filesystem::create_directories(path.parent_path(), ec);
  if (ec) return false;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  return static_cast<bool>(out);
}

// A relative path made only of [A-Za-z0-9._-] parts joined by '/', none "." or "..", at most 4
// deep: a packed file never lands outside the folder the harness owns.
inline bool SafeRelativeName(std::string_view name) {
  if (name.empty() || name.size() > 100 || name.front() == '/' || name.back() == '/') return false;
  int parts = 0;
  size_t start = 0;
  while (start <= name.size()) {
    size_t slash = name.find('/', start);
    if (slash == std::string_view::npos) slash = name.size();
    const std::string_view part = name.substr(start, slash - start);
    if (part.empty() || part == "." || part == ".." || ++parts > 4) return false;
    for (const char c : part) {
      const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                      c == '.' || c == '_' || c == '-';
      if (!ok) return false;
    }
    start = slash + 1;
  }
  return true;
}

// Several files in one input: the bytes up to the first line "=== NAME" are the file
// `first_name`; each "=== NAME" line starts the next file (NAME a relative path, see
// SafeRelativeName; a section with a bad name is dropped). The newline before "===" belongs to
// the separator, so a file may end without one.
inline std::vector<std::pair<std::string, std::string>> SplitFiles(std::string_view input,
                                                                   const std::string& first_name) {
  std::vector<std::pair<std::string, std::string>> files;
  std::string name = first_name;
  size_t pos = 0;
  while (true) {
    const size_t sep = input.find("\n=== ", pos);
    const std::string_view body =
        input.substr(pos, sep == std::string_view::npos ? std::string_view::npos : sep - pos);
    if (SafeRelativeName(name)) files.emplace_back(name, std::string(body));
    if (sep == std::string_view::npos) break;
    const size_t name_start = sep + 5;
    size_t name_end = input.find('\n', name_start);
    if (name_end == std::string_view::npos) name_end = input.size();
    name = std::string(input.substr(name_start, name_end - name_start));
    pos = std::min(name_end + 1, input.size());
  }
  return files;
}

}  // namespace giftprep::fuzz

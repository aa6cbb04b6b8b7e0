// The workspace index: one binary file (`.giftprep/index.bin`) holding, per episode, what a no-op
// `make` or `status` needs to prove the episode's stages fresh without parsing its manifest
// record: fingerprints, output digests and stat identities, the source's identity and digest.
//
// It is a cache, never the truth. Each entry carries the stat identity (size, mtime_ns, inode) of
// the record file it was derived from, and is used only while that file still has that identity;
// anything else (no index, a torn or foreign file, a failed checksum, an entry whose record was
// rewritten since) sends the episode down the path that reads its record. So a stale index left by
// a crash costs time, never correctness. Format: schemas/manifest/README.md.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/manifest.h"
#include "pipeline/status.h"

namespace giftprep {

inline constexpr uint32_t kIndexVersion = 2;
// Bounds on what a file may claim, so a corrupt one cannot make the reader allocate or loop
// without end. Far above a real workspace (about 1 KiB per episode).
inline constexpr uint64_t kMaxIndexBytes = uint64_t{1} << 32;
inline constexpr uint32_t kMaxIndexString = 1 << 20;

struct IndexStage {
  std::string name;
  bool ok = false;
  std::string fingerprint;  // of the recorded parts, recomputed when the entry is made
  std::string output_digest;
  std::vector<OutputRecord> outputs;
  std::vector<OutputRecord> inputs;  // extra inputs, `path` being the key in the parts
};

struct IndexEntry {
  std::string episode;
  FileStat record;  // identity of the record file the entry describes
  bool has_source = false;
  SourceRecord source;
  std::vector<IndexStage> stages;
};

// The entry for `record` as stored in a file of identity `record_identity`.
IndexEntry IndexEntryFromRecord(const EpisodeRecord& record, const FileStat& record_identity);

// An index file read in one go. Entries are decoded on lookup, so workers decode in parallel.
class IndexReader {
 public:
  IndexReader() = default;
  IndexReader(IndexReader&&) = default;
  IndexReader& operator=(IndexReader&&) = default;

  // A missing or unusable file gives an empty reader; `why` (if given) then says what was wrong.
  static IndexReader Load(const std::filesystem::path& path, std::string* why = nullptr);

  bool empty() const { return entries_.empty(); }
  size_t bytes() const { return buffer_.size(); }
  size_t size() const { return entries_.size(); }
  // The encoded entry, for copying into the next index unchanged; empty if absent.
  std::string_view Raw(const std::string& episode) const;
  // nullopt if absent or malformed.
  std::optional<IndexEntry> Find(const std::string& episode) const;
  // Find into `entry`, reusing its strings and vectors (false: absent or malformed, `entry`
  // then holds garbage).
  bool FindInto(const std::string& episode, IndexEntry& entry) const;

 private:
  [[nodiscard]] bool Parse(std::string* why);

  std::string buffer_;
  std::unordered_map<std::string_view, std::string_view> entries_;  // episode -> entry bytes
};

class IndexWriter {
 public:
  void Reserve(size_t bytes) { payload_.reserve(bytes); }
  void AddRaw(std::string_view encoded);
  // False (and nothing added) when the entry holds a digest that is not 32 lowercase hex
  // characters, which the compact format cannot store: that episode is judged from its record.
  [[nodiscard]] bool Add(const IndexEntry& entry);
  size_t size() const { return count_; }
  // The whole file: header and entries.
  std::string Encode() const;
  // Written atomically but not fsynced: a lost or torn index is only rebuilt.
  [[nodiscard]] Status Write(const std::filesystem::path& path,
                             const std::filesystem::path& temp_dir) const;

 private:
  std::string payload_;
  uint32_t count_ = 0;
};

// Decodes one encoded entry; nullopt when malformed. Exposed for tests.
std::optional<IndexEntry> DecodeIndexEntry(std::string_view encoded);

}  // namespace giftprep

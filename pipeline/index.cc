#include "pipeline/index.h"

#include <bit>
#include <cstring>

#include "pipeline/hash.h"

namespace giftprep {

namespace fs = std::filesystem;

namespace {

static_assert(std::endian::native == std::endian::little, "the index is little-endian");

constexpr char kMagic[8] = {'G', 'P', 'I', 'N', 'D', 'E', 'X', '\n'};
constexpr size_t kDigestChars = 32;                            // XXH3-128 hex of the payload
constexpr size_t kHeaderBytes = 8 + 4 + 4 + 8 + kDigestChars;  // magic version count size digest
constexpr size_t kStatBytes = 24;
constexpr size_t kRawDigestBytes = 16;  // a 32-character hex digest, stored as its bytes
constexpr char kHexDigits[] = "0123456789abcdef";

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

// Appends little-endian fields. Lengths and counts are LEB128 varints; digests (lowercase hex of
// 16 bytes, as every digest the engine makes is) are stored as their 16 bytes, which halves an
// entry. A digest of another form cannot be stored: `ok()` is then false.
class Encoder {
 public:
  explicit Encoder(std::string& out) : out_(out) {}
  bool ok() const { return ok_; }
  template <typename T>
  void Put(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    out_.append(b, sizeof(T));
  }
  void Varint(uint64_t v) {
    while (v >= 0x80) {
      out_.push_back(static_cast<char>((v & 0x7f) | 0x80));
      v >>= 7;
    }
    out_.push_back(static_cast<char>(v));
  }
  void Str(std::string_view s) {
    Varint(s.size());
    out_.append(s);
  }
  void Digest(std::string_view hex) {
    if (hex.size() != 2 * kRawDigestBytes) {
      ok_ = false;
      return;
    }
    for (size_t i = 0; i < kRawDigestBytes; ++i) {
      const int hi = HexValue(hex[2 * i]);
      const int lo = HexValue(hex[2 * i + 1]);
      if (hi < 0 || lo < 0) ok_ = false;
      out_.push_back(static_cast<char>((hi << 4) | (lo & 15)));
    }
  }
  void Stat(const FileStat& s) {
    Put(s.size);
    Put(s.mtime_ns);
    Put(s.inode);
  }
  void File(const OutputRecord& o) {
    Str(o.path);
    Stat(o.stat);
    Digest(o.digest);
  }

 private:
  std::string& out_;
  bool ok_ = true;
};

// Reads what Encoder wrote; every read is bounds-checked and a failed one sticks.
class Decoder {
 public:
  explicit Decoder(std::string_view in) : in_(in) {}
  bool ok() const { return ok_; }
  bool done() const { return ok_ && pos_ == in_.size(); }
  size_t left() const { return in_.size() - pos_; }

  template <typename T>
  T Get() {
    T v{};
    if (!Need(sizeof(T))) return v;
    std::memcpy(&v, in_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  // At most 10 bytes; a longer or unterminated one fails.
  uint64_t Varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      if (!Need(1)) return 0;
      const auto byte = static_cast<uint8_t>(in_[pos_++]);
      v |= static_cast<uint64_t>(byte & 0x7f) << shift;
      if ((byte & 0x80) == 0) return v;
    }
    ok_ = false;
    return 0;
  }
  std::string Str() { return std::string(View()); }
  // Into an existing string, reusing its buffer (a worker decodes thousands of entries).
  void StrInto(std::string& out) { out.assign(View()); }
  std::string_view View() {
    const uint64_t n = Varint();
    if (n > kMaxIndexString) ok_ = false;
    if (!ok_ || !Need(n)) return {};
    const std::string_view s = in_.substr(pos_, n);
    pos_ += n;
    return s;
  }
  void DigestInto(std::string& hex) {
    if (!Need(kRawDigestBytes)) return;
    hex.resize(2 * kRawDigestBytes);
    for (size_t i = 0; i < kRawDigestBytes; ++i) {
      const auto byte = static_cast<uint8_t>(in_[pos_ + i]);
      hex[2 * i] = kHexDigits[byte >> 4];
      hex[2 * i + 1] = kHexDigits[byte & 15];
    }
    pos_ += kRawDigestBytes;
  }
  FileStat Stat() {
    FileStat s;
    s.size = Get<uint64_t>();
    s.mtime_ns = Get<int64_t>();
    s.inode = Get<uint64_t>();
    s.exists = ok_;
    return s;
  }
  void FileInto(OutputRecord& o) {
    StrInto(o.path);
    o.stat = Stat();
    DigestInto(o.digest);
  }
  // A count of items of at least `min_bytes` each, refused when the rest cannot hold them.
  uint32_t Count(size_t min_bytes) {
    const uint64_t n = Varint();
    if (ok_ && n > left() / min_bytes) ok_ = false;
    return ok_ ? static_cast<uint32_t>(n) : 0;
  }

 private:
  bool Need(size_t n) {
    if (ok_ && n <= left()) return true;
    ok_ = false;
    return false;
  }
  std::string_view in_;
  size_t pos_ = 0;
  bool ok_ = true;
};

constexpr size_t kMinFileBytes = 1 + kStatBytes + kRawDigestBytes;

void DecodeFilesInto(Decoder& d, std::vector<OutputRecord>& files) {
  const uint32_t n = d.Count(kMinFileBytes);
  files.resize(n);
  for (uint32_t i = 0; i < n && d.ok(); ++i) d.FileInto(files[i]);
}

void DecodeStageInto(Decoder& d, IndexStage& s) {
  d.StrInto(s.name);
  s.ok = d.Get<uint8_t>() == 1;
  d.DigestInto(s.fingerprint);
  d.DigestInto(s.output_digest);
  DecodeFilesInto(d, s.outputs);
  DecodeFilesInto(d, s.inputs);
}

void EncodeFiles(Encoder& e, const std::vector<OutputRecord>& files) {
  e.Varint(files.size());
  for (const auto& f : files) e.File(f);
}

}  // namespace

IndexEntry IndexEntryFromRecord(const EpisodeRecord& record, const FileStat& record_identity) {
  IndexEntry e;
  e.episode = record.episode;
  e.record = record_identity;
  e.has_source = !record.source.path.empty();
  e.source = record.source;
  for (const auto& [name, st] : record.stages) {
    IndexStage s;
    s.name = name;
    s.ok = st.ok;
    s.fingerprint = st.parts.Fingerprint();
    s.output_digest = st.output_digest;
    s.outputs = st.outputs;
    for (const auto& [key, in] : st.parts.inputs) s.inputs.push_back({key, in.stat, in.digest});
    e.stages.push_back(std::move(s));
  }
  return e;
}

namespace {
bool DecodeIndexEntryInto(std::string_view encoded, IndexEntry& e) {
  Decoder outer(encoded);
  const std::string_view body = outer.View();
  if (!outer.done()) return false;
  Decoder d(body);
  d.StrInto(e.episode);
  e.record = d.Stat();
  e.has_source = d.Get<uint8_t>() == 1;
  if (e.has_source) {
    d.StrInto(e.source.path);
    e.source.stat = d.Stat();
    d.DigestInto(e.source.digest);
  } else {
    e.source = {};
  }
  const uint32_t n = d.Count(1 + 1 + 2 * kRawDigestBytes + 1 + 1);
  e.stages.resize(n);
  for (uint32_t i = 0; i < n && d.ok(); ++i) DecodeStageInto(d, e.stages[i]);
  return d.done();
}
}  // namespace

std::optional<IndexEntry> DecodeIndexEntry(std::string_view encoded) {
  IndexEntry e;
  if (!DecodeIndexEntryInto(encoded, e)) return std::nullopt;
  return e;
}

IndexReader IndexReader::Load(const fs::path& path, std::string* why) {
  IndexReader r;
  const FileStat st = StatFile(path);
  std::string reason;
  if (!st.exists) {
    reason = "no index";
  } else if (st.size < kHeaderBytes || st.size > kMaxIndexBytes) {
    reason = "index size " + std::to_string(st.size) + " out of bounds";
  } else if (auto text = ReadFile(path); !text.ok()) {
    reason = text.status().message();
  } else {
    // At least a header, so the buffer is on the heap and the views into it survive moves.
    r.buffer_ = std::move(*text);
    if (!r.Parse(&reason)) r = IndexReader();
  }
  if (why) *why = r.empty() && reason.empty() ? "empty index" : reason;
  return r;
}

bool IndexReader::Parse(std::string* why) {
  Decoder header(std::string_view(buffer_).substr(0, std::min(buffer_.size(), kHeaderBytes)));
  char magic[8];
  for (char& c : magic) c = static_cast<char>(header.Get<uint8_t>());
  const auto version = header.Get<uint32_t>();
  const auto count = header.Get<uint32_t>();
  const auto payload_size = header.Get<uint64_t>();
  if (!header.ok() || std::memcmp(magic, kMagic, sizeof(kMagic)) != 0) {
    *why = "not an index file";
    return false;
  }
  if (version != kIndexVersion) {
    *why =
        "index version " + std::to_string(version) + ", expected " + std::to_string(kIndexVersion);
    return false;
  }
  const std::string_view payload = std::string_view(buffer_).substr(kHeaderBytes);
  if (payload_size != payload.size()) {
    *why = "index truncated or extended";
    return false;
  }
  const std::string_view digest = std::string_view(buffer_).substr(8 + 4 + 4 + 8, kDigestChars);
  if (HashBytes(payload) != digest) {
    *why = "index checksum mismatch";
    return false;
  }
  Decoder d(payload);
  entries_.reserve(std::min<size_t>(count, payload.size() / 8));
  bool malformed = false;
  for (uint32_t i = 0; i < count && !malformed; ++i) {
    const size_t at = payload.size() - d.left();
    const std::string_view body = d.View();
    const size_t end = payload.size() - d.left();
    Decoder id(body);
    const std::string_view episode = id.View();
    malformed = !d.ok() || !id.ok();
    if (!malformed) entries_[episode] = payload.substr(at, end - at);
  }
  if (malformed || !d.done()) {
    entries_.clear();
    *why = "index entries malformed";
    return false;
  }
  return true;
}

std::string_view IndexReader::Raw(const std::string& episode) const {
  auto it = entries_.find(episode);
  return it == entries_.end() ? std::string_view() : it->second;
}

bool IndexReader::FindInto(const std::string& episode, IndexEntry& entry) const {
  const std::string_view raw = Raw(episode);
  return !raw.empty() && DecodeIndexEntryInto(raw, entry) && entry.episode == episode;
}

std::optional<IndexEntry> IndexReader::Find(const std::string& episode) const {
  const std::string_view raw = Raw(episode);
  if (raw.empty()) return std::nullopt;
  std::optional<IndexEntry> e = DecodeIndexEntry(raw);
  if (e && e->episode != episode) return std::nullopt;
  return e;
}

void IndexWriter::AddRaw(std::string_view encoded) {
  payload_.append(encoded);
  ++count_;
}

bool IndexWriter::Add(const IndexEntry& entry) {
  std::string body;
  Encoder e(body);
  e.Str(entry.episode);
  e.Stat(entry.record);
  e.Put(static_cast<uint8_t>(entry.has_source ? 1 : 0));
  if (entry.has_source) {
    e.Str(entry.source.path);
    e.Stat(entry.source.stat);
    e.Digest(entry.source.digest);
  }
  e.Varint(entry.stages.size());
  for (const auto& s : entry.stages) {
    e.Str(s.name);
    e.Put(static_cast<uint8_t>(s.ok ? 1 : 0));
    e.Digest(s.fingerprint);
    e.Digest(s.output_digest);
    EncodeFiles(e, s.outputs);
    EncodeFiles(e, s.inputs);
  }
  if (!e.ok()) return false;
  Encoder(payload_).Str(body);
  ++count_;
  return true;
}

std::string IndexWriter::Encode() const {
  std::string out;
  out.reserve(kHeaderBytes + payload_.size());
  out.append(kMagic, sizeof(kMagic));
  Encoder e(out);
  e.Put(kIndexVersion);
  e.Put(count_);
  e.Put(static_cast<uint64_t>(payload_.size()));
  out += HashBytes(payload_);
  out += payload_;
  return out;
}

Status IndexWriter::Write(const fs::path& path, const fs::path& temp_dir) const {
  return WriteFileAtomic(path, Encode(), {.temp_dir = temp_dir, .durable = false});
}

}  // namespace giftprep

#include "stages/replay/robocasa_files.h"

#include <unzip.h>
#include <zlib.h>

#include <algorithm>
#include <bit>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace giftprep::replay {

namespace {

// The .npy data is copied as is into doubles: a big-endian host would need byte swaps.
static_assert(std::endian::native == std::endian::little, "npy reading assumes little-endian");

constexpr size_t kChunkBytes = size_t{1} << 16;
// numpy itself refuses headers over 10000 bytes unless asked; v2/v3 headers may be longer for
// wide structured dtypes, which are refused anyway, so anything past this is garbage.
constexpr size_t kMaxNpyHeaderBytes = size_t{1} << 16;
// More members than any np.savez call writes; bounds the directory walk on a corrupt zip.
constexpr size_t kMaxNpzMembers = 100000;
// Members named in the "no array" error; the rest are counted.
constexpr size_t kListedMembers = 32;
constexpr int kMaxLiteralDepth = 16;

// A file that exists and is a regular file; an error naming `path` otherwise.
Status CheckRegularFile(const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (st.type() == std::filesystem::file_type::not_found) {
    return InvalidInput(path + ": no such file");
  }
  if (ec) return InvalidInput(path + ": cannot open: " + ec.message());
  if (!std::filesystem::is_regular_file(st)) return InvalidInput(path + ": not a regular file");
  return Status::Ok();
}

// --- gzip ---

// Ends the inflate stream on every path out of ReadGzipFile.
class Inflater {
 public:
  Inflater() = default;
  Inflater(const Inflater&) = delete;
  Inflater& operator=(const Inflater&) = delete;
  ~Inflater() {
    if (initialised_) inflateEnd(&stream_);
  }
  // 15 + 16: a gzip wrapper only; a zlib or raw deflate stream is not a .gz file.
  bool Init() {
    initialised_ = inflateInit2(&stream_, 15 + 16) == Z_OK;
    return initialised_;
  }
  z_stream& stream() { return stream_; }

 private:
  z_stream stream_{};
  bool initialised_ = false;
};

// --- .npy header: the Python literal dict np.save writes ---

struct PyValue {
  enum class Kind { kString, kBool, kNone, kInt, kTuple, kList };
  Kind kind = Kind::kNone;
  std::string text;       // kString
  bool truth = false;     // kBool
  uint64_t number = 0;    // kInt
  bool negative = false;  // kInt
  bool too_big = false;   // kInt: more than 64 bits
  std::vector<PyValue> items;
};

// A bounded recursive-descent parser over the header's text: every step consumes a character
// or fails, and nesting stops at kMaxLiteralDepth, so garbage ends in an error.
class LiteralParser {
 public:
  LiteralParser(const std::string& text, std::string where)
      : text_(text), where_(std::move(where)) {}

  Status ParseDict(std::vector<std::pair<std::string, PyValue>>* entries) {
    SkipSpace();
    if (!Eat('{')) return Fail("expected '{'");
    while (true) {
      SkipSpace();
      if (Eat('}')) break;
      PyValue key;
      GP_RETURN_IF_ERROR(ParseValue(&key, 1));
      if (key.kind != PyValue::Kind::kString) return Fail("dict key is not a string");
      SkipSpace();
      if (!Eat(':')) return Fail("expected ':'");
      PyValue value;
      GP_RETURN_IF_ERROR(ParseValue(&value, 1));
      entries->emplace_back(std::move(key.text), std::move(value));
      SkipSpace();
      if (Eat('}')) break;
      if (!Eat(',')) return Fail("expected ',' or '}'");
    }
    SkipSpace();
    if (pos_ != text_.size()) return Fail("text after the dict");
    return Status::Ok();
  }

 private:
  Status Fail(const std::string& what) const {
    return InvalidInput(where_ + "header: " + what + " at offset " + std::to_string(pos_));
  }
  void SkipSpace() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t' ||
                                   text_[pos_] == '\n' || text_[pos_] == '\r')) {
      ++pos_;
    }
  }
  bool Eat(char c) {
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  bool EatWord(const char* word) {
    const size_t n = std::strlen(word);
    if (text_.compare(pos_, n, word) != 0) return false;
    pos_ += n;
    return true;
  }

  Status ParseValue(PyValue* out, int depth) {
    if (depth > kMaxLiteralDepth) return Fail("nesting too deep");
    SkipSpace();
    if (pos_ >= text_.size()) return Fail("unexpected end");
    const char c = text_[pos_];
    if (c == '\'' || c == '"') return ParseString(out);
    if (c == '(' || c == '[') return ParseSequence(out, depth);
    if (c == '-' || (c >= '0' && c <= '9')) return ParseInt(out);
    if (EatWord("True")) {
      out->kind = PyValue::Kind::kBool;
      out->truth = true;
      return Status::Ok();
    }
    if (EatWord("False")) {
      out->kind = PyValue::Kind::kBool;
      return Status::Ok();
    }
    if (EatWord("None")) {
      out->kind = PyValue::Kind::kNone;
      return Status::Ok();
    }
    return Fail("unexpected character");
  }

  Status ParseString(PyValue* out) {
    const char quote = text_[pos_++];
    out->kind = PyValue::Kind::kString;
    while (pos_ < text_.size()) {
      char c = text_[pos_++];
      if (c == quote) return Status::Ok();
      if (c == '\\') {
        if (pos_ >= text_.size()) break;
        c = text_[pos_++];  // only quotes and backslashes are escaped in dtype strings
      }
      out->text.push_back(c);
    }
    return Fail("unterminated string");
  }

  Status ParseInt(PyValue* out) {
    out->kind = PyValue::Kind::kInt;
    out->negative = Eat('-');
    const size_t start = pos_;
    while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') {
      const auto digit = static_cast<uint64_t>(text_[pos_] - '0');
      if (out->number > (UINT64_MAX - digit) / 10) out->too_big = true;
      if (!out->too_big) out->number = out->number * 10 + digit;
      ++pos_;
    }
    if (pos_ == start) return Fail("expected a digit");
    if (!Eat('L')) Eat('l');  // Python 2's long literals, in files numpy wrote under Python 2
    return Status::Ok();
  }

  Status ParseSequence(PyValue* out, int depth) {
    const char close = text_[pos_++] == '(' ? ')' : ']';
    out->kind = close == ')' ? PyValue::Kind::kTuple : PyValue::Kind::kList;
    while (true) {
      SkipSpace();
      if (Eat(close)) return Status::Ok();
      PyValue item;
      GP_RETURN_IF_ERROR(ParseValue(&item, depth + 1));
      out->items.push_back(std::move(item));
      SkipSpace();
      if (Eat(close)) return Status::Ok();
      if (!Eat(',')) return Fail(std::string("expected ',' or '") + close + "'");
    }
  }

  const std::string& text_;
  std::string where_;
  size_t pos_ = 0;
};

// The shape as Python prints it: "(3,)", "(3, 4)", "()".
std::string ShapeText(const std::vector<uint64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

struct NpyHeader {
  size_t element_bytes = 0;  // 8: '<f8', 4: '<f4'
  size_t rows = 0;
  size_t cols = 0;
};

// Checks the parsed dict: exactly the keys np.save writes, a float dtype, C order, 2-D shape
// whose product fits `max_values`.
StatusOr<NpyHeader> CheckNpyHeader(const std::vector<std::pair<std::string, PyValue>>& entries,
                                   const std::string& where, size_t max_values) {
  const PyValue* descr = nullptr;
  const PyValue* fortran = nullptr;
  const PyValue* shape = nullptr;
  for (const auto& [key, value] : entries) {
    const PyValue** slot = key == "descr"           ? &descr
                           : key == "fortran_order" ? &fortran
                           : key == "shape"         ? &shape
                                                    : nullptr;
    if (!slot) return InvalidInput(where + "header has an unknown key '" + key + "'");
    if (*slot) return InvalidInput(where + "header has key '" + key + "' twice");
    *slot = &value;
  }
  if (!descr || !fortran || !shape) {
    return InvalidInput(where + "header lacks '" +
                        (!descr     ? "descr"
                         : !fortran ? "fortran_order"
                                    : "shape") +
                        "'");
  }
  NpyHeader h;
  if (descr->kind != PyValue::Kind::kString) {
    return InvalidInput(where + "dtype is not a plain type (a structured array?), expected " +
                        "float64 ('<f8')");
  }
  if (descr->text == "<f8") {
    h.element_bytes = 8;
  } else if (descr->text == "<f4") {
    h.element_bytes = 4;
  } else {
    return InvalidInput(where + "dtype '" + descr->text.substr(0, 64) +
                        "', expected float64 ('<f8')");
  }
  if (fortran->kind != PyValue::Kind::kBool) {
    return InvalidInput(where + "fortran_order is not True or False");
  }
  if (fortran->truth) {
    return InvalidInput(where + "fortran_order True (column-major), expected False");
  }
  if (shape->kind != PyValue::Kind::kTuple && shape->kind != PyValue::Kind::kList) {
    return InvalidInput(where + "shape is not a tuple");
  }
  std::vector<uint64_t> dims;
  for (const PyValue& d : shape->items) {
    if (d.kind != PyValue::Kind::kInt) return InvalidInput(where + "shape holds a non-integer");
    if (d.negative && d.number != 0) return InvalidInput(where + "shape has a negative size");
    if (d.too_big) return InvalidInput(where + "shape has a size over 64 bits");
    dims.push_back(d.number);
  }
  if (dims.size() != 2) {
    return InvalidInput(where + "shape " + ShapeText(dims) + ", expected 2-D");
  }
  uint64_t values = 0;
  if (__builtin_mul_overflow(dims[0], dims[1], &values)) {
    return InvalidInput(where + "shape " + ShapeText(dims) + " overflows 64 bits");
  }
  if (values > max_values) {
    return InvalidInput(where + "shape " + ShapeText(dims) + " holds " + std::to_string(values) +
                        " values, more than the " + std::to_string(max_values) + " allowed");
  }
  h.rows = static_cast<size_t>(dims[0]);
  h.cols = static_cast<size_t>(dims[1]);
  return h;
}

// --- zip ---

struct UnzCloser {
  void operator()(unzFile f) const { unzClose(f); }
};
using UnzHandle = std::unique_ptr<std::remove_pointer_t<unzFile>, UnzCloser>;

// Closes the current member on every path; Close() reports the CRC check once all is read.
class OpenMember {
 public:
  explicit OpenMember(unzFile zip) : zip_(zip) {}
  OpenMember(const OpenMember&) = delete;
  OpenMember& operator=(const OpenMember&) = delete;
  ~OpenMember() {
    if (zip_) unzCloseCurrentFile(zip_);
  }
  int Close() {
    const int rc = unzCloseCurrentFile(zip_);
    zip_ = nullptr;
    return rc;
  }

 private:
  unzFile zip_;
};

// Reads up to `n` bytes of the current member into `out`, in chunks; the count read, which is
// less than `n` only at the member's end, or a negative minizip / zlib error.
int64_t ReadMember(unzFile zip, uint8_t* out, size_t n) {
  size_t done = 0;
  while (done < n) {
    const auto want = static_cast<unsigned>(std::min(n - done, kChunkBytes));
    const int got = unzReadCurrentFile(zip, out + done, want);
    if (got < 0) return got;
    if (got == 0) break;
    done += static_cast<size_t>(got);
  }
  return static_cast<int64_t>(done);
}

// A minizip / zlib error code as words.
std::string ZipError(int64_t rc) {
  switch (rc) {
    case UNZ_CRCERROR:
      return "CRC mismatch (corrupt data)";
    case Z_DATA_ERROR:
      return "corrupt compressed data";
    case Z_MEM_ERROR:
      return "out of memory";
    case UNZ_ERRNO:
      return "read error";
    case UNZ_BADZIPFILE:
      return "corrupt zip structure";
    default:
      return "zip error " + std::to_string(rc);
  }
}

// A zip of no members (what np.savez() with no arrays writes): only the 22-byte end record.
// minizip refuses to open it, yet it is a well-formed .npz.
bool IsEmptyZip(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char record[23] = {};
  in.read(record, sizeof(record));
  return in.gcount() == 22 && std::memcmp(record, "PK\x05\x06", 4) == 0 && record[10] == 0 &&
         record[11] == 0;
}

}  // namespace

StatusOr<std::string> ReadGzipFile(const std::string& path, size_t max_bytes) {
  GP_RETURN_IF_ERROR(CheckRegularFile(path));
  std::ifstream in(path, std::ios::binary);
  if (!in) return InvalidInput(path + ": cannot open");
  std::vector<char> in_buf(kChunkBytes);
  std::vector<char> out_buf(kChunkBytes);
  Inflater inflater;
  if (!inflater.Init()) return Internal(path + ": zlib could not start");
  z_stream& zs = inflater.stream();

  std::string out;
  bool in_member = true;  // inside a gzip member: the input must not end here
  bool first = true;
  while (true) {
    if (zs.avail_in == 0) {
      in.read(in_buf.data(), static_cast<std::streamsize>(in_buf.size()));
      if (in.bad()) return InvalidInput(path + ": read error");
      zs.next_in = reinterpret_cast<Bytef*>(in_buf.data());
      zs.avail_in = static_cast<uInt>(in.gcount());
      if (first) {
        first = false;
        if (zs.avail_in < 2 || static_cast<uint8_t>(in_buf[0]) != 0x1f ||
            static_cast<uint8_t>(in_buf[1]) != 0x8b) {
          return InvalidInput(path + ": not a gzip file");
        }
      }
      if (zs.avail_in == 0) {
        if (in_member) return InvalidInput(path + ": truncated gzip file");
        return out;
      }
    }
    if (!in_member) {
      // Data after a complete member: gunzip reads it as the next member.
      if (inflateReset(&zs) != Z_OK) return Internal(path + ": zlib could not restart");
      in_member = true;
    }
    zs.next_out = reinterpret_cast<Bytef*>(out_buf.data());
    zs.avail_out = static_cast<uInt>(out_buf.size());
    const int rc = inflate(&zs, Z_NO_FLUSH);
    if (rc == Z_NEED_DICT || rc == Z_DATA_ERROR || rc == Z_STREAM_ERROR || rc == Z_MEM_ERROR) {
      return InvalidInput(path + ": corrupt gzip data" +
                          (zs.msg ? std::string(" (") + zs.msg + ")" : std::string()));
    }
    const size_t produced = out_buf.size() - zs.avail_out;
    if (produced > max_bytes - out.size()) {
      return InvalidInput(path + ": decompresses to more than " + std::to_string(max_bytes) +
                          " bytes");
    }
    out.append(out_buf.data(), produced);
    if (rc == Z_STREAM_END) in_member = false;
    // Z_BUF_ERROR with input left and a fresh output buffer cannot happen; with no input left
    // the loop reads more, or reports the truncation.
  }
}

StatusOr<Matrix> ReadNpzMatrix(const std::string& path, const std::string& name,
                               size_t max_values) {
  GP_RETURN_IF_ERROR(CheckRegularFile(path));
  UnzHandle zip(unzOpen64(path.c_str()));
  if (!zip) {
    if (IsEmptyZip(path)) return InvalidInput(path + ": no array '" + name + "' (holds: nothing)");
    return InvalidInput(path + ": not a zip file (.npz), or truncated");
  }
  unz_global_info64 global{};
  if (unzGetGlobalInfo64(zip.get(), &global) != UNZ_OK) {
    return InvalidInput(path + ": corrupt zip directory");
  }

  // Find "<name>.npy", keeping the other names for the error.
  const std::string member = name + ".npy";
  std::vector<std::string> held;
  size_t members = 0;
  bool found = false;
  unz_file_info64 info{};
  int rc = global.number_entry == 0 ? UNZ_END_OF_LIST_OF_FILE : unzGoToFirstFile(zip.get());
  while (rc == UNZ_OK) {
    if (++members > kMaxNpzMembers) {
      return InvalidInput(path + ": more than " + std::to_string(kMaxNpzMembers) + " members");
    }
    if (unzGetCurrentFileInfo64(zip.get(), &info, nullptr, 0, nullptr, 0, nullptr, 0) != UNZ_OK ||
        info.size_filename > 0xffff) {
      return InvalidInput(path + ": corrupt zip directory");
    }
    std::string entry(info.size_filename, '\0');
    if (unzGetCurrentFileInfo64(zip.get(), &info, entry.data(), static_cast<uLong>(entry.size()),
                                nullptr, 0, nullptr, 0) != UNZ_OK) {
      return InvalidInput(path + ": corrupt zip directory");
    }
    if (entry == member) {
      found = true;
      break;
    }
    if (held.size() < kListedMembers) {
      held.push_back(entry.size() > 4 && entry.ends_with(".npy") ? entry.substr(0, entry.size() - 4)
                                                                 : entry);
    }
    rc = unzGoToNextFile(zip.get());
  }
  if (!found) {
    if (rc != UNZ_END_OF_LIST_OF_FILE) return InvalidInput(path + ": corrupt zip directory");
    std::string list;
    for (const std::string& h : held) list += (list.empty() ? "" : ", ") + h;
    if (members > held.size()) {
      list += ", and " + std::to_string(members - held.size()) + " more";
    }
    return InvalidInput(path + ": no array '" + name +
                        "' (holds: " + (list.empty() ? std::string("nothing") : list) + ")");
  }

  const std::string where = path + ": " + member + ": ";
  if (info.flag & 1) return InvalidInput(where + "encrypted");
  if (info.compression_method != 0 && info.compression_method != Z_DEFLATED) {
    return InvalidInput(where + "compression method " + std::to_string(info.compression_method) +
                        ", expected stored or deflated");
  }
  if (unzOpenCurrentFile(zip.get()) != UNZ_OK) return InvalidInput(where + "cannot open member");
  OpenMember open(zip.get());

  // Magic "\x93NUMPY", version major and minor, header length (2 bytes in v1, 4 in v2 and v3).
  uint8_t prefix[12] = {};
  int64_t got = ReadMember(zip.get(), prefix, 10);
  if (got < 0) return InvalidInput(where + ZipError(got));
  if (got < 10 || std::memcmp(prefix, "\x93NUMPY", 6) != 0) {
    return InvalidInput(where + "not an .npy array (no \\x93NUMPY magic)");
  }
  const int major = prefix[6];
  size_t header_bytes = 0;
  size_t prefix_bytes = 10;
  if (major == 1) {
    header_bytes = prefix[8] | (size_t{prefix[9]} << 8);
  } else if (major == 2 || major == 3) {
    got = ReadMember(zip.get(), prefix + 10, 2);
    if (got < 0) return InvalidInput(where + ZipError(got));
    if (got < 2) return InvalidInput(where + "truncated .npy header");
    prefix_bytes = 12;
    header_bytes = prefix[8] | (size_t{prefix[9]} << 8) | (size_t{prefix[10]} << 16) |
                   (size_t{prefix[11]} << 24);
  } else {
    return InvalidInput(where + ".npy format version " + std::to_string(major) +
                        ", expected 1, 2 or 3");
  }
  if (header_bytes > kMaxNpyHeaderBytes) {
    return InvalidInput(where + ".npy header too long (" + std::to_string(header_bytes) +
                        " bytes, at most " + std::to_string(kMaxNpyHeaderBytes) + ")");
  }
  std::string header(header_bytes, '\0');
  got = ReadMember(zip.get(), reinterpret_cast<uint8_t*>(header.data()), header_bytes);
  if (got < 0) return InvalidInput(where + ZipError(got));
  if (static_cast<size_t>(got) < header_bytes) return InvalidInput(where + "truncated .npy header");

  std::vector<std::pair<std::string, PyValue>> entries;
  GP_RETURN_IF_ERROR(LiteralParser(header, where).ParseDict(&entries));
  GP_ASSIGN_OR_RETURN(const NpyHeader h, CheckNpyHeader(entries, where, max_values));

  // Sizes below are bounded: values <= max_values, which the caller can hold as doubles.
  const size_t values = h.rows * h.cols;
  const uint64_t data_bytes = uint64_t{values} * h.element_bytes;
  const uint64_t expected = prefix_bytes + header_bytes + data_bytes;
  if (info.uncompressed_size != expected) {
    return InvalidInput(where + "holds " + std::to_string(info.uncompressed_size) +
                        " bytes, its header's shape " + std::to_string(h.rows) + "x" +
                        std::to_string(h.cols) + " needs " + std::to_string(expected) +
                        (info.uncompressed_size < expected ? " (truncated)" : ""));
  }

  Matrix m;
  m.rows = h.rows;
  m.cols = h.cols;
  m.data.resize(values);
  if (h.element_bytes == 8) {
    got = ReadMember(zip.get(), reinterpret_cast<uint8_t*>(m.data.data()), data_bytes);
    if (got < 0) return InvalidInput(where + ZipError(got));
    if (static_cast<uint64_t>(got) < data_bytes) {
      return InvalidInput(where + "truncated data (" + std::to_string(got) + " of " +
                          std::to_string(data_bytes) + " bytes)");
    }
  } else {
    std::vector<float> chunk(kChunkBytes / sizeof(float));
    for (size_t done = 0; done < values;) {
      const size_t n = std::min(chunk.size(), values - done);
      got = ReadMember(zip.get(), reinterpret_cast<uint8_t*>(chunk.data()), n * sizeof(float));
      if (got < 0) return InvalidInput(where + ZipError(got));
      if (static_cast<size_t>(got) < n * sizeof(float)) {
        return InvalidInput(where + "truncated data (" +
                            std::to_string(done * sizeof(float) + static_cast<size_t>(got)) +
                            " of " + std::to_string(data_bytes) + " bytes)");
      }
      for (size_t i = 0; i < n; ++i) m.data[done + i] = chunk[i];
      done += n;
    }
  }
  // Every byte is read, so closing checks the member's CRC.
  rc = open.Close();
  if (rc != UNZ_OK) return InvalidInput(where + ZipError(rc));
  return m;
}

}  // namespace giftprep::replay

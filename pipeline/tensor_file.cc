#include "pipeline/tensor_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

namespace giftprep {

namespace fs = std::filesystem;

namespace {

// The Hugging Face reader's limit on the header, so that a corrupt length cannot make us map and
// parse gigabytes of tensor data as JSON.
constexpr uint64_t kMaxHeaderBytes = 100'000'000;
constexpr std::string_view kMetadataKey = "__metadata__";

struct DTypeInfo {
  DType dtype;
  std::string_view name;
  size_t size;
};

constexpr std::array<DTypeInfo, 13> kDTypes = {{
    {DType::kBool, "BOOL", 1},
    {DType::kU8, "U8", 1},
    {DType::kI8, "I8", 1},
    {DType::kU16, "U16", 2},
    {DType::kI16, "I16", 2},
    {DType::kU32, "U32", 4},
    {DType::kI32, "I32", 4},
    {DType::kU64, "U64", 8},
    {DType::kI64, "I64", 8},
    {DType::kF16, "F16", 2},
    {DType::kBF16, "BF16", 2},
    {DType::kF32, "F32", 4},
    {DType::kF64, "F64", 8},
}};

const DTypeInfo& Info(DType dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (info.dtype == dtype) return info;
  }
  return kDTypes[0];  // unreachable for a valid enum value
}

std::string Errno() { return std::strerror(errno); }

// product(shape) * element_size, false on overflow.
bool ShapeBytes(const std::vector<int64_t>& shape, size_t element_size, uint64_t* out) {
  uint64_t n = element_size;
  for (const int64_t d : shape) {
    if (d < 0) return false;
    if (__builtin_mul_overflow(n, static_cast<uint64_t>(d), &n)) return false;
  }
  *out = n;
  return true;
}

std::string Quote(std::string_view name) { return "'" + std::string(name) + "'"; }

Status WriteAll(int fd, const void* data, size_t size) {
  const char* p = static_cast<const char*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd, p, std::min<size_t>(size, size_t{1} << 30));
    if (n < 0) {
      if (errno == EINTR) continue;
      return IoError(Errno());
    }
    p += n;
    size -= static_cast<size_t>(n);
  }
  return Status::Ok();
}

// The header JSON, nlohmann-dumped strictly (a name that is not UTF-8 is an error, not mangled).
StatusOr<std::string> DumpHeader(const nlohmann::ordered_json& header, const fs::path& path) {
  try {
    return header.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::strict);
  } catch (const nlohmann::ordered_json::exception& e) {
    return InvalidInput(path.string() +
                        ": tensor name or metadata is not valid UTF-8: " + e.what());
  }
}

}  // namespace

size_t DTypeSize(DType dtype) { return Info(dtype).size; }

std::string_view DTypeName(DType dtype) { return Info(dtype).name; }

StatusOr<DType> ParseDType(std::string_view name) {
  for (const DTypeInfo& info : kDTypes) {
    if (info.name == name) return info.dtype;
  }
  return InvalidInput("unknown or unsupported dtype " + Quote(name));
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) out += ",";
    out += std::to_string(shape[i]);
  }
  return out + "]";
}

// ----- writer -----------------------------------------------------------------------------------

namespace {

// The validated layout of a file: the 8-byte length and padded header, and the tensors in data
// order with their offsets. `require_data`: the views must carry their bytes (the one-shot
// writer); the streaming writer fills them in later.
struct Layout {
  std::string prefix;
  std::vector<const TensorView*> order;
  std::vector<uint64_t> offsets;  // per `order` entry, into the data buffer
  uint64_t data_bytes = 0;
};

StatusOr<Layout> PlanLayout(const fs::path& path, const std::vector<TensorView>& tensors,
                            const std::map<std::string, std::string>& metadata, bool require_data) {
  const std::string where = path.string() + ": ";
  std::set<std::string_view> names;
  for (const TensorView& t : tensors) {
    const std::string tensor = where + "tensor " + Quote(t.name) + ": ";
    if (t.name.empty()) return InvalidInput(where + "tensor with an empty name");
    if (t.name == kMetadataKey) {
      return InvalidInput(tensor + "the name is reserved for the metadata map");
    }
    if (!names.insert(t.name).second) return InvalidInput(tensor + "duplicate tensor name");
    if (std::any_of(t.shape.begin(), t.shape.end(), [](int64_t d) { return d < 0; })) {
      return InvalidInput(tensor + "negative dim in shape " + ShapeString(t.shape));
    }
    uint64_t need = 0;
    if (!ShapeBytes(t.shape, DTypeSize(t.dtype), &need)) {
      return InvalidInput(tensor + "shape " + ShapeString(t.shape) + " overflows");
    }
    if (need != t.bytes) {
      return InvalidInput(tensor + std::to_string(t.bytes) + " bytes given, shape " +
                          ShapeString(t.shape) + " of " + std::string(DTypeName(t.dtype)) +
                          " needs " + std::to_string(need));
    }
    if (require_data && t.data == nullptr && t.bytes > 0) {
      return InvalidInput(tensor + "null data");
    }
  }

  // Descending element size keeps every tensor aligned to its element within the (8-aligned)
  // data buffer; ties by name make the layout independent of the input order.
  std::vector<const TensorView*> order;
  order.reserve(tensors.size());
  for (const TensorView& t : tensors) order.push_back(&t);
  std::sort(order.begin(), order.end(), [](const TensorView* a, const TensorView* b) {
    const size_t sa = DTypeSize(a->dtype);
    const size_t sb = DTypeSize(b->dtype);
    if (sa != sb) return sa > sb;
    return a->name < b->name;
  });

  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) {
    nlohmann::ordered_json meta = nlohmann::ordered_json::object();
    for (const auto& [k, v] : metadata) meta[k] = v;
    header[std::string(kMetadataKey)] = std::move(meta);
  }
  Layout layout;
  uint64_t offset = 0;
  for (const TensorView* t : order) {
    layout.offsets.push_back(offset);
    nlohmann::ordered_json entry = nlohmann::ordered_json::object();
    entry["dtype"] = DTypeName(t->dtype);
    entry["shape"] = t->shape;
    entry["data_offsets"] = {offset, offset + t->bytes};
    header[t->name] = std::move(entry);
    offset += t->bytes;
  }
  GP_ASSIGN_OR_RETURN(std::string text, DumpHeader(header, path));
  text.append((8 - text.size() % 8) % 8, ' ');

  const uint64_t n = text.size();
  for (int i = 0; i < 8; ++i) layout.prefix.push_back(static_cast<char>(n >> (8 * i)));
  layout.prefix += text;
  layout.order = std::move(order);
  layout.data_bytes = offset;
  return layout;
}

}  // namespace

Status WriteSafetensors(const fs::path& path, const std::vector<TensorView>& tensors,
                        const std::map<std::string, std::string>& metadata) {
  const std::string where = path.string() + ": ";
  GP_ASSIGN_OR_RETURN(Layout layout, PlanLayout(path, tensors, metadata, true));
  const std::vector<const TensorView*>& order = layout.order;
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return IoError(where + "cannot create: " + Errno());
  // A partial file is removed on failure, but never anything that is not a regular file.
  struct stat st {};
  const bool regular = ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode);
  auto remove_partial = [&] {
    if (regular) ::unlink(path.c_str());
  };
  auto fail = [&](const std::string& what, const Status& s) {
    ::close(fd);
    remove_partial();
    return IoError(where + what + ": " + s.message());
  };
  Status s = WriteAll(fd, layout.prefix.data(), layout.prefix.size());
  for (size_t i = 0; s.ok() && i < order.size(); ++i)
    s = WriteAll(fd, order[i]->data, order[i]->bytes);
  if (!s.ok()) return fail("write failed", s);
  if (::fsync(fd) != 0) return fail("fsync failed", IoError(Errno()));
  if (::close(fd) != 0) {
    const std::string err = Errno();
    remove_partial();
    return IoError(where + "close failed: " + err);
  }
  return Status::Ok();
}

// ----- reader -----------------------------------------------------------------------------------

namespace {

// A non-negative JSON integer that fits in int64 (shape dims) or uint64 (offsets).
bool AsUnsigned(const nlohmann::json& v, uint64_t max, uint64_t* out) {
  if (!v.is_number_unsigned()) {
    if (v.is_number_integer() && v.get<int64_t>() >= 0) {
      *out = static_cast<uint64_t>(v.get<int64_t>());
      return *out <= max;
    }
    return false;
  }
  *out = v.get<uint64_t>();
  return *out <= max;
}

}  // namespace

StatusOr<std::unique_ptr<SafetensorsStreamWriter>> SafetensorsStreamWriter::Create(
    const fs::path& path, const std::vector<TensorSpec>& tensors,
    const std::map<std::string, std::string>& metadata) {
  const std::string where = path.string() + ": ";
  std::vector<TensorView> views;
  for (const TensorSpec& t : tensors) {
    uint64_t bytes = 0;
    if (std::any_of(t.shape.begin(), t.shape.end(), [](int64_t d) { return d < 0; }) ||
        !ShapeBytes(t.shape, DTypeSize(t.dtype), &bytes)) {
      return InvalidInput(where + "tensor " + Quote(t.name) + ": bad shape " +
                          ShapeString(t.shape));
    }
    views.push_back({t.name, t.dtype, t.shape, nullptr, bytes});
  }
  GP_ASSIGN_OR_RETURN(Layout layout, PlanLayout(path, views, metadata, false));
  std::unique_ptr<SafetensorsStreamWriter> w(new SafetensorsStreamWriter());
  w->path_ = path;
  for (size_t i = 0; i < layout.order.size(); ++i) {
    w->ranges_[layout.order[i]->name] = {layout.prefix.size() + layout.offsets[i],
                                         layout.order[i]->bytes};
  }
  w->fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (w->fd_ < 0) return IoError(where + "cannot create: " + Errno());
  GP_RETURN_IF_ERROR(WriteAll(w->fd_, layout.prefix.data(), layout.prefix.size()));
  // Sized at Finish, not here: extending an empty file up front costs time on some filesystems,
  // and pwrite past the end leaves holes that read back as zeros anyway.
  w->size_ = layout.prefix.size() + layout.data_bytes;
  return w;
}

SafetensorsStreamWriter::~SafetensorsStreamWriter() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(path_.c_str());
  }
}

Status SafetensorsStreamWriter::Write(const std::string& name, uint64_t offset, const void* data,
                                      size_t bytes) {
  const std::string where = path_.string() + ": tensor " + Quote(name) + ": ";
  if (fd_ < 0) return InvalidInput(where + "the writer is finished");
  auto it = ranges_.find(name);
  if (it == ranges_.end()) return InvalidInput(where + "not declared");
  const auto [begin, size] = it->second;
  if (offset > size || bytes > size - offset) {
    return InvalidInput(where + "bytes [" + std::to_string(offset) + ", " +
                        std::to_string(offset + bytes) + ") past its size " + std::to_string(size));
  }
  const char* p = static_cast<const char*>(data);
  uint64_t at = begin + offset;
  while (bytes > 0) {
    const ssize_t n = ::pwrite(fd_, p, bytes, static_cast<off_t>(at));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return IoError(where + "write failed: " + Errno());
    p += n;
    at += static_cast<uint64_t>(n);
    bytes -= static_cast<size_t>(n);
  }
  return Status::Ok();
}

Status SafetensorsStreamWriter::Finish() {
  if (fd_ < 0) return InvalidInput(path_.string() + ": the writer is finished");
  const int fd = fd_;
  fd_ = -1;
  struct stat st {};
  if (::fstat(fd, &st) != 0 || (static_cast<uint64_t>(st.st_size) != size_ &&
                                ::ftruncate(fd, static_cast<off_t>(size_)) != 0)) {
    const std::string err = Errno();
    ::close(fd);
    ::unlink(path_.c_str());
    return IoError(path_.string() + ": cannot size the file: " + err);
  }
  if (::fsync(fd) != 0) {
    const std::string err = Errno();
    ::close(fd);
    ::unlink(path_.c_str());
    return IoError(path_.string() + ": fsync failed: " + err);
  }
  if (::close(fd) != 0) {
    const std::string err = Errno();
    ::unlink(path_.c_str());
    return IoError(path_.string() + ": close failed: " + err);
  }
  return Status::Ok();
}

SafetensorsFile::SafetensorsFile(SafetensorsFile&& other) noexcept
    : path_(std::move(other.path_)),
      metadata_(std::move(other.metadata_)),
      entries_(std::move(other.entries_)),
      map_(std::exchange(other.map_, nullptr)),
      map_size_(std::exchange(other.map_size_, 0)),
      data_offset_(std::exchange(other.data_offset_, 0)) {}

SafetensorsFile& SafetensorsFile::operator=(SafetensorsFile&& other) noexcept {
  if (this != &other) {
    Unmap();
    path_ = std::move(other.path_);
    metadata_ = std::move(other.metadata_);
    entries_ = std::move(other.entries_);
    map_ = std::exchange(other.map_, nullptr);
    map_size_ = std::exchange(other.map_size_, 0);
    data_offset_ = std::exchange(other.data_offset_, 0);
  }
  return *this;
}

SafetensorsFile::~SafetensorsFile() { Unmap(); }

void SafetensorsFile::Unmap() {
  if (map_ != nullptr) ::munmap(map_, map_size_);
  map_ = nullptr;
  map_size_ = 0;
}

StatusOr<SafetensorsFile> SafetensorsFile::Open(const fs::path& path) {
  const std::string where = path.string() + ": ";
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return NotFound(where + "no such file");
    return IoError(where + "cannot open: " + Errno());
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const std::string err = Errno();
    ::close(fd);
    return IoError(where + "cannot stat: " + err);
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    return InvalidInput(where + "not a regular file");
  }
  const auto file_size = static_cast<uint64_t>(st.st_size);
  if (file_size == 0) {
    ::close(fd);
    return InvalidInput(where + "empty file, not a safetensors file");
  }
  if (file_size < 8) {
    ::close(fd);
    return InvalidInput(where + "file is " + std::to_string(file_size) +
                        " bytes, shorter than the 8-byte safetensors header length");
  }
  SafetensorsFile file;
  file.path_ = path;
  void* map = ::mmap(nullptr, file_size, PROT_READ, MAP_PRIVATE, fd, 0);
  const std::string map_err = map == MAP_FAILED ? Errno() : "";
  ::close(fd);
  if (map == MAP_FAILED) return IoError(where + "mmap failed: " + map_err);
  file.map_ = map;
  file.map_size_ = file_size;
  const auto* bytes = static_cast<const unsigned char*>(map);

  uint64_t header_size = 0;
  for (int i = 0; i < 8; ++i) header_size |= static_cast<uint64_t>(bytes[i]) << (8 * i);
  if (header_size > kMaxHeaderBytes) {
    return InvalidInput(where + "header length " + std::to_string(header_size) +
                        " exceeds the 100 MB limit (corrupt or not a safetensors file)");
  }
  if (header_size > file_size - 8) {
    return InvalidInput(where + "header length " + std::to_string(header_size) +
                        " is larger than the " + std::to_string(file_size - 8) +
                        " bytes after the length (truncated or corrupt file)");
  }
  file.data_offset_ = 8 + header_size;
  const size_t buffer_size = file_size - file.data_offset_;

  // Top-level keys are tracked while parsing: nlohmann keeps only the last of duplicate keys,
  // which would hide a conflicting entry.
  std::set<std::string> keys;
  std::string duplicate;
  const nlohmann::json::parser_callback_t on_event =
      [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
        if (event == nlohmann::json::parse_event_t::key && depth == 1 &&
            !keys.insert(parsed.get<std::string>()).second && duplicate.empty()) {
          duplicate = parsed.get<std::string>();
        }
        return true;
      };
  const std::string_view text(reinterpret_cast<const char*>(bytes + 8), header_size);
  // nlohmann stops at a NUL byte as if the input ended there, so a header length that runs into
  // the tensor data could pass; raw NUL bytes are never valid JSON text.
  if (text.find('\0') != std::string_view::npos) {
    return InvalidInput(where + "header is not JSON: it contains a NUL byte at offset " +
                        std::to_string(8 + text.find('\0')) + " (corrupt header length?)");
  }
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(text.begin(), text.end(), on_event);
  } catch (const nlohmann::json::exception& e) {
    return InvalidInput(where + "header is not JSON: " + e.what());
  }
  if (!header.is_object()) {
    return InvalidInput(where + "header is not a JSON object");
  }
  if (!duplicate.empty()) {
    return InvalidInput(where + "header lists " + Quote(duplicate) + " twice");
  }

  for (const auto& [name, value] : header.items()) {
    if (name == kMetadataKey) {
      if (!value.is_object()) return InvalidInput(where + "__metadata__ is not a JSON object");
      for (const auto& [k, v] : value.items()) {
        if (!v.is_string()) {
          return InvalidInput(where + "__metadata__ value for " + Quote(k) + " is not a string");
        }
        file.metadata_[k] = v.get<std::string>();
      }
      continue;
    }
    const std::string tensor = where + "tensor " + Quote(name) + ": ";
    if (!value.is_object()) return InvalidInput(tensor + "header entry is not a JSON object");
    const auto dtype_it = value.find("dtype");
    const auto shape_it = value.find("shape");
    const auto offsets_it = value.find("data_offsets");
    if (dtype_it == value.end()) return InvalidInput(tensor + "missing 'dtype'");
    if (shape_it == value.end()) return InvalidInput(tensor + "missing 'shape'");
    if (offsets_it == value.end()) return InvalidInput(tensor + "missing 'data_offsets'");

    Entry entry;
    if (!dtype_it->is_string()) return InvalidInput(tensor + "'dtype' is not a string");
    StatusOr<DType> dtype = ParseDType(dtype_it->get<std::string>());
    if (!dtype.ok()) return InvalidInput(tensor + dtype.status().message());
    entry.dtype = *dtype;

    if (!shape_it->is_array()) return InvalidInput(tensor + "'shape' is not an array");
    for (const nlohmann::json& d : *shape_it) {
      uint64_t dim = 0;
      if (!AsUnsigned(d, std::numeric_limits<int64_t>::max(), &dim)) {
        return InvalidInput(tensor + "'shape' " + shape_it->dump() +
                            " has a dim that is not a non-negative integer");
      }
      entry.shape.push_back(static_cast<int64_t>(dim));
    }

    uint64_t begin = 0;
    uint64_t end = 0;
    if (!offsets_it->is_array() || offsets_it->size() != 2 ||
        !AsUnsigned((*offsets_it)[0], std::numeric_limits<uint64_t>::max(), &begin) ||
        !AsUnsigned((*offsets_it)[1], std::numeric_limits<uint64_t>::max(), &end) || begin > end) {
      return InvalidInput(tensor + "'data_offsets' " + offsets_it->dump() +
                          " is not [begin, end] with 0 <= begin <= end");
    }
    uint64_t need = 0;
    if (!ShapeBytes(entry.shape, DTypeSize(entry.dtype), &need)) {
      return InvalidInput(tensor + "shape " + ShapeString(entry.shape) + " overflows");
    }
    if (end - begin != need) {
      return InvalidInput(tensor + "data_offsets [" + std::to_string(begin) + "," +
                          std::to_string(end) + "] span " + std::to_string(end - begin) +
                          " bytes, shape " + ShapeString(entry.shape) + " of " +
                          std::string(DTypeName(entry.dtype)) + " needs " + std::to_string(need));
    }
    if (end > buffer_size) {
      return InvalidInput(tensor + "data_offsets [" + std::to_string(begin) + "," +
                          std::to_string(end) +
                          "] extend past the end of the file (data buffer is " +
                          std::to_string(buffer_size) + " bytes; truncated file?)");
    }
    entry.begin = static_cast<size_t>(begin);
    entry.end = static_cast<size_t>(end);
    file.entries_.emplace(name, std::move(entry));
  }

  // The entries must tile the data buffer: contiguous from 0, no holes, no overlap, and the
  // last one ends where the file does.
  std::vector<std::pair<const std::string*, const Entry*>> by_offset;
  by_offset.reserve(file.entries_.size());
  for (const auto& [name, entry] : file.entries_) by_offset.emplace_back(&name, &entry);
  std::sort(by_offset.begin(), by_offset.end(), [](const auto& a, const auto& b) {
    if (a.second->begin != b.second->begin) return a.second->begin < b.second->begin;
    return a.second->end < b.second->end;
  });
  size_t covered = 0;
  const std::string* previous = nullptr;
  for (const auto& [name, entry] : by_offset) {
    if (entry->begin > covered) {
      return InvalidInput(where + "hole in the data buffer: bytes [" + std::to_string(covered) +
                          "," + std::to_string(entry->begin) + ") before tensor " + Quote(*name) +
                          " belong to no tensor");
    }
    if (entry->begin < covered) {
      return InvalidInput(where + "tensor " + Quote(*name) + " overlaps tensor " +
                          Quote(previous != nullptr ? *previous : std::string()) + " at byte " +
                          std::to_string(entry->begin));
    }
    covered = entry->end;
    previous = name;
  }
  if (covered != buffer_size) {
    return InvalidInput(where + std::to_string(buffer_size - covered) +
                        " trailing bytes after the last tensor (the data buffer must end at the "
                        "end of the file)");
  }
  return file;
}

StatusOr<std::span<const std::byte>> SafetensorsFile::Bytes(
    const std::string& name, DType expected, const std::vector<int64_t>& expected_shape) const {
  const auto it = entries_.find(name);
  if (it == entries_.end()) {
    return NotFound(path_.string() + ": tensor " + Quote(name) + " not found");
  }
  const Entry& e = it->second;
  if (e.dtype != expected) {
    return InvalidInput(path_.string() + ": tensor " + Quote(name) + " has dtype " +
                        std::string(DTypeName(e.dtype)) + ", expected " +
                        std::string(DTypeName(expected)));
  }
  if (!expected_shape.empty()) {
    bool match = expected_shape.size() == e.shape.size();
    for (size_t i = 0; match && i < e.shape.size(); ++i) {
      match = expected_shape[i] == -1 || expected_shape[i] == e.shape[i];
    }
    if (!match) {
      return InvalidInput(path_.string() + ": tensor " + Quote(name) + " has shape " +
                          ShapeString(e.shape) + ", expected " + ShapeString(expected_shape));
    }
  }
  const auto* base = static_cast<const std::byte*>(map_) + data_offset_;
  return std::span<const std::byte>(base + e.begin, e.end - e.begin);
}

}  // namespace giftprep

// safetensors files: a u64 little-endian header length, a JSON header (`dtype`,
// `shape`, `data_offsets` relative to the data buffer, contiguous from 0, `__metadata__` a
// string->string map), then the tensors' row-major little-endian bytes. The writer is
// deterministic (tensors sorted by descending dtype size, then name; header space-padded to a
// multiple of 8); the reader mmaps the file and validates the header before handing out bytes.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "pipeline/status.h"

namespace giftprep {

static_assert(std::endian::native == std::endian::little,
              "safetensors data is little-endian; tensor_file assumes a little-endian host");

enum class DType { kBool, kU8, kI8, kU16, kI16, kU32, kI32, kU64, kI64, kF16, kBF16, kF32, kF64 };

// Bytes per element (BOOL is one byte).
size_t DTypeSize(DType dtype);
// The safetensors name: "BOOL", "U8", ..., "BF16", "F32", "F64".
std::string_view DTypeName(DType dtype);
// The inverse of DTypeName; InvalidInput for any other name (F8 types included: unsupported).
[[nodiscard]] StatusOr<DType> ParseDType(std::string_view name);

// The dtype a C++ element type is stored as (uint16_t is U16: F16/BF16 data goes through
// TensorView and SafetensorsFile::Bytes with an explicit dtype).
template <class T>
struct DTypeOf;
template <>
struct DTypeOf<uint8_t> {
  static constexpr DType kValue = DType::kU8;
};
template <>
struct DTypeOf<int8_t> {
  static constexpr DType kValue = DType::kI8;
};
template <>
struct DTypeOf<uint16_t> {
  static constexpr DType kValue = DType::kU16;
};
template <>
struct DTypeOf<int16_t> {
  static constexpr DType kValue = DType::kI16;
};
template <>
struct DTypeOf<uint32_t> {
  static constexpr DType kValue = DType::kU32;
};
template <>
struct DTypeOf<int32_t> {
  static constexpr DType kValue = DType::kI32;
};
template <>
struct DTypeOf<uint64_t> {
  static constexpr DType kValue = DType::kU64;
};
template <>
struct DTypeOf<int64_t> {
  static constexpr DType kValue = DType::kI64;
};
template <>
struct DTypeOf<float> {
  static constexpr DType kValue = DType::kF32;
};
template <>
struct DTypeOf<double> {
  static constexpr DType kValue = DType::kF64;
};

// "[2,3]"; "[]" for a scalar.
std::string ShapeString(const std::vector<int64_t>& shape);

// A tensor to write. `data` points at row-major little-endian bytes and must stay valid until
// WriteSafetensors returns; `bytes` must equal product(shape) * DTypeSize(dtype).
struct TensorView {
  std::string name;
  DType dtype;
  std::vector<int64_t> shape;  // empty = scalar (one element)
  const void* data = nullptr;
  size_t bytes = 0;
};

// A view of `v` (which must outlive the write) with the dtype deduced from T.
template <class T>
TensorView MakeTensorView(std::string name, const std::vector<T>& v, std::vector<int64_t> shape) {
  return TensorView{std::move(name), DTypeOf<T>::kValue, std::move(shape),
                    static_cast<const void*>(v.data()), v.size() * sizeof(T)};
}

// Writes a safetensors file at `path` (plain write + fsync of the file; the caller stages and
// renames). The same tensors and metadata give identical bytes whatever their input order.
// InvalidInput naming the tensor for: an empty, duplicate or "__metadata__" name, a name or
// metadata string that is not UTF-8, a negative dim, `bytes` not matching the shape, null
// `data` with bytes > 0. IoError naming the path when the filesystem refuses (the partial file is
// removed).
[[nodiscard]] Status WriteSafetensors(const std::filesystem::path& path,
                                      const std::vector<TensorView>& tensors,
                                      const std::map<std::string, std::string>& metadata = {});

// Writes a safetensors file whose tensors are filled piecewise (frame by frame), so a writer never
// holds a whole episode in memory. The header is written at Create from the declared shapes; the
// bytes of every tensor are zero until written. Same layout rules as WriteSafetensors.
struct TensorSpec {
  std::string name;
  DType dtype;
  std::vector<int64_t> shape;
};

class SafetensorsStreamWriter {
 public:
  [[nodiscard]] static StatusOr<std::unique_ptr<SafetensorsStreamWriter>> Create(
      const std::filesystem::path& path, const std::vector<TensorSpec>& tensors,
      const std::map<std::string, std::string>& metadata = {});
  ~SafetensorsStreamWriter();  // an unfinished file is removed
  SafetensorsStreamWriter(const SafetensorsStreamWriter&) = delete;
  SafetensorsStreamWriter& operator=(const SafetensorsStreamWriter&) = delete;

  // Writes `bytes` at byte `offset` inside tensor `name`. InvalidInput for an unknown tensor or a
  // range past its end; IoError when the filesystem refuses.
  [[nodiscard]] Status Write(const std::string& name, uint64_t offset, const void* data,
                             size_t bytes);
  // fsync and close. The file is complete only after Finish returns Ok.
  [[nodiscard]] Status Finish();

 private:
  SafetensorsStreamWriter() = default;
  std::filesystem::path path_;
  int fd_ = -1;
  uint64_t size_ = 0;                                            // of the complete file
  std::map<std::string, std::pair<uint64_t, uint64_t>> ranges_;  // file offset, size
};

// A safetensors file mapped read-only. Open validates the whole header, so every entry's bytes
// lie inside the mapping. The file must not be truncated in place while open (files are replaced
// by rename, which keeps the mapped inode alive).
class SafetensorsFile {
 public:
  struct Entry {
    DType dtype;
    std::vector<int64_t> shape;
    size_t begin = 0;  // offsets into the data buffer
    size_t end = 0;
  };

  // NotFound for a missing file, IoError when it cannot be read, InvalidInput naming the path
  // and the problem for anything that is not a valid safetensors file.
  [[nodiscard]] static StatusOr<SafetensorsFile> Open(const std::filesystem::path& path);

  SafetensorsFile(SafetensorsFile&& other) noexcept;
  SafetensorsFile& operator=(SafetensorsFile&& other) noexcept;
  SafetensorsFile(const SafetensorsFile&) = delete;
  SafetensorsFile& operator=(const SafetensorsFile&) = delete;
  ~SafetensorsFile();

  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::map<std::string, Entry>& entries() const { return entries_; }
  bool Has(const std::string& name) const { return entries_.contains(name); }
  const std::filesystem::path& path() const { return path_; }

  // The tensor's bytes (valid while this object lives). NotFound "<path>: tensor 'x' not found";
  // InvalidInput when the dtype is not `expected` or, with a non-empty `expected_shape`, the
  // shape differs (-1 in `expected_shape` matches any dim). An empty `expected_shape` accepts
  // any shape, so a scalar cannot be required this way: check entries() for that.
  [[nodiscard]] StatusOr<std::span<const std::byte>> Bytes(
      const std::string& name, DType expected,
      const std::vector<int64_t>& expected_shape = {}) const;

  // Copies the tensor out; the dtype is deduced from T (see DTypeOf).
  template <class T>
  [[nodiscard]] StatusOr<std::vector<T>> Read(
      const std::string& name, const std::vector<int64_t>& expected_shape = {}) const {
    GP_ASSIGN_OR_RETURN(std::span<const std::byte> bytes,
                        Bytes(name, DTypeOf<T>::kValue, expected_shape));
    std::vector<T> out(bytes.size() / sizeof(T));
    if (!bytes.empty()) std::memcpy(out.data(), bytes.data(), bytes.size());
    return out;
  }

 private:
  SafetensorsFile() = default;
  void Unmap();

  std::filesystem::path path_;
  std::map<std::string, std::string> metadata_;
  std::map<std::string, Entry> entries_;
  void* map_ = nullptr;  // the whole file, PROT_READ
  size_t map_size_ = 0;
  size_t data_offset_ = 0;  // 8 + header length
};

}  // namespace giftprep

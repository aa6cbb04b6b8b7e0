// Columnar tables written to and read from Parquet files through Apache Arrow's C++ library
// (from the pyarrow wheel). This header speaks std:: types only: Arrow's headers stay inside
// parquet_table.cc.
//
// A column holds one value per row: a scalar, or a fixed-shape tensor (shape [N] or [K, D], ...)
// stored row-major, flat. On disk a tensor row is a nested list, one level per dimension:
// fixed-size lists (Arrow's fixed_size_list<...>[N]) or plain lists, as the reader expects.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::lerobot_export {

enum class ElementType { kInt64, kFloat32, kFloat64, kBool, kString, kUInt8, kFloat16 };

// The name of an element type, as numpy and LeRobot spell it: "int64", "float32", "float64",
// "bool", "string", "uint8", "float16".
const char* ElementTypeName(ElementType type);

struct Column {
  std::string name;
  ElementType type = ElementType::kFloat32;
  std::vector<int64_t> shape;  // per row; empty for a scalar
  bool fixed_size_lists = true;
  // The values of every row, row-major: the one matching `type` is filled.
  std::vector<int64_t> int64_values;
  std::vector<float> float32_values;
  std::vector<double> float64_values;
  std::vector<uint8_t> bool_values;  // 0 or 1
  std::vector<std::string> string_values;
  std::vector<uint8_t> uint8_values;
  std::vector<uint16_t> float16_values;  // IEEE half-precision bits (pipeline/half.h)

  // The product of `shape`; -1 when it exceeds kMaxValuesPerRow.
  int64_t ValuesPerRow() const;
  int64_t ValueCount() const;  // of the vector matching `type`
  // Whether only the vector matching `type` holds values.
  bool OnlyOwnValues() const;
};

// Bounds that keep every count within Arrow's 32-bit list offsets and sizes.
inline constexpr int64_t kMaxValuesPerRow = (int64_t{1} << 31) - 1;
inline constexpr int64_t kMaxValuesPerColumn = (int64_t{1} << 31) - 1;

struct Table {
  std::vector<Column> columns;
  // The schema's key-value metadata (what pandas and Hugging Face datasets read their types
  // from: "pandas", "huggingface").
  std::vector<std::pair<std::string, std::string>> metadata;

  // Rows of the first column; every column must agree (Validate).
  int64_t RowCount() const;
  // Unique non-empty names, positive dimensions within the bounds above, values only in the
  // vector of the column's type and a whole number of rows of them, the same row count in every
  // column, valid UTF-8 in strings. Errors name the column.
  [[nodiscard]] Status Validate() const;
};

enum class Compression { kSnappy, kZstd, kNone };

struct ParquetWriteOptions {
  int64_t row_group_rows = 65536;
  Compression compression = Compression::kSnappy;  // what pandas and pyarrow write by default
  // false: no fsync of the file or its folder, for a batch made durable by one SyncFilesystem.
  bool durable = true;
};

// Encodes `table` in memory and commits it to `path` atomically (WriteFileAtomic: temp file,
// fsync, rename): a failure (a full disk, a bad table) leaves `path` as it was. Errors name the
// file, and the column where one is at fault.
[[nodiscard]] Status WriteParquet(const Table& table, const std::filesystem::path& path,
                                  const ParquetWriteOptions& options = {});

// Writes tables of one schema into one Parquet file, one after another (each its own row groups),
// as LeRobot writes a data file episode by episode. Not atomic: for files inside a folder that is
// committed as a whole (`durable` is not used; the folder's sync makes the file durable).
class ParquetStreamWriter {
 public:
  [[nodiscard]] static StatusOr<std::unique_ptr<ParquetStreamWriter>> Open(
      const std::filesystem::path& path, const ParquetWriteOptions& options = {});
  ~ParquetStreamWriter();
  ParquetStreamWriter(const ParquetStreamWriter&) = delete;
  ParquetStreamWriter& operator=(const ParquetStreamWriter&) = delete;

  // The first table fixes the schema (its metadata included); later ones must have it.
  [[nodiscard]] Status Append(const Table& table);
  // Bytes in the file so far (row groups are written as they are appended).
  int64_t BytesWritten() const;
  // Writes the footer. At least one table must have been appended.
  [[nodiscard]] Status Close();

 private:
  struct Impl;
  explicit ParquetStreamWriter(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Reads a whole Parquet file into a Table: int64 / int32 (widened) / uint8 / half / float /
// double / bool / string columns, scalar or nested lists of one fixed shape. A column of any other
// type, a ragged or empty list, a table that fails Validate, or a file whose size, or decoded size
// (estimated from its footer before anything is decoded), exceeds `max_bytes` is an error
// naming the file and column; so is running out of memory.
// With `columns`, only those are read (a missing one is NotFound naming it), so that a file
// with columns of other types can still be read in part.
[[nodiscard]] StatusOr<Table> ReadParquet(const std::filesystem::path& path,
                                          int64_t max_bytes = int64_t{4} << 30,
                                          const std::vector<std::string>& columns = {});

// Reads the Parquet file `from` whole, of whatever column types (nothing is decoded into a
// Table), appends `columns` (one value per row; a name already there is an error), and writes the
// result to `to` (not durable: for a folder synced as a whole). The schema's metadata is kept,
// but for Hugging Face's description of the old columns ("huggingface"). Errors name the file.
[[nodiscard]] Status AddColumnsToParquet(const std::filesystem::path& from,
                                         const std::filesystem::path& to,
                                         const std::vector<Column>& columns,
                                         int64_t max_bytes = int64_t{4} << 30);

}  // namespace giftprep::lerobot_export

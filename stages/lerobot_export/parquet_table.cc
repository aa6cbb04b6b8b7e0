#include "stages/lerobot_export/parquet_table.h"

#include <arrow/api.h>
#include <arrow/io/file.h>
#include <arrow/io/memory.h>
#include <arrow/util/utf8.h>
#include <parquet/arrow/reader.h>
#include <parquet/arrow/writer.h>
#include <parquet/exception.h>

#include <exception>
#include <memory>
#include <set>
#include <string_view>

#include "pipeline/fs.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;

// Arrow's status as ours, with the file (and column) it concerns. Both directions work in
// memory: an error decoding is the file's fault, one encoding a validated table is ours.
Status FromArrow(const arrow::Status& status, const std::string& context, StatusCode code) {
  if (status.ok()) return Status::Ok();
  return {code, context + ": " + status.ToString()};
}

// The flat values of `column` as one Arrow array.
arrow::Result<std::shared_ptr<arrow::Array>> FlatValues(const Column& column) {
  switch (column.type) {
    case ElementType::kInt64: {
      arrow::Int64Builder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.int64_values));
      return b.Finish();
    }
    case ElementType::kFloat32: {
      arrow::FloatBuilder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.float32_values));
      return b.Finish();
    }
    case ElementType::kFloat64: {
      arrow::DoubleBuilder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.float64_values));
      return b.Finish();
    }
    case ElementType::kBool: {
      arrow::BooleanBuilder b;
      ARROW_RETURN_NOT_OK(b.Reserve(static_cast<int64_t>(column.bool_values.size())));
      for (uint8_t v : column.bool_values) b.UnsafeAppend(v != 0);
      return b.Finish();
    }
    case ElementType::kString: {
      arrow::StringBuilder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.string_values));
      return b.Finish();
    }
    case ElementType::kUInt8: {
      arrow::UInt8Builder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.uint8_values));
      return b.Finish();
    }
    case ElementType::kFloat16: {
      arrow::HalfFloatBuilder b;
      ARROW_RETURN_NOT_OK(b.AppendValues(column.float16_values));
      return b.Finish();
    }
  }
  return arrow::Status::Invalid("unknown element type");
}

// The column as an Arrow array of one nested list per row, innermost dimension first.
arrow::Result<std::shared_ptr<arrow::Array>> ColumnArray(const Column& column) {
  ARROW_ASSIGN_OR_RAISE(std::shared_ptr<arrow::Array> array, FlatValues(column));
  for (auto d = column.shape.rbegin(); d != column.shape.rend(); ++d) {
    if (column.fixed_size_lists) {
      ARROW_ASSIGN_OR_RAISE(array, arrow::FixedSizeListArray::FromArrays(array, *d));
      continue;
    }
    const int64_t lists = array->length() / *d;
    arrow::Int32Builder offsets;
    ARROW_RETURN_NOT_OK(offsets.Reserve(lists + 1));
    for (int64_t i = 0; i <= lists; ++i) offsets.UnsafeAppend(static_cast<int32_t>(i * *d));
    ARROW_ASSIGN_OR_RAISE(std::shared_ptr<arrow::Array> offset_array, offsets.Finish());
    ARROW_ASSIGN_OR_RAISE(array, arrow::ListArray::FromArrays(*offset_array, *array));
  }
  return array;
}

// The table as Arrow's, its metadata on the schema. `failed_column` names the column being built
// when an error comes back.
arrow::Result<std::shared_ptr<arrow::Table>> ToArrow(const Table& table,
                                                     std::string* failed_column) {
  std::vector<std::shared_ptr<arrow::Field>> fields;
  std::vector<std::shared_ptr<arrow::Array>> arrays;
  for (const Column& column : table.columns) {
    *failed_column = column.name;
    ARROW_ASSIGN_OR_RAISE(std::shared_ptr<arrow::Array> array, ColumnArray(column));
    fields.push_back(arrow::field(column.name, array->type(), /*nullable=*/false));
    arrays.push_back(std::move(array));
  }
  failed_column->clear();
  auto metadata = std::make_shared<arrow::KeyValueMetadata>();
  for (const auto& [key, value] : table.metadata) metadata->Append(key, value);
  return arrow::Table::Make(arrow::schema(fields, metadata), arrays, table.RowCount());
}

std::shared_ptr<parquet::WriterProperties> WriterProperties(const ParquetWriteOptions& options) {
  parquet::WriterProperties::Builder properties;
  switch (options.compression) {
    case Compression::kSnappy:
      properties.compression(arrow::Compression::SNAPPY);
      break;
    case Compression::kZstd:
      properties.compression(arrow::Compression::ZSTD);
      break;
    case Compression::kNone:
      properties.compression(arrow::Compression::UNCOMPRESSED);
      break;
  }
  return properties.build();
}

// The Arrow schema goes into the file too (as pyarrow writes it), so that readers get back the
// exact types (float32, fixed-size lists) and the schema's metadata.
std::shared_ptr<parquet::ArrowWriterProperties> ArrowProperties() {
  return parquet::ArrowWriterProperties::Builder().store_schema()->build();
}

// An Arrow table as the bytes of a Parquet file.
arrow::Result<std::shared_ptr<arrow::Buffer>> EncodeArrow(const arrow::Table& table,
                                                          const ParquetWriteOptions& options) {
  ARROW_ASSIGN_OR_RAISE(auto sink, arrow::io::BufferOutputStream::Create());
  ARROW_RETURN_NOT_OK(parquet::arrow::WriteTable(table, arrow::default_memory_pool(), sink,
                                                 options.row_group_rows, WriterProperties(options),
                                                 ArrowProperties()));
  return sink->Finish();
}

arrow::Result<std::shared_ptr<arrow::Buffer>> Encode(const Table& table,
                                                     const ParquetWriteOptions& options,
                                                     std::string* failed_column) {
  ARROW_ASSIGN_OR_RAISE(std::shared_ptr<arrow::Table> arrow_table, ToArrow(table, failed_column));
  return EncodeArrow(*arrow_table, options);
}

// Commits encoded bytes to `path` atomically.
Status CommitBytes(const fs::path& path, const arrow::Buffer& bytes, bool durable) {
  return WriteFileAtomic(path,
                         std::string_view(reinterpret_cast<const char*>(bytes.data()),
                                          static_cast<size_t>(bytes.size())),
                         WriteOptions{.durable = durable});
}

// --- reading ---

// Unwraps the nested lists of one chunk into `shape`, checking that every list of a level has
// one length. Unless `first`, an earlier chunk set `shape` and this one must agree.
std::shared_ptr<arrow::Array> Unnest(std::shared_ptr<arrow::Array> array, bool first,
                                     std::vector<int64_t>& shape, bool& fixed, std::string& error) {
  constexpr int kMaxDepth = 8;
  std::vector<int64_t> found;
  for (int depth = 0;; ++depth) {
    const arrow::Type::type id = array->type_id();
    if (id != arrow::Type::FIXED_SIZE_LIST && id != arrow::Type::LIST &&
        id != arrow::Type::LARGE_LIST) {
      break;
    }
    if (depth == kMaxDepth) {
      error = "lists nested deeper than 8";
      return nullptr;
    }
    if (array->null_count() > 0) {
      error = "null lists";
      return nullptr;
    }
    const int64_t outer = array->length();
    if (id == arrow::Type::FIXED_SIZE_LIST) {
      const auto list = std::static_pointer_cast<arrow::FixedSizeListArray>(array);
      found.push_back(list->value_length());
      array = list->values()->Slice(outer > 0 ? list->value_offset(0) : 0,
                                    outer * list->value_length());
      continue;
    }
    fixed = false;
    // Offsets of either width, read once per level.
    int64_t offset = 0;
    int64_t length = -1;
    std::shared_ptr<arrow::Array> values;
    const auto check = [&](const auto& list) {
      for (int64_t i = 0; i < outer; ++i) {
        const int64_t n = list.value_length(i);
        if (length < 0) length = n;
        if (n != length) {
          error = "lists of different lengths (" + std::to_string(length) + " and " +
                  std::to_string(n) + ")";
          return;
        }
      }
      offset = outer > 0 ? list.value_offset(0) : 0;
      values = list.values();
    };
    if (id == arrow::Type::LIST) {
      check(static_cast<const arrow::ListArray&>(*array));
    } else {
      check(static_cast<const arrow::LargeListArray&>(*array));
    }
    if (!error.empty()) return nullptr;
    if (length == 0) {
      error = "empty lists";
      return nullptr;
    }
    if (length < 0) {
      error = "no rows to tell the length of its lists by";
      return nullptr;
    }
    found.push_back(length);
    array = values->Slice(offset, outer * length);
  }
  if (!first && found != shape) {
    error = "chunks of different shapes";
    return nullptr;
  }
  shape = found;
  return array;
}

template <typename ArrayType, typename Out>
void AppendValues(const arrow::Array& array, std::vector<Out>& out) {
  const auto& typed = static_cast<const ArrayType&>(array);
  out.reserve(out.size() + static_cast<size_t>(typed.length()));
  for (int64_t i = 0; i < typed.length(); ++i) out.push_back(static_cast<Out>(typed.Value(i)));
}

template <typename ArrayType>
void AppendStrings(const arrow::Array& array, std::vector<std::string>& out) {
  const auto& typed = static_cast<const ArrayType&>(array);
  for (int64_t i = 0; i < typed.length(); ++i) out.emplace_back(typed.GetView(i));
}

// Appends one chunk's values to `column`; returns why not, or "".
std::string AppendChunk(const std::shared_ptr<arrow::Array>& chunk, bool first_chunk,
                        Column& column) {
  std::string error;
  bool fixed = column.fixed_size_lists;
  std::shared_ptr<arrow::Array> values = Unnest(chunk, first_chunk, column.shape, fixed, error);
  if (!values) return error;
  column.fixed_size_lists = fixed;
  if (values->null_count() > 0) return "null values";
  // Whether the chunk's element type may join the column's.
  const auto take = [&](ElementType type) {
    if (!first_chunk && type != column.type) return false;
    column.type = type;
    return true;
  };
  const char* mixed = "chunks of different types";
  switch (values->type_id()) {
    case arrow::Type::INT64:
      if (!take(ElementType::kInt64)) return mixed;
      AppendValues<arrow::Int64Array>(*values, column.int64_values);
      return "";
    case arrow::Type::INT32:
      if (!take(ElementType::kInt64)) return mixed;
      AppendValues<arrow::Int32Array>(*values, column.int64_values);
      return "";
    case arrow::Type::UINT8:
      if (!take(ElementType::kUInt8)) return mixed;
      AppendValues<arrow::UInt8Array>(*values, column.uint8_values);
      return "";
    case arrow::Type::HALF_FLOAT:
      if (!take(ElementType::kFloat16)) return mixed;
      AppendValues<arrow::HalfFloatArray>(*values, column.float16_values);
      return "";
    case arrow::Type::FLOAT:
      if (!take(ElementType::kFloat32)) return mixed;
      AppendValues<arrow::FloatArray>(*values, column.float32_values);
      return "";
    case arrow::Type::DOUBLE:
      if (!take(ElementType::kFloat64)) return mixed;
      AppendValues<arrow::DoubleArray>(*values, column.float64_values);
      return "";
    case arrow::Type::BOOL:
      if (!take(ElementType::kBool)) return mixed;
      AppendValues<arrow::BooleanArray>(*values, column.bool_values);
      return "";
    case arrow::Type::STRING:
      if (!take(ElementType::kString)) return mixed;
      AppendStrings<arrow::StringArray>(*values, column.string_values);
      return "";
    case arrow::Type::LARGE_STRING:
      if (!take(ElementType::kString)) return mixed;
      AppendStrings<arrow::LargeStringArray>(*values, column.string_values);
      return "";
    default:
      return "unsupported type " + values->type()->ToString();
  }
}

// What decoding the file would take, from its footer: 8 bytes per value at least, or the
// column chunk's uncompressed size if larger (strings).
int64_t DecodedBytesEstimate(const parquet::FileMetaData& metadata) {
  int64_t total = 0;
  for (int g = 0; g < metadata.num_row_groups(); ++g) {
    const auto group = metadata.RowGroup(g);
    for (int c = 0; c < group->num_columns(); ++c) {
      const auto chunk = group->ColumnChunk(c);
      const int64_t values = std::max<int64_t>(chunk->num_values(), 0);
      const int64_t bytes = std::max<int64_t>(chunk->total_uncompressed_size(), 0);
      total += std::max(values > INT64_MAX / 16 ? INT64_MAX / 16 : 8 * values, bytes);
      if (total > INT64_MAX / 4) return INT64_MAX / 4;
    }
  }
  return total;
}

// The file's Arrow table (only `columns`, when given), within the decoded-size budget.
StatusOr<std::shared_ptr<arrow::Table>> DecodeArrow(const std::shared_ptr<arrow::Buffer>& bytes,
                                                    const std::string& where, int64_t max_bytes,
                                                    const std::vector<std::string>& columns) {
  constexpr StatusCode kBad = StatusCode::kInvalidInput;
  auto input = std::make_shared<arrow::io::BufferReader>(bytes);
  auto opened = parquet::arrow::OpenFile(input, arrow::default_memory_pool());
  if (!opened.ok()) return FromArrow(opened.status(), where, kBad);
  const int64_t decoded = DecodedBytesEstimate(*(*opened)->parquet_reader()->metadata());
  if (decoded > max_bytes) {
    return InvalidInput(where + ": would take about " + std::to_string(decoded) +
                        " bytes decoded, more than the " + std::to_string(max_bytes) + " allowed");
  }
  if (columns.empty()) {
    auto whole = (*opened)->ReadTable();
    if (!whole.ok()) return FromArrow(whole.status(), where, kBad);
    return *whole;
  }
  // By name from the whole table: Parquet's column indices count leaves, so a struct column
  // (LeRobot's images) before a wanted one would shift them.
  auto whole = (*opened)->ReadTable();
  if (!whole.ok()) return FromArrow(whole.status(), where, kBad);
  std::vector<int> indices;
  for (const std::string& name : columns) {
    const int i = (*whole)->schema()->GetFieldIndex(name);
    if (i < 0) return NotFound(where + ": no column '" + name + "'");
    indices.push_back(i);
  }
  auto some = (*whole)->SelectColumns(indices);
  if (!some.ok()) return FromArrow(some.status(), where, kBad);
  return *some;
}

StatusOr<Table> Decode(const std::shared_ptr<arrow::Buffer>& bytes, const std::string& where,
                       int64_t max_bytes, const std::vector<std::string>& columns) {
  constexpr StatusCode kBad = StatusCode::kInvalidInput;
  GP_ASSIGN_OR_RETURN(std::shared_ptr<arrow::Table> table,
                      DecodeArrow(bytes, where, max_bytes, columns));
  Table out;
  if (const auto& metadata = table->schema()->metadata()) {
    for (int64_t i = 0; i < metadata->size(); ++i) {
      out.metadata.emplace_back(metadata->key(i), metadata->value(i));
    }
  }
  for (int c = 0; c < table->num_columns(); ++c) {
    Column column{.name = table->field(c)->name()};
    const std::string what = where + ": column '" + column.name + "'";
    std::vector<std::shared_ptr<arrow::Array>> chunks;
    for (const auto& chunk : table->column(c)->chunks()) {
      if (chunk->length() > 0) chunks.push_back(chunk);
    }
    if (chunks.empty()) {  // no rows: one empty array of the field's type
      auto empty = arrow::MakeEmptyArray(table->field(c)->type());
      if (!empty.ok()) return FromArrow(empty.status(), what, kBad);
      chunks.push_back(*empty);
    }
    for (size_t i = 0; i < chunks.size(); ++i) {
      const std::string error = AppendChunk(chunks[i], i == 0, column);
      if (!error.empty()) return InvalidInput(what + ": " + error);
    }
    out.columns.push_back(std::move(column));
  }
  if (Status valid = out.Validate(); !valid.ok()) return valid.WithContext(where);
  return out;
}

}  // namespace

const char* ElementTypeName(ElementType type) {
  switch (type) {
    case ElementType::kInt64:
      return "int64";
    case ElementType::kFloat32:
      return "float32";
    case ElementType::kFloat64:
      return "float64";
    case ElementType::kBool:
      return "bool";
    case ElementType::kString:
      return "string";
    case ElementType::kUInt8:
      return "uint8";
    case ElementType::kFloat16:
      return "float16";
  }
  return "?";
}

int64_t Column::ValuesPerRow() const {
  int64_t product = 1;
  for (int64_t d : shape) {
    if (d <= 0 || __builtin_mul_overflow(product, d, &product) || product > kMaxValuesPerRow) {
      return -1;
    }
  }
  return product;
}

int64_t Column::ValueCount() const {
  switch (type) {
    case ElementType::kInt64:
      return static_cast<int64_t>(int64_values.size());
    case ElementType::kFloat32:
      return static_cast<int64_t>(float32_values.size());
    case ElementType::kFloat64:
      return static_cast<int64_t>(float64_values.size());
    case ElementType::kBool:
      return static_cast<int64_t>(bool_values.size());
    case ElementType::kString:
      return static_cast<int64_t>(string_values.size());
    case ElementType::kUInt8:
      return static_cast<int64_t>(uint8_values.size());
    case ElementType::kFloat16:
      return static_cast<int64_t>(float16_values.size());
  }
  return 0;
}

bool Column::OnlyOwnValues() const {
  const size_t total = int64_values.size() + float32_values.size() + float64_values.size() +
                       bool_values.size() + string_values.size() + uint8_values.size() +
                       float16_values.size();
  return total == static_cast<size_t>(ValueCount());
}

int64_t Table::RowCount() const {
  if (columns.empty()) return 0;
  const int64_t per_row = columns.front().ValuesPerRow();
  return per_row > 0 ? columns.front().ValueCount() / per_row : 0;
}

Status Table::Validate() const {
  // Arrow's validator reads a table that this builds once.
  static const bool utf8_ready = [] {
    arrow::util::InitializeUTF8();
    return true;
  }();
  (void)utf8_ready;
  std::set<std::string> names;
  for (const Column& c : columns) {
    const std::string what = "column '" + c.name + "'";
    if (c.name.empty()) return InvalidInput("a column has no name");
    if (!arrow::util::ValidateUTF8(c.name)) return InvalidInput("a column's name is not UTF-8");
    if (!names.insert(c.name).second) return InvalidInput(what + " appears twice");
    for (int64_t d : c.shape) {
      if (d <= 0 || d > kMaxValuesPerRow) {
        return InvalidInput(what + ": dimension " + std::to_string(d) + " is not in [1, 2^31 - 1]");
      }
    }
    if (c.ValuesPerRow() < 0) {
      return InvalidInput(what + ": more than 2^31 - 1 values per row");
    }
    if (!c.OnlyOwnValues()) {
      return InvalidInput(what + ": values given for a type other than its own (" +
                          ElementTypeName(c.type) + ")");
    }
    if (c.ValueCount() > kMaxValuesPerColumn) {
      return InvalidInput(what + ": more than 2^31 - 1 values");
    }
    if (c.ValueCount() % c.ValuesPerRow() != 0) {
      return InvalidInput(what + ": " + std::to_string(c.ValueCount()) +
                          " values are no whole number of rows of " +
                          std::to_string(c.ValuesPerRow()));
    }
    for (size_t i = 0; i < c.string_values.size(); ++i) {
      if (!arrow::util::ValidateUTF8(c.string_values[i])) {
        return InvalidInput(what + ": value " + std::to_string(i) + " is not UTF-8");
      }
    }
  }
  const int64_t rows = RowCount();
  for (const Column& c : columns) {
    if (c.ValueCount() / c.ValuesPerRow() != rows) {
      return InvalidInput("column '" + c.name + "' has " +
                          std::to_string(c.ValueCount() / c.ValuesPerRow()) + " rows, column '" +
                          columns.front().name + "' " + std::to_string(rows));
    }
  }
  return Status::Ok();
}

Status WriteParquet(const Table& table, const fs::path& path, const ParquetWriteOptions& options) {
  const std::string where = path.string();
  if (Status valid = table.Validate(); !valid.ok()) return valid.WithContext(where);
  std::string failed_column;
  arrow::Result<std::shared_ptr<arrow::Buffer>> bytes;
  try {
    bytes = Encode(table, options, &failed_column);
  } catch (const std::exception& e) {  // parquet::ParquetException, std::bad_alloc
    return Internal(where + ": encoding failed: " + e.what());
  }
  if (!bytes.ok()) {
    return FromArrow(bytes.status(),
                     failed_column.empty() ? where : where + ": column '" + failed_column + "'",
                     StatusCode::kInternal);
  }
  return CommitBytes(path, **bytes, options.durable);
}

// The file's bytes, within `max_bytes`.
StatusOr<std::shared_ptr<arrow::Buffer>> ReadBounded(const fs::path& path, int64_t max_bytes) {
  const std::string where = path.string();
  std::error_code ec;
  const bool exists = fs::exists(path, ec);
  if (!exists && !ec) return NotFound(where + ": no such file");
  const auto size = fs::file_size(path, ec);
  if (ec) return IoError(where + ": " + ec.message());
  if (static_cast<int64_t>(size) > max_bytes) {
    return InvalidInput(where + ": " + std::to_string(size) + " bytes, more than the " +
                        std::to_string(max_bytes) + " allowed");
  }
  GP_ASSIGN_OR_RETURN(std::string bytes, ReadFile(path));
  if (static_cast<int64_t>(bytes.size()) > max_bytes) {
    return InvalidInput(where + ": grew past the " + std::to_string(max_bytes) +
                        " bytes allowed while it was read");
  }
  return arrow::Buffer::FromString(std::move(bytes));
}

Status AddColumnsToParquet(const fs::path& from, const fs::path& to,
                           const std::vector<Column>& columns, int64_t max_bytes) {
  const std::string where = from.string();
  Table added{.columns = columns};
  if (Status valid = added.Validate(); !valid.ok()) return valid.WithContext(where);
  try {
    GP_ASSIGN_OR_RETURN(auto bytes, ReadBounded(from, max_bytes));
    GP_ASSIGN_OR_RETURN(std::shared_ptr<arrow::Table> table,
                        DecodeArrow(bytes, where, max_bytes, {}));
    if (!columns.empty() && table->num_rows() != added.RowCount()) {
      return InvalidInput(where + ": " + std::to_string(table->num_rows()) + " rows, but " +
                          std::to_string(added.RowCount()) + " rows of new columns");
    }
    std::string failed_column;
    auto arrow_added = ToArrow(added, &failed_column);
    if (!arrow_added.ok()) {
      return FromArrow(arrow_added.status(), where + ": column '" + failed_column + "'",
                       StatusCode::kInternal);
    }
    for (int c = 0; c < (*arrow_added)->num_columns(); ++c) {
      const auto& field = (*arrow_added)->schema()->field(c);
      if (table->schema()->GetFieldIndex(field->name()) >= 0) {
        return InvalidInput(where + ": already has a column '" + field->name() + "'");
      }
      auto grown = table->AddColumn(table->num_columns(), field, (*arrow_added)->column(c));
      if (!grown.ok()) return FromArrow(grown.status(), where, StatusCode::kInternal);
      table = *grown;
    }
    // Hugging Face's schema description names the old columns only: it goes, as in the files
    // this library writes (LeRobot reads the features from meta/info.json).
    if (auto metadata = table->schema()->metadata()) {
      auto kept = metadata->Copy();
      if (kept->Contains("huggingface")) (void)kept->Delete("huggingface");
      table = table->ReplaceSchemaMetadata(kept);
    }
    auto encoded = EncodeArrow(*table, ParquetWriteOptions{});
    if (!encoded.ok()) return FromArrow(encoded.status(), to.string(), StatusCode::kInternal);
    return CommitBytes(to, **encoded, /*durable=*/false);
  } catch (const parquet::ParquetException& e) {
    return InvalidInput(where + ": not a readable Parquet file (" + e.what() + ")");
  } catch (const std::bad_alloc&) {
    return IoError(where + ": out of memory");
  }
}

StatusOr<Table> ReadParquet(const fs::path& path, int64_t max_bytes,
                            const std::vector<std::string>& columns) {
  const std::string where = path.string();
  try {
    GP_ASSIGN_OR_RETURN(auto bytes, ReadBounded(path, max_bytes));
    return Decode(bytes, where, max_bytes, columns);
  } catch (const parquet::ParquetException& e) {
    return InvalidInput(where + ": not a readable Parquet file (" + e.what() + ")");
  } catch (const std::bad_alloc&) {
    return IoError(where + ": out of memory while reading");
  }
}

struct ParquetStreamWriter::Impl {
  std::string where;
  ParquetWriteOptions options;
  std::shared_ptr<arrow::io::FileOutputStream> file;
  std::unique_ptr<parquet::arrow::FileWriter> writer;
  std::shared_ptr<arrow::Schema> schema;
};

ParquetStreamWriter::ParquetStreamWriter(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ParquetStreamWriter::~ParquetStreamWriter() {
  if (impl_->writer) (void)impl_->writer->Close();
}

StatusOr<std::unique_ptr<ParquetStreamWriter>> ParquetStreamWriter::Open(
    const fs::path& path, const ParquetWriteOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->where = path.string();
  impl->options = options;
  auto file = arrow::io::FileOutputStream::Open(impl->where);
  if (!file.ok()) return FromArrow(file.status(), impl->where, StatusCode::kIoError);
  impl->file = *file;
  return std::unique_ptr<ParquetStreamWriter>(new ParquetStreamWriter(std::move(impl)));
}

Status ParquetStreamWriter::Append(const Table& table) {
  Impl& m = *impl_;
  if (Status valid = table.Validate(); !valid.ok()) return valid.WithContext(m.where);
  std::string failed_column;
  try {
    auto arrow_table = ToArrow(table, &failed_column);
    if (!arrow_table.ok()) {
      return FromArrow(arrow_table.status(), m.where + ": column '" + failed_column + "'",
                       StatusCode::kInternal);
    }
    if (!m.writer) {
      m.schema = (*arrow_table)->schema();
      auto opened =
          parquet::arrow::FileWriter::Open(*m.schema, arrow::default_memory_pool(), m.file,
                                           WriterProperties(m.options), ArrowProperties());
      if (!opened.ok()) return FromArrow(opened.status(), m.where, StatusCode::kIoError);
      m.writer = std::move(*opened);
    } else if (!(*arrow_table)->schema()->Equals(*m.schema, /*check_metadata=*/false)) {
      return InvalidInput(m.where + ": a table of another schema than the file's");
    }
    return FromArrow(m.writer->WriteTable(**arrow_table, m.options.row_group_rows), m.where,
                     StatusCode::kIoError);
  } catch (const std::exception& e) {  // parquet::ParquetException, std::bad_alloc
    return IoError(m.where + ": writing failed: " + e.what());
  }
}

int64_t ParquetStreamWriter::BytesWritten() const {
  auto position = impl_->file->Tell();
  return position.ok() ? *position : 0;
}

Status ParquetStreamWriter::Close() {
  Impl& m = *impl_;
  if (!m.writer) return InvalidInput(m.where + ": no table was written");
  try {
    Status s = FromArrow(m.writer->Close(), m.where, StatusCode::kIoError);
    m.writer.reset();
    if (!s.ok()) return s;
    return FromArrow(m.file->Close(), m.where, StatusCode::kIoError);
  } catch (const std::exception& e) {
    return IoError(m.where + ": closing failed: " + e.what());
  }
}

}  // namespace giftprep::lerobot_export

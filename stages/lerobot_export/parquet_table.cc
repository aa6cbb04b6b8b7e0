#include "stages/lerobot_export/parquet_table.h"

#include <arrow/api.h>
#include <arrow/io/file.h>
#include <arrow/io/memory.h>
#include <parquet/arrow/reader.h>
#include <parquet/arrow/writer.h>
#include <parquet/exception.h>

#include <memory>
#include <numeric>
#include <set>
#include <string_view>

#include "pipeline/fs.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;

// Arrow's status as ours, with the file (and column) it concerns.
Status FromArrow(const arrow::Status& status, const std::string& context) {
  if (status.ok()) return Status::Ok();
  if (status.IsIOError()) return IoError(context + ": " + status.ToString());
  return InvalidInput(context + ": " + status.ToString());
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

arrow::Result<std::shared_ptr<arrow::Buffer>> Encode(const Table& table,
                                                     const ParquetWriteOptions& options,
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
  const auto arrow_table =
      arrow::Table::Make(arrow::schema(fields, metadata), arrays, table.RowCount());
  ARROW_ASSIGN_OR_RAISE(auto sink, arrow::io::BufferOutputStream::Create());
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
  // The Arrow schema goes into the file too (as pyarrow writes it), so that readers get back the
  // exact types (float32, fixed-size lists) and the schema's metadata.
  const auto arrow_properties = parquet::ArrowWriterProperties::Builder().store_schema()->build();
  ARROW_RETURN_NOT_OK(parquet::arrow::WriteTable(*arrow_table, arrow::default_memory_pool(), sink,
                                                 options.row_group_rows, properties.build(),
                                                 arrow_properties));
  return sink->Finish();
}

// --- reading ---

struct Reading {
  Column column;
  std::string error;  // non-empty: why the column cannot be read
};

// Unwraps nested lists into `shape`, checking that every list of a level has one length.
std::shared_ptr<arrow::Array> Unnest(std::shared_ptr<arrow::Array> array,
                                     std::vector<int64_t>& shape, bool& fixed, std::string& error) {
  fixed = true;
  constexpr int kMaxDepth = 8;
  for (int depth = 0;; ++depth) {
    const arrow::Type::type id = array->type_id();
    if (id != arrow::Type::FIXED_SIZE_LIST && id != arrow::Type::LIST &&
        id != arrow::Type::LARGE_LIST) {
      return array;
    }
    if (depth == kMaxDepth) {
      error = "lists nested deeper than 8";
      return nullptr;
    }
    const int64_t outer = array->length();
    if (array->null_count() > 0) {
      error = "null lists";
      return nullptr;
    }
    if (id == arrow::Type::FIXED_SIZE_LIST) {
      auto list = std::static_pointer_cast<arrow::FixedSizeListArray>(array);
      shape.push_back(list->value_length());
      array = list->values()->Slice(list->value_offset(0), outer * list->value_length());
      continue;
    }
    fixed = false;
    const auto length_of = [&](int64_t i) -> int64_t {
      if (id == arrow::Type::LIST)
        return std::static_pointer_cast<arrow::ListArray>(array)->value_length(i);
      return std::static_pointer_cast<arrow::LargeListArray>(array)->value_length(i);
    };
    const int64_t length = outer > 0 ? length_of(0) : 0;
    for (int64_t i = 1; i < outer; ++i) {
      if (length_of(i) != length) {
        error = "lists of different lengths (" + std::to_string(length) + " and " +
                std::to_string(length_of(i)) + ")";
        return nullptr;
      }
    }
    shape.push_back(length);
    if (id == arrow::Type::LIST) {
      auto list = std::static_pointer_cast<arrow::ListArray>(array);
      array = outer > 0 ? list->values()->Slice(list->value_offset(0), outer * length)
                        : list->values()->Slice(0, 0);
    } else {
      auto list = std::static_pointer_cast<arrow::LargeListArray>(array);
      array = outer > 0 ? list->values()->Slice(list->value_offset(0), outer * length)
                        : list->values()->Slice(0, 0);
    }
  }
}

template <typename ArrayType, typename Out>
void AppendValues(const arrow::Array& array, std::vector<Out>& out) {
  const auto& typed = static_cast<const ArrayType&>(array);
  for (int64_t i = 0; i < typed.length(); ++i) out.push_back(static_cast<Out>(typed.Value(i)));
}

Reading ReadColumn(const std::string& name, const std::shared_ptr<arrow::Array>& whole) {
  Reading r;
  r.column.name = name;
  bool fixed = true;
  std::shared_ptr<arrow::Array> values = Unnest(whole, r.column.shape, fixed, r.error);
  if (!values) return r;
  r.column.fixed_size_lists = fixed;
  if (values->null_count() > 0) {
    r.error = "null values";
    return r;
  }
  switch (values->type_id()) {
    case arrow::Type::INT64:
      r.column.type = ElementType::kInt64;
      AppendValues<arrow::Int64Array>(*values, r.column.int64_values);
      break;
    case arrow::Type::INT32:
      r.column.type = ElementType::kInt64;
      AppendValues<arrow::Int32Array>(*values, r.column.int64_values);
      break;
    case arrow::Type::FLOAT:
      r.column.type = ElementType::kFloat32;
      AppendValues<arrow::FloatArray>(*values, r.column.float32_values);
      break;
    case arrow::Type::DOUBLE:
      r.column.type = ElementType::kFloat32;
      AppendValues<arrow::DoubleArray>(*values, r.column.float32_values);
      break;
    case arrow::Type::BOOL:
      r.column.type = ElementType::kBool;
      AppendValues<arrow::BooleanArray>(*values, r.column.bool_values);
      break;
    case arrow::Type::STRING: {
      r.column.type = ElementType::kString;
      const auto& s = static_cast<const arrow::StringArray&>(*values);
      for (int64_t i = 0; i < s.length(); ++i) r.column.string_values.emplace_back(s.GetView(i));
      break;
    }
    default:
      r.error = "unsupported type " + values->type()->ToString();
  }
  return r;
}

StatusOr<Table> Decode(const std::shared_ptr<arrow::Buffer>& bytes, const std::string& where) {
  auto input = std::make_shared<arrow::io::BufferReader>(bytes);
  auto opened = parquet::arrow::OpenFile(input, arrow::default_memory_pool());
  if (!opened.ok()) return FromArrow(opened.status(), where);
  auto whole = (*opened)->ReadTable();
  if (!whole.ok()) return FromArrow(whole.status(), where);
  std::shared_ptr<arrow::Table> table = *whole;
  auto combined = table->CombineChunks();
  if (!combined.ok()) return FromArrow(combined.status(), where);
  table = *combined;
  Table out;
  if (const auto& metadata = table->schema()->metadata()) {
    for (int64_t i = 0; i < metadata->size(); ++i) {
      out.metadata.emplace_back(metadata->key(i), metadata->value(i));
    }
  }
  for (int c = 0; c < table->num_columns(); ++c) {
    const std::string& name = table->field(c)->name();
    const auto& chunks = table->column(c)->chunks();
    std::shared_ptr<arrow::Array> array =
        chunks.empty() ? arrow::MakeEmptyArray(table->field(c)->type()).ValueOr(nullptr)
                       : chunks.front();
    if (!array) return InvalidInput(where + ": column '" + name + "' could not be read");
    Reading r = ReadColumn(name, array);
    if (!r.error.empty()) return InvalidInput(where + ": column '" + name + "': " + r.error);
    out.columns.push_back(std::move(r.column));
  }
  return out;
}

}  // namespace

const char* ElementTypeName(ElementType type) {
  switch (type) {
    case ElementType::kInt64:
      return "int64";
    case ElementType::kFloat32:
      return "float32";
    case ElementType::kBool:
      return "bool";
    case ElementType::kString:
      return "string";
  }
  return "?";
}

int64_t Column::ValuesPerRow() const {
  return std::accumulate(shape.begin(), shape.end(), int64_t{1}, std::multiplies<>());
}

int64_t Column::ValueCount() const {
  switch (type) {
    case ElementType::kInt64:
      return static_cast<int64_t>(int64_values.size());
    case ElementType::kFloat32:
      return static_cast<int64_t>(float32_values.size());
    case ElementType::kBool:
      return static_cast<int64_t>(bool_values.size());
    case ElementType::kString:
      return static_cast<int64_t>(string_values.size());
  }
  return 0;
}

int64_t Table::RowCount() const {
  if (columns.empty()) return 0;
  const int64_t per_row = columns.front().ValuesPerRow();
  return per_row > 0 ? columns.front().ValueCount() / per_row : 0;
}

const Column* Table::Find(const std::string& name) const {
  for (const Column& c : columns) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

Status Table::Validate() const {
  std::set<std::string> names;
  const int64_t rows = RowCount();
  for (const Column& c : columns) {
    const std::string what = "column '" + c.name + "'";
    if (c.name.empty()) return InvalidInput("a column has no name");
    if (!names.insert(c.name).second) return InvalidInput(what + " appears twice");
    for (int64_t d : c.shape) {
      if (d <= 0 || d > (int64_t{1} << 31)) {
        return InvalidInput(what + ": dimension " + std::to_string(d) + " is not in [1, 2^31]");
      }
    }
    const size_t filled = !c.int64_values.empty() + !c.float32_values.empty() +
                          !c.bool_values.empty() + !c.string_values.empty();
    if (filled > 1 || (filled == 1 && c.ValueCount() == 0)) {
      return InvalidInput(what + ": values given for a type other than its own (" +
                          ElementTypeName(c.type) + ")");
    }
    if (c.ValueCount() % c.ValuesPerRow() != 0) {
      return InvalidInput(what + ": " + std::to_string(c.ValueCount()) +
                          " values are no whole number of rows of " +
                          std::to_string(c.ValuesPerRow()));
    }
    if (c.ValueCount() / c.ValuesPerRow() != rows) {
      return InvalidInput(what + " has " + std::to_string(c.ValueCount() / c.ValuesPerRow()) +
                          " rows, column '" + columns.front().name + "' " + std::to_string(rows));
    }
    if (!c.fixed_size_lists && c.ValueCount() > (int64_t{1} << 31) - 1) {
      return InvalidInput(what + ": too many values for 32-bit list offsets");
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
  } catch (const parquet::ParquetException& e) {
    return Internal(where + ": " + e.what());
  }
  if (!bytes.ok()) {
    return FromArrow(bytes.status(),
                     failed_column.empty() ? where : where + ": column '" + failed_column + "'");
  }
  const auto& buffer = *bytes;
  return WriteFileAtomic(path, std::string_view(reinterpret_cast<const char*>(buffer->data()),
                                                static_cast<size_t>(buffer->size())));
}

StatusOr<Table> ReadParquet(const fs::path& path, int64_t max_bytes) {
  const std::string where = path.string();
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return NotFound(where + ": " + ec.message());
  if (static_cast<int64_t>(size) > max_bytes) {
    return InvalidInput(where + ": " + std::to_string(size) + " bytes, more than the " +
                        std::to_string(max_bytes) + " allowed");
  }
  StatusOr<std::string> bytes = ReadFile(path);
  if (!bytes.ok()) return bytes.status();
  std::shared_ptr<arrow::Buffer> buffer = arrow::Buffer::FromString(std::move(bytes.value()));
  try {
    return Decode(buffer, where);
  } catch (const parquet::ParquetException& e) {
    return InvalidInput(where + ": not a readable Parquet file (" + e.what() + ")");
  }
}

}  // namespace giftprep::lerobot_export

#include "stages/lerobot_export/parquet_table.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <csignal>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tests/support/process.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using giftprep::testing::ProjectPython;
using giftprep::testing::ReadText;
using giftprep::testing::RunCommand;
using giftprep::testing::TempDir;
using giftprep::testing::WriteText;
using nlohmann::json;

// Three rows of every kind of column the export writes.
Table SampleTable() {
  Table t;
  Column index{.name = "index", .type = ElementType::kInt64};
  index.int64_values = {0, 1, 2};
  Column timestamp{.name = "timestamp", .type = ElementType::kFloat32};
  timestamp.float32_values = {0.0f, 0.05f, 0.1f};
  Column from_s{.name = "from_timestamp", .type = ElementType::kFloat64};
  from_s.float64_values = {0.0, 2048.0001, 1e300};
  Column valid{.name = "valid", .type = ElementType::kBool};
  valid.bool_values = {1, 0, 1};
  Column task{.name = "task", .type = ElementType::kString};
  task.string_values = {"lift the cube", "lift the cube", "open the drawer"};
  Column state{.name = "observation.state", .type = ElementType::kFloat32, .shape = {3}};
  for (int i = 0; i < 9; ++i) state.float32_values.push_back(0.5f * static_cast<float>(i));
  Column tokens{
      .name = "tokens", .type = ElementType::kFloat32, .shape = {2, 4}, .fixed_size_lists = false};
  for (int i = 0; i < 24; ++i)
    tokens.float32_values.push_back(-1.0f + 0.25f * static_cast<float>(i));
  Column mask{
      .name = "mask", .type = ElementType::kUInt8, .shape = {2, 2}, .fixed_size_lists = false};
  for (int i = 0; i < 12; ++i) mask.uint8_values.push_back(static_cast<uint8_t>(i * 23));
  // 1.0, -2.0, 65504 (the largest half), the smallest subnormal, 0.5, -0.0.
  Column half{.name = "half", .type = ElementType::kFloat16, .shape = {2}};
  half.float16_values = {0x3C00, 0xC000, 0x7BFF, 0x0001, 0x3800, 0x8000};
  t.columns = {index, timestamp, valid, task, state, tokens, from_s, mask, half};
  t.metadata = {{"huggingface", R"({"info": {"features": {}}})"}};
  return t;
}

void ExpectSameTable(const Table& a, const Table& b) {
  ASSERT_EQ(a.columns.size(), b.columns.size());
  for (size_t i = 0; i < a.columns.size(); ++i) {
    const Column& x = a.columns[i];
    const Column& y = b.columns[i];
    SCOPED_TRACE(x.name);
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.type, y.type);
    EXPECT_EQ(x.shape, y.shape);
    EXPECT_EQ(x.fixed_size_lists, y.fixed_size_lists);
    EXPECT_EQ(x.int64_values, y.int64_values);
    EXPECT_EQ(x.float32_values, y.float32_values);
    EXPECT_EQ(x.bool_values, y.bool_values);
    EXPECT_EQ(x.string_values, y.string_values);
    EXPECT_EQ(x.uint8_values, y.uint8_values);
    EXPECT_EQ(x.float16_values, y.float16_values);
  }
}

TEST(ParquetTable, RoundTripsEveryColumnKindAndTheMetadata) {
  TempDir dir;
  const Table table = SampleTable();
  const fs::path path = dir.path() / "t.parquet";
  ASSERT_TRUE(WriteParquet(table, path).ok());
  auto read = ReadParquet(path);
  ASSERT_TRUE(read.ok()) << read.status().message();
  ExpectSameTable(table, *read);
  bool found = false;
  for (const auto& [key, value] : read->metadata) {
    if (key == "huggingface") found = value == table.metadata.front().second;
  }
  EXPECT_TRUE(found) << "the huggingface metadata did not survive";
  for (const fs::path& p : fs::directory_iterator(dir.path())) {
    EXPECT_EQ(p.filename(), "t.parquet") << "left behind: " << p;
  }
}

// pyarrow (the reader LeRobot and pandas use) sees the declared types, values and metadata.
TEST(ParquetTable, PyarrowReadsTheTypesAndValuesWritten) {
  TempDir dir;
  const fs::path path = dir.path() / "t.parquet";
  ASSERT_TRUE(WriteParquet(SampleTable(), path).ok());
  const fs::path script = dir.path() / "read.py";
  WriteText(script, R"(import json, sys
import pyarrow.parquet as pq
t = pq.read_table(sys.argv[1])
print(json.dumps({"types": {f.name: str(f.type) for f in t.schema},
                  "metadata": {k.decode(): v.decode() for k, v in (t.schema.metadata or {}).items()},
                  "values": t.to_pydict()}))
)");
  const auto r = RunCommand({ProjectPython(), script.string(), path.string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json got = json::parse(r.out);
  EXPECT_EQ(got["types"]["index"], "int64");
  EXPECT_EQ(got["types"]["timestamp"], "float");
  EXPECT_EQ(got["types"]["valid"], "bool");
  EXPECT_EQ(got["types"]["task"], "string");
  EXPECT_EQ(got["types"]["observation.state"], "fixed_size_list<element: float>[3]");
  EXPECT_EQ(got["types"]["tokens"], "list<element: list<element: float>>");
  EXPECT_EQ(got["types"]["from_timestamp"], "double");
  EXPECT_EQ(got["types"]["mask"], "list<element: list<element: uint8>>");
  EXPECT_EQ(got["types"]["half"], "fixed_size_list<element: halffloat>[2]");
  EXPECT_EQ(got["values"]["mask"][2], json::parse("[[184, 207], [230, 253]]"));
  EXPECT_EQ(got["values"]["half"][1], json::parse("[65504.0, 5.960464477539063e-08]"));
  EXPECT_EQ(got["values"]["from_timestamp"][1], 2048.0001);
  EXPECT_EQ(got["metadata"]["huggingface"], R"({"info": {"features": {}}})");
  EXPECT_EQ(got["values"]["index"], json::parse("[0, 1, 2]"));
  EXPECT_EQ(got["values"]["valid"], json::parse("[true, false, true]"));
  EXPECT_EQ(got["values"]["task"][2], "open the drawer");
  EXPECT_EQ(got["values"]["observation.state"][1], json::parse("[1.5, 2.0, 2.5]"));
  EXPECT_EQ(got["values"]["tokens"][2][1], json::parse("[4.0, 4.25, 4.5, 4.75]"));
}

// A file pandas / pyarrow wrote: int32 widens, doubles stay doubles, nested lists unnest, row
// groups join; a ragged, an empty or a null list column is refused by name.
TEST(ParquetTable, ReadsWhatPyarrowWritesAndRefusesRaggedLists) {
  TempDir dir;
  const fs::path script = dir.path() / "write.py";
  WriteText(script, R"(import sys
import pyarrow as pa, pyarrow.parquet as pq
pq.write_table(pa.table({"a": pa.array([1, 2], pa.int32()), "b": [0.5, 1.5],
                         "c": [[[1.0, 2.0]], [[3.0, 4.0]]]}), sys.argv[1] + "/good.parquet")
pq.write_table(pa.table({"ragged": [[1.0, 2.0], [3.0]]}), sys.argv[1] + "/ragged.parquet")
pq.write_table(pa.table({"empty": [[], []]}), sys.argv[1] + "/empty.parquet")
pq.write_table(pa.table({"nulls": [[1.0], None]}), sys.argv[1] + "/nulls.parquet")
pq.write_table(pa.table({"i": list(range(10)), "v": [[float(i), 0.5] for i in range(10)]}),
               sys.argv[1] + "/groups.parquet", row_group_size=3)
)");
  const auto r = RunCommand({ProjectPython(), script.string(), dir.path().string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto good = ReadParquet(dir.path() / "good.parquet");
  ASSERT_TRUE(good.ok()) << good.status().message();
  ASSERT_EQ(good->columns.size(), 3u);
  EXPECT_EQ(good->columns[0].int64_values, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(good->columns[1].type, ElementType::kFloat64);
  EXPECT_EQ(good->columns[1].float64_values, (std::vector<double>{0.5, 1.5}));
  EXPECT_EQ(good->columns[2].shape, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(good->columns[2].float64_values, (std::vector<double>{1, 2, 3, 4}));
  auto groups = ReadParquet(dir.path() / "groups.parquet");
  ASSERT_TRUE(groups.ok()) << groups.status().message();
  EXPECT_EQ(groups->RowCount(), 10);
  EXPECT_EQ(groups->columns[0].int64_values.back(), 9);
  EXPECT_EQ(groups->columns[1].float64_values[14], 7.0);  // row 7, first value
  for (const char* name : {"empty", "nulls"}) {
    auto bad = ReadParquet(dir.path() / (std::string(name) + ".parquet"));
    ASSERT_FALSE(bad.ok()) << name;
    EXPECT_EQ(bad.status().code(), StatusCode::kInvalidInput);
    EXPECT_NE(bad.status().message().find(std::string("'") + name + "'"), std::string::npos)
        << bad.status().message();
  }
  EXPECT_FALSE(good->columns[2].fixed_size_lists);
  auto ragged = ReadParquet(dir.path() / "ragged.parquet");
  ASSERT_FALSE(ragged.ok());
  EXPECT_NE(ragged.status().message().find("ragged.parquet"), std::string::npos);
  EXPECT_NE(ragged.status().message().find("'ragged'"), std::string::npos);
  EXPECT_NE(ragged.status().message().find("different lengths"), std::string::npos);
}

TEST(ParquetTable, BadTablesNameTheColumnAndLeaveTheFileAsItWas) {
  TempDir dir;
  const fs::path path = dir.path() / "t.parquet";
  ASSERT_TRUE(WriteParquet(SampleTable(), path).ok());
  const std::string before = ReadText(path);
  const auto expect_refused = [&](const Table& t, const std::string& words) {
    const Status s = WriteParquet(t, path);
    ASSERT_FALSE(s.ok()) << words;
    EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
    EXPECT_NE(s.message().find(path.string()), std::string::npos) << s.message();
    EXPECT_NE(s.message().find(words), std::string::npos) << s.message();
    EXPECT_EQ(ReadText(path), before);
  };
  Table short_column = SampleTable();
  short_column.columns[1].float32_values.pop_back();
  expect_refused(short_column, "column 'timestamp' has 2 rows");
  Table partial_row = SampleTable();
  partial_row.columns[4].float32_values.pop_back();
  expect_refused(partial_row, "column 'observation.state': 8 values are no whole number");
  Table wrong_type = SampleTable();
  wrong_type.columns[0].float32_values = {1, 2, 3};
  expect_refused(wrong_type, "column 'index': values given for a type other than its own");
  Table twice = SampleTable();
  twice.columns[2].name = "index";
  expect_refused(twice, "column 'index' appears twice");
  Table zero_dim = SampleTable();
  zero_dim.columns[4].shape = {0};
  expect_refused(zero_dim, "column 'observation.state': dimension 0");
  Table overflowing = SampleTable();  // the product of the dimensions wraps around in 64 bits
  overflowing.columns[4].shape = {int64_t{1} << 31, int64_t{1} << 31, 4};
  expect_refused(overflowing, "column 'observation.state': dimension 2147483648");
  overflowing.columns[4].shape = {65536, 65536, 4};
  expect_refused(overflowing, "column 'observation.state': more than 2^31 - 1 values per row");
  Table not_utf8 = SampleTable();
  not_utf8.columns[3].string_values[1] = "caf\xc3";
  expect_refused(not_utf8, "column 'task': value 1 is not UTF-8");
}

TEST(ParquetTable, CorruptAndMissingFilesAreErrorsNamingTheFile) {
  TempDir dir;
  const fs::path good = dir.path() / "good.parquet";
  ASSERT_TRUE(WriteParquet(SampleTable(), good).ok());
  const std::string bytes = ReadText(good);
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"empty.parquet", ""},
      {"garbage.parquet", std::string(4096, 'x')},
      {"truncated.parquet", bytes.substr(0, bytes.size() / 2)},
      {"no_footer.parquet", bytes.substr(0, bytes.size() - 8)},
      {"flipped.parquet", [&] {
         std::string b = bytes;
         for (size_t i = 4; i < b.size() - 8; i += 7) b[i] = static_cast<char>(b[i] ^ 0x5a);
         return b;
       }()}};
  for (const auto& [name, content] : bad) {
    SCOPED_TRACE(name);
    WriteText(dir.path() / name, content);
    auto read = ReadParquet(dir.path() / name);
    ASSERT_FALSE(read.ok());
    EXPECT_EQ(read.status().code(), StatusCode::kInvalidInput) << read.status().message();
    EXPECT_NE(read.status().message().find(name), std::string::npos) << read.status().message();
  }
  auto missing = ReadParquet(dir.path() / "missing.parquet");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  auto too_big = ReadParquet(good, 100);
  ASSERT_FALSE(too_big.ok());
  EXPECT_NE(too_big.status().message().find("more than the 100 allowed"), std::string::npos);
  // A small file that decodes to a lot (run-length encoded): refused from its footer.
  Table constant;
  Column zeros{.name = "zeros", .type = ElementType::kInt64};
  zeros.int64_values.assign(1 << 20, 0);
  constant.columns.push_back(zeros);
  const fs::path small = dir.path() / "constant.parquet";
  ASSERT_TRUE(WriteParquet(constant, small).ok());
  ASSERT_LT(fs::file_size(small), 100000u);
  auto inflated = ReadParquet(small, 1 << 20);
  ASSERT_FALSE(inflated.ok());
  EXPECT_NE(inflated.status().message().find("bytes decoded, more than the"), std::string::npos)
      << inflated.status().message();
  EXPECT_TRUE(ReadParquet(small).ok());
}

// A full disk, simulated by a file-size limit (EFBIG instead of ENOSPC): an I/O error naming the
// file, the old file intact, no temporary file left.
TEST(ParquetTable, AFullDiskLeavesTheOldFile) {
  TempDir dir;
  const fs::path path = dir.path() / "t.parquet";
  ASSERT_TRUE(WriteParquet(SampleTable(), path).ok());
  const std::string before = ReadText(path);
  Table big = SampleTable();
  Column noise{.name = "noise", .type = ElementType::kFloat32, .shape = {100000}};
  for (int i = 0; i < 300000; ++i)
    noise.float32_values.push_back(static_cast<float>(i * 7919LL % 1009));
  big.columns.push_back(noise);
  rlimit old{};
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  rlimit small = old;
  small.rlim_cur = rlim_t{64} * 1024;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  const Status s = WriteParquet(big, path);
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kIoError) << s.message();
  EXPECT_NE(s.message().find(path.filename().string()), std::string::npos) << s.message();
  EXPECT_EQ(ReadText(path), before);
  int files = 0;
  for ([[maybe_unused]] const auto& p : fs::directory_iterator(dir.path())) ++files;
  EXPECT_EQ(files, 1);
}

// A LeRobot data file with an image column (a struct of two leaves) before the ones read: read by
// name, and columns appended with every old one kept as stored.
TEST(ParquetTable, ColumnsReadByNameAndAppendedBesideAStructColumn) {
  TempDir dir;
  const fs::path script = dir.path() / "write.py";
  WriteText(script, R"(import sys
import pyarrow as pa, pyarrow.parquet as pq
image = pa.array([{"bytes": b"\x89PNG", "path": None}] * 3,
                 pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
table = pa.table({"observation.image": image, "episode_index": [0, 0, 1], "frame_index": [0, 1, 0]})
table = table.replace_schema_metadata({b"huggingface": b"{}", b"keep": b"me"})
pq.write_table(table, sys.argv[1] + "/in.parquet")
)");
  auto r = RunCommand({ProjectPython(), script.string(), dir.path().string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto some = ReadParquet(dir.path() / "in.parquet", int64_t{1} << 30, {"frame_index"});
  ASSERT_TRUE(some.ok()) << some.status().message();
  ASSERT_EQ(some->columns.size(), 1u);
  EXPECT_EQ(some->columns[0].int64_values, (std::vector<int64_t>{0, 1, 0}));
  auto missing = ReadParquet(dir.path() / "in.parquet", int64_t{1} << 30, {"action"});
  EXPECT_NE(missing.status().message().find("no column 'action'"), std::string::npos);
  Column valid{.name = "observation.gift.valid", .type = ElementType::kBool};
  valid.bool_values = {1, 0, 1};
  ASSERT_TRUE(
      AddColumnsToParquet(dir.path() / "in.parquet", dir.path() / "out.parquet", {valid}).ok());
  const Status clash = AddColumnsToParquet(
      dir.path() / "in.parquet", dir.path() / "x.parquet",
      {Column{.name = "frame_index", .type = ElementType::kInt64, .int64_values = {1, 2, 3}}});
  EXPECT_NE(clash.message().find("already has a column 'frame_index'"), std::string::npos);
  Column short_column = valid;
  short_column.bool_values.pop_back();
  EXPECT_FALSE(
      AddColumnsToParquet(dir.path() / "in.parquet", dir.path() / "x.parquet", {short_column})
          .ok());
  EXPECT_FALSE(fs::exists(dir.path() / "x.parquet"));
  WriteText(script, R"(import json, sys
import pyarrow.parquet as pq
t = pq.read_table(sys.argv[1])
print(json.dumps({"types": [str(f.type) for f in t.schema], "names": t.column_names,
                  "meta": sorted(k.decode() for k in t.schema.metadata),
                  "valid": t.column("observation.gift.valid").to_pylist(),
                  "image": t.column("observation.image").to_pylist()[0]["path"]}))
)");
  r = RunCommand({ProjectPython(), script.string(), (dir.path() / "out.parquet").string()});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json got = json::parse(r.out);
  EXPECT_EQ(got["names"], json::parse(R"(["observation.image", "episode_index", "frame_index",
                                         "observation.gift.valid"])"));
  EXPECT_EQ(got["types"][0], "struct<bytes: binary, path: string>");
  EXPECT_EQ(got["valid"], json::parse("[true, false, true]"));
  EXPECT_EQ(got["meta"], json::parse(R"(["keep"])"));  // huggingface dropped
}

}  // namespace
}  // namespace giftprep::lerobot_export

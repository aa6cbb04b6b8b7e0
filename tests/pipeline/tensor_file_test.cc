#include "pipeline/tensor_file.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <sstream>

#include "tests/support/process.h"

namespace giftprep {
namespace {

namespace fs = std::filesystem;

// A fresh folder per test, removed afterwards.
class TensorFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> counter{0};
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("giftprep-tensor-file-" + std::to_string(::getpid()) + "-" +
                                        std::to_string(counter.fetch_add(1)) + "-" + info->name());
    fs::remove_all(dir_);
    ASSERT_TRUE(fs::create_directories(dir_));
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path dir_;
};

std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void WriteAll(const fs::path& p, const std::string& bytes) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << p;
}

uint64_t ReadU64(const std::string& bytes) {
  uint64_t n = 0;
  for (int i = 0; i < 8; ++i)
    n |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[i])) << (8 * i);
  return n;
}

std::string U64(uint64_t n) {
  std::string out(8, '\0');
  for (int i = 0; i < 8; ++i) out[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  return out;
}

// A file built by hand: length prefix, `header` (space-padded to 8 unless `pad` is false), data.
std::string RawFile(const std::string& header, const std::string& data, bool pad = true) {
  std::string h = header;
  if (pad) h.append((8 - h.size() % 8) % 8, ' ');
  return U64(h.size()) + h + data;
}

struct Fixture {
  std::vector<double> f64 = {1.5, -2.25, 3.0, 1e300};
  std::vector<float> f32 = {0.5f, 1.0f, -7.0f};
  std::vector<uint8_t> u8 = {1, 2, 3, 4, 5, 6};
  std::vector<int64_t> i64_scalar = {-1234567890123LL};
  std::vector<int32_t> i32_empty;
  std::vector<uint16_t> u16 = {1, 65535, 7, 300};
  std::vector<int32_t> i32 = {-5, 6};
  std::vector<uint8_t> bf16 = {0x80, 0x3f, 0x00, 0xc0};  // 1.0, -2.0
  std::vector<uint8_t> boolean = {1, 0, 1};

  std::vector<TensorView> Views() const {
    std::vector<TensorView> v;
    v.push_back(MakeTensorView("u8/grid", u8, {2, 3}));
    v.push_back(MakeTensorView("f32", f32, {3}));
    v.push_back(MakeTensorView("f64", f64, {2, 2}));
    v.push_back(MakeTensorView("scalar", i64_scalar, {}));
    v.push_back(MakeTensorView("empty", i32_empty, {0, 4}));
    v.push_back(MakeTensorView("u16", u16, {4}));
    v.push_back(MakeTensorView("i32", i32, {2}));
    v.push_back(TensorView{"bf16", DType::kBF16, {2}, bf16.data(), bf16.size()});
    v.push_back(TensorView{"mask", DType::kBool, {3}, boolean.data(), boolean.size()});
    return v;
  }
};

const std::map<std::string, std::string> kMeta = {{"schema_version", "1"},
                                                  {"teacher", "vggt-1b"},
                                                  {"empty", ""},
                                                  {"unicode", "\xc3\xa9t\xc3\xa9"}};

TEST(DType, NamesSizesRoundTrip) {
  const std::vector<std::pair<DType, size_t>> all = {
      {DType::kBool, 1}, {DType::kU8, 1},  {DType::kI8, 1},  {DType::kU16, 2}, {DType::kI16, 2},
      {DType::kU32, 4},  {DType::kI32, 4}, {DType::kU64, 8}, {DType::kI64, 8}, {DType::kF16, 2},
      {DType::kBF16, 2}, {DType::kF32, 4}, {DType::kF64, 8}};
  for (const auto& [d, size] : all) {
    EXPECT_EQ(DTypeSize(d), size) << DTypeName(d);
    auto parsed = ParseDType(DTypeName(d));
    ASSERT_TRUE(parsed.ok()) << parsed.status().message();
    EXPECT_EQ(*parsed, d);
  }
  EXPECT_EQ(DTypeName(DType::kBF16), "BF16");
  EXPECT_EQ(DTypeName(DType::kBool), "BOOL");
  EXPECT_FALSE(ParseDType("F8_E4M3").ok());
  EXPECT_FALSE(ParseDType("f32").ok());
  EXPECT_FALSE(ParseDType("").ok());
}

TEST_F(TensorFileTest, RoundTripsDtypesShapesAndMetadata) {
  const Fixture fx;
  const fs::path p = dir_ / "a.safetensors";
  ASSERT_TRUE(WriteSafetensors(p, fx.Views(), kMeta).ok());

  auto file = SafetensorsFile::Open(p);
  ASSERT_TRUE(file.ok()) << file.status().message();
  EXPECT_EQ(file->path(), p);
  EXPECT_EQ(file->metadata(), kMeta);
  EXPECT_EQ(file->entries().size(), 9u);

  auto f64 = file->Read<double>("f64", {2, 2});
  ASSERT_TRUE(f64.ok()) << f64.status().message();
  EXPECT_EQ(*f64, fx.f64);
  auto f32 = file->Read<float>("f32", {3});
  ASSERT_TRUE(f32.ok()) << f32.status().message();
  EXPECT_EQ(*f32, fx.f32);
  auto u8 = file->Read<uint8_t>("u8/grid", {2, -1});
  ASSERT_TRUE(u8.ok()) << u8.status().message();
  EXPECT_EQ(*u8, fx.u8);
  auto u16 = file->Read<uint16_t>("u16");
  ASSERT_TRUE(u16.ok()) << u16.status().message();
  EXPECT_EQ(*u16, fx.u16);
  auto i32 = file->Read<int32_t>("i32", {2});
  ASSERT_TRUE(i32.ok()) << i32.status().message();
  EXPECT_EQ(*i32, fx.i32);

  // A scalar: empty shape, one element.
  const auto& scalar = file->entries().at("scalar");
  EXPECT_EQ(scalar.dtype, DType::kI64);
  EXPECT_TRUE(scalar.shape.empty());
  EXPECT_EQ(scalar.end - scalar.begin, 8u);
  auto s = file->Read<int64_t>("scalar");
  ASSERT_TRUE(s.ok()) << s.status().message();
  EXPECT_EQ(*s, fx.i64_scalar);

  // A zero-size tensor keeps its shape.
  const auto& empty = file->entries().at("empty");
  EXPECT_EQ(empty.shape, (std::vector<int64_t>{0, 4}));
  EXPECT_EQ(empty.begin, empty.end);
  auto e = file->Read<int32_t>("empty", {0, 4});
  ASSERT_TRUE(e.ok()) << e.status().message();
  EXPECT_TRUE(e->empty());

  // Dtypes without a C++ type come back as bytes.
  auto bf16 = file->Bytes("bf16", DType::kBF16, {2});
  ASSERT_TRUE(bf16.ok()) << bf16.status().message();
  ASSERT_EQ(bf16->size(), 4u);
  EXPECT_EQ(std::memcmp(bf16->data(), fx.bf16.data(), 4), 0);
  auto mask = file->Bytes("mask", DType::kBool);
  ASSERT_TRUE(mask.ok()) << mask.status().message();
  ASSERT_EQ(mask->size(), 3u);
  EXPECT_EQ(std::memcmp(mask->data(), fx.boolean.data(), 3), 0);
  EXPECT_TRUE(file->Has("mask"));
  EXPECT_FALSE(file->Has("nope"));
}

TEST_F(TensorFileTest, NoTensorsAndNoMetadata) {
  const fs::path p = dir_ / "empty.safetensors";
  ASSERT_TRUE(WriteSafetensors(p, {}).ok());
  const std::string bytes = ReadAll(p);
  ASSERT_EQ(bytes.size(), 16u);
  EXPECT_EQ(ReadU64(bytes), 8u);
  EXPECT_EQ(bytes.substr(8), "{}      ");
  auto file = SafetensorsFile::Open(p);
  ASSERT_TRUE(file.ok()) << file.status().message();
  EXPECT_TRUE(file->entries().empty());
  EXPECT_TRUE(file->metadata().empty());
}

TEST_F(TensorFileTest, ByteLayoutFollowsTheSpec) {
  const Fixture fx;
  const fs::path p = dir_ / "layout.safetensors";
  ASSERT_TRUE(WriteSafetensors(p, fx.Views(), kMeta).ok());
  const std::string bytes = ReadAll(p);
  ASSERT_GE(bytes.size(), 8u);
  const uint64_t n = ReadU64(bytes);
  EXPECT_EQ(n % 8, 0u);
  ASSERT_LE(8 + n, bytes.size());
  const std::string text = bytes.substr(8, n);
  EXPECT_EQ(text.front(), '{');
  const size_t close = text.find_last_of('}');
  ASSERT_NE(close, std::string::npos);
  EXPECT_EQ(text.find_first_not_of(' ', close + 1), std::string::npos) << "padding is spaces";
  EXPECT_LT(text.size() - close - 1, 8u);

  const nlohmann::json header = nlohmann::json::parse(text);
  ASSERT_TRUE(header.is_object());
  ASSERT_TRUE(header.contains("__metadata__"));
  using StringMap = std::map<std::string, std::string>;
  EXPECT_EQ(header["__metadata__"].get<StringMap>(), kMeta);

  struct Row {
    std::string name, dtype;
    uint64_t begin, end;
    std::vector<int64_t> shape;
  };
  const std::map<std::string, uint64_t> sizes = {{"F64", 8}, {"I64", 8},  {"F32", 4}, {"I32", 4},
                                                 {"U16", 2}, {"BF16", 2}, {"U8", 1},  {"BOOL", 1}};
  std::vector<Row> rows;
  for (const auto& [name, v] : header.items()) {
    if (name == "__metadata__") continue;
    rows.push_back({name, v.at("dtype").get<std::string>(), v.at("data_offsets")[0].get<uint64_t>(),
                    v.at("data_offsets")[1].get<uint64_t>(),
                    v.at("shape").get<std::vector<int64_t>>()});
  }
  ASSERT_EQ(rows.size(), 9u);
  std::sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  uint64_t at = 0;
  std::vector<std::string> order;
  for (const Row& r : rows) {
    EXPECT_EQ(r.begin, at) << r.name << " is not contiguous";
    ASSERT_TRUE(sizes.count(r.dtype)) << r.dtype;
    uint64_t elems = 1;
    for (int64_t d : r.shape) elems *= static_cast<uint64_t>(d);
    EXPECT_EQ(r.end - r.begin, elems * sizes.at(r.dtype)) << r.name;
    EXPECT_EQ((8 + n + r.begin) % sizes.at(r.dtype), 0u) << r.name << " is misaligned";
    at = r.end;
    order.push_back(r.name);
  }
  EXPECT_EQ(bytes.size(), 8 + n + at);
  // Descending alignment (element size), ties by name. The zero-size I32 "empty" sits at the
  // offset where "i32" starts.
  const std::vector<std::string> expected = {"f64",  "scalar", "empty", "f32",    "i32",
                                             "bf16", "u16",    "mask",  "u8/grid"};
  EXPECT_EQ(order, expected);
  auto pos = [&](const std::string& name) {
    return std::find(order.begin(), order.end(), name) - order.begin();
  };
  EXPECT_LT(pos("f64"), pos("f32"));
  EXPECT_LT(pos("f32"), pos("u8/grid"));

  // The F64 data sits right after the header, little-endian.
  double first = 0;
  std::memcpy(&first, bytes.data() + 8 + n, 8);
  EXPECT_EQ(first, fx.f64[0]);
}

TEST_F(TensorFileTest, DeterministicWhateverTheInputOrder) {
  const Fixture fx;
  std::vector<TensorView> views = fx.Views();
  ASSERT_TRUE(WriteSafetensors(dir_ / "a.safetensors", views, kMeta).ok());
  std::reverse(views.begin(), views.end());
  ASSERT_TRUE(WriteSafetensors(dir_ / "b.safetensors", views, kMeta).ok());
  std::rotate(views.begin(), views.begin() + 4, views.end());
  ASSERT_TRUE(WriteSafetensors(dir_ / "c.safetensors", views, kMeta).ok());
  const std::string a = ReadAll(dir_ / "a.safetensors");
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, ReadAll(dir_ / "b.safetensors"));
  EXPECT_EQ(a, ReadAll(dir_ / "c.safetensors"));
  // Rewriting over an existing file gives the same bytes too.
  ASSERT_TRUE(WriteSafetensors(dir_ / "a.safetensors", views, kMeta).ok());
  EXPECT_EQ(a, ReadAll(dir_ / "a.safetensors"));
}

TEST_F(TensorFileTest, BytesChecksDtypeAndShape) {
  const Fixture fx;
  const fs::path p = dir_ / "a.safetensors";
  ASSERT_TRUE(WriteSafetensors(p, fx.Views()).ok());
  auto file = SafetensorsFile::Open(p);
  ASSERT_TRUE(file.ok()) << file.status().message();

  auto missing = file->Bytes("x", DType::kU8);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(missing.status().message(), p.string() + ": tensor 'x' not found");

  auto wrong_dtype = file->Bytes("f32", DType::kU8);
  ASSERT_FALSE(wrong_dtype.ok());
  EXPECT_EQ(wrong_dtype.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(wrong_dtype.status().message(),
            p.string() + ": tensor 'f32' has dtype F32, expected U8");
  EXPECT_FALSE(file->Read<double>("f32").ok());
  EXPECT_FALSE(file->Read<int32_t>("f32").ok());

  EXPECT_TRUE(file->Bytes("u8/grid", DType::kU8, {-1, -1}).ok());
  EXPECT_TRUE(file->Bytes("u8/grid", DType::kU8, {2, 3}).ok());
  auto wrong_shape = file->Bytes("u8/grid", DType::kU8, {3, -1});
  ASSERT_FALSE(wrong_shape.ok());
  EXPECT_EQ(wrong_shape.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(wrong_shape.status().message(),
            p.string() + ": tensor 'u8/grid' has shape [2,3], expected [3,-1]");
  EXPECT_FALSE(file->Bytes("u8/grid", DType::kU8, {6}).ok());        // rank differs
  EXPECT_FALSE(file->Bytes("u8/grid", DType::kU8, {2, 3, 1}).ok());  // rank differs
  EXPECT_FALSE(file->Read<int64_t>("scalar", {1}).ok());             // scalar is rank 0
}

TEST_F(TensorFileTest, MovesKeepTheMapping) {
  const Fixture fx;
  const fs::path p = dir_ / "a.safetensors";
  ASSERT_TRUE(WriteSafetensors(p, fx.Views()).ok());
  auto opened = SafetensorsFile::Open(p);
  ASSERT_TRUE(opened.ok()) << opened.status().message();
  SafetensorsFile moved = std::move(opened).value();
  auto other = SafetensorsFile::Open(p);
  ASSERT_TRUE(other.ok());
  SafetensorsFile assigned = std::move(other).value();
  assigned = std::move(moved);
  auto f64 = assigned.Read<double>("f64");
  ASSERT_TRUE(f64.ok()) << f64.status().message();
  EXPECT_EQ(*f64, fx.f64);
  EXPECT_EQ(assigned.path(), p);
}

// ----- writer errors ----------------------------------------------------------------------------

void ExpectWriteError(const fs::path& p, const std::vector<TensorView>& views,
                      const std::string& needle, StatusCode code = StatusCode::kInvalidInput,
                      const std::map<std::string, std::string>& meta = {}) {
  const Status s = WriteSafetensors(p, views, meta);
  ASSERT_FALSE(s.ok()) << needle;
  EXPECT_EQ(s.code(), code) << s.message();
  EXPECT_NE(s.message().find(needle), std::string::npos) << s.message();
  EXPECT_NE(s.message().find(p.string()), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(p)) << "a failed write leaves no file: " << s.message();
}

TEST_F(TensorFileTest, WriterRejectsBadTensors) {
  const std::vector<float> f = {1, 2, 3, 4};
  const fs::path p = dir_ / "bad.safetensors";
  ExpectWriteError(p, {MakeTensorView("a", f, {4}), MakeTensorView("a", f, {2, 2})},
                   "tensor 'a': duplicate");
  ExpectWriteError(p, {MakeTensorView("", f, {4})}, "empty name");
  ExpectWriteError(p, {MakeTensorView("__metadata__", f, {4})}, "tensor '__metadata__'");
  ExpectWriteError(p, {MakeTensorView("neg", f, {-1, -4})}, "tensor 'neg': negative dim");
  ExpectWriteError(p, {MakeTensorView("short", f, {5})},
                   "tensor 'short': 16 bytes given, shape [5] of F32 needs 20");
  ExpectWriteError(p, {MakeTensorView("scalar", f, {})}, "tensor 'scalar': 16 bytes given");
  ExpectWriteError(p, {TensorView{"null", DType::kF32, {4}, nullptr, 16}},
                   "tensor 'null': null data");
  ExpectWriteError(p, {MakeTensorView("bad\xff", f, {4})}, "not valid UTF-8");
  ExpectWriteError(p, {}, "not valid UTF-8", StatusCode::kInvalidInput, {{"k", "\xc3"}});
  // Null data is fine for zero bytes.
  EXPECT_TRUE(WriteSafetensors(p, {TensorView{"z", DType::kF32, {0}, nullptr, 0}}).ok());
}

TEST_F(TensorFileTest, WriterReportsIoErrorsWithThePath) {
  const std::vector<float> f = {1};
  ExpectWriteError(dir_ / "no" / "such" / "dir.safetensors", {MakeTensorView("a", f, {1})},
                   "cannot create", StatusCode::kIoError);
  // A folder in the way of the file.
  ASSERT_TRUE(fs::create_directories(dir_ / "taken.safetensors"));
  const Status s = WriteSafetensors(dir_ / "taken.safetensors", {MakeTensorView("a", f, {1})});
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kIoError);
  EXPECT_NE(s.message().find((dir_ / "taken.safetensors").string()), std::string::npos)
      << s.message();
  EXPECT_TRUE(fs::is_directory(dir_ / "taken.safetensors"));
}

// ----- corrupt files ----------------------------------------------------------------------------

class CorruptFileTest : public TensorFileTest {
 protected:
  // Writes `bytes`, opens it and expects InvalidInput naming the path and containing `needle`.
  void ExpectOpenError(const std::string& bytes, const std::string& needle,
                       StatusCode code = StatusCode::kInvalidInput) {
    const fs::path p = dir_ / ("corrupt-" + std::to_string(n_++) + ".safetensors");
    WriteAll(p, bytes);
    auto file = SafetensorsFile::Open(p);
    ASSERT_FALSE(file.ok()) << "expected failure: " << needle;
    EXPECT_EQ(file.status().code(), code) << file.status().message();
    EXPECT_NE(file.status().message().find(p.string() + ": "), std::string::npos)
        << file.status().message();
    EXPECT_NE(file.status().message().find(needle), std::string::npos)
        << "missing '" << needle << "' in: " << file.status().message();
  }

  std::string Valid() {
    const Fixture fx;
    const fs::path p = dir_ / "valid.safetensors";
    EXPECT_TRUE(WriteSafetensors(p, fx.Views(), kMeta).ok());
    return ReadAll(p);
  }

  int n_ = 0;
};

TEST_F(CorruptFileTest, MissingAndEmptyFiles) {
  const fs::path missing = dir_ / "missing.safetensors";
  auto file = SafetensorsFile::Open(missing);
  ASSERT_FALSE(file.ok());
  EXPECT_EQ(file.status().code(), StatusCode::kNotFound);
  EXPECT_NE(file.status().message().find(missing.string()), std::string::npos);

  ExpectOpenError("", "empty file");
  ExpectOpenError("\x08\x00\x00", "shorter than the 8-byte");

  auto dir = SafetensorsFile::Open(dir_);
  ASSERT_FALSE(dir.ok());
  EXPECT_NE(dir.status().message().find(dir_.string()), std::string::npos);
}

TEST_F(CorruptFileTest, TruncatedFiles) {
  const std::string valid = Valid();
  const uint64_t n = ReadU64(valid);
  ExpectOpenError(valid.substr(0, 5), "shorter than the 8-byte");
  ExpectOpenError(valid.substr(0, 8), "header length");
  ExpectOpenError(valid.substr(0, 8 + n / 2), "is larger than the");
  ExpectOpenError(valid.substr(0, valid.size() - 1), "past the end of the file");
  ExpectOpenError(valid.substr(0, 8 + n), "past the end of the file");
}

TEST_F(CorruptFileTest, BadHeaderLength) {
  const std::string valid = Valid();
  const uint64_t n = ReadU64(valid);
  ExpectOpenError(U64(valid.size()) + valid.substr(8), "is larger than the");
  ExpectOpenError(U64(uint64_t{1} << 40) + valid.substr(8), "exceeds the 100 MB limit");
  ExpectOpenError(U64(~uint64_t{0}) + valid.substr(8), "exceeds the 100 MB limit");
  // Shorter than the real header: the JSON is cut off.
  ExpectOpenError(U64(n - 8) + valid.substr(8), "header is not JSON");
  // Longer: tensor bytes become part of the "header".
  ExpectOpenError(U64(n + 8) + valid.substr(8), "header is not JSON");
  ExpectOpenError(U64(0) + valid.substr(8), "header is not JSON");
  // A NUL right after the header, as the zero bytes of tensor data would be.
  ExpectOpenError(RawFile(std::string("{}\0\0\0\0\0\0", 8), "", /*pad=*/false),
                  "contains a NUL byte");
}

TEST_F(CorruptFileTest, HeaderNotAJsonObject) {
  ExpectOpenError(RawFile("{\"a\": ", ""), "header is not JSON");
  ExpectOpenError(RawFile("[1, 2]", ""), "not a JSON object");
  ExpectOpenError(RawFile("\"x\"", ""), "not a JSON object");
  ExpectOpenError(RawFile("{\"a\": 1}", ""), "tensor 'a': header entry is not a JSON object");
  ExpectOpenError(RawFile("{\"a\": \"\xff\"}", ""), "header is not JSON");
}

TEST_F(CorruptFileTest, EntryFields) {
  const std::string data(4, '\0');
  ExpectOpenError(RawFile(R"({"t": {"shape": [1], "data_offsets": [0, 4]}})", data),
                  "tensor 't': missing 'dtype'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "data_offsets": [0, 4]}})", data),
                  "tensor 't': missing 'shape'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": [1]}})", data),
                  "tensor 't': missing 'data_offsets'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F99", "shape": [1], "data_offsets": [0, 4]}})", data),
                  "tensor 't': unknown or unsupported dtype 'F99'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": 4, "shape": [1], "data_offsets": [0, 4]}})", data),
                  "'dtype' is not a string");
  ExpectOpenError(
      RawFile(R"({"t": {"dtype": "F32", "shape": [-1], "data_offsets": [0, 4]}})", data),
      "non-negative integer");
  ExpectOpenError(
      RawFile(R"({"t": {"dtype": "F32", "shape": [1.5], "data_offsets": [0, 4]}})", data),
      "non-negative integer");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": 1, "data_offsets": [0, 4]}})", data),
                  "'shape' is not an array");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": [1], "data_offsets": [4, 0]}})", data),
                  "'data_offsets'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": [1], "data_offsets": [0]}})", data),
                  "'data_offsets'");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": [2], "data_offsets": [0, 4]}})", data),
                  "tensor 't': data_offsets [0,4] span 4 bytes, shape [2] of F32 needs 8");
  ExpectOpenError(
      RawFile(
          R"({"t": {"dtype": "F32", "shape": [4611686018427387904, 8], "data_offsets": [0, 4]}})",
          data),
      "overflows");
  ExpectOpenError(RawFile(R"({"t": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]},)"
                          R"( "t": {"dtype": "F32", "shape": [1], "data_offsets": [0, 4]}})",
                          data),
                  "'t' twice");
}

TEST_F(CorruptFileTest, OffsetsMustTileTheBuffer) {
  // A hole between two tensors.
  ExpectOpenError(RawFile(R"({"a": {"dtype": "U8", "shape": [4], "data_offsets": [0, 4]},)"
                          R"( "b": {"dtype": "U8", "shape": [4], "data_offsets": [8, 12]}})",
                          std::string(12, 'x')),
                  "hole in the data buffer: bytes [4,8) before tensor 'b'");
  // Not starting at 0.
  ExpectOpenError(RawFile(R"({"a": {"dtype": "U8", "shape": [4], "data_offsets": [4, 8]}})",
                          std::string(8, 'x')),
                  "hole in the data buffer: bytes [0,4)");
  // Overlap.
  ExpectOpenError(RawFile(R"({"a": {"dtype": "U8", "shape": [8], "data_offsets": [0, 8]},)"
                          R"( "b": {"dtype": "U8", "shape": [8], "data_offsets": [4, 12]}})",
                          std::string(12, 'x')),
                  "tensor 'b' overlaps tensor 'a'");
  // The buffer does not end at the file's end.
  ExpectOpenError(RawFile(R"({"a": {"dtype": "U8", "shape": [4], "data_offsets": [0, 4]}})",
                          std::string(6, 'x')),
                  "2 trailing bytes after the last tensor");
  ExpectOpenError(Valid() + "junk", "4 trailing bytes after the last tensor");
  ExpectOpenError(RawFile("{}", "x"), "1 trailing bytes");
  // Past the end.
  ExpectOpenError(RawFile(R"({"a": {"dtype": "U8", "shape": [4], "data_offsets": [0, 4]}})",
                          std::string(2, 'x')),
                  "tensor 'a': data_offsets [0,4] extend past the end of the file");
}

TEST_F(CorruptFileTest, Metadata) {
  ExpectOpenError(RawFile(R"({"__metadata__": {"k": 1}})", ""),
                  "__metadata__ value for 'k' is not a string");
  ExpectOpenError(RawFile(R"({"__metadata__": {"a": "x", "k": {"n": "y"}}})", ""),
                  "__metadata__ value for 'k' is not a string");
  ExpectOpenError(RawFile(R"({"__metadata__": ["a"]})", ""), "__metadata__ is not a JSON object");
}

TEST_F(CorruptFileTest, AcceptsForeignButValidHeaders) {
  // Unpadded header, keys in another order, whitespace, an extra field, zero-size tensors.
  const fs::path p = dir_ / "foreign.safetensors";
  WriteAll(p, RawFile(R"({ "b" : {"data_offsets":[2,6],"shape":[1],"dtype":"F32","extra":1},)"
                      R"( "z": {"dtype": "U8", "shape": [0], "data_offsets": [6, 6]},)"
                      R"( "a": {"dtype": "U8", "shape": [2], "data_offsets": [0, 2]},)"
                      R"( "__metadata__": {"k": "v"}})",
                      std::string("\x01\x02\x00\x00\x80\x3f", 6), /*pad=*/false));
  auto file = SafetensorsFile::Open(p);
  ASSERT_TRUE(file.ok()) << file.status().message();
  EXPECT_EQ(file->metadata().at("k"), "v");
  auto b = file->Read<float>("b", {1});
  ASSERT_TRUE(b.ok()) << b.status().message();
  EXPECT_EQ(*b, std::vector<float>{1.0f});
  auto a = file->Read<uint8_t>("a");
  ASSERT_TRUE(a.ok()) << a.status().message();
  EXPECT_EQ(*a, (std::vector<uint8_t>{1, 2}));
}

// ----- numpy, reading and writing by the spec alone ---------------------------------------------

constexpr char kNumpyScript[] = R"PY(
import json, struct, sys
import numpy as np

DT = {"F64": "<f8", "F32": "<f4", "I64": "<i8", "I32": "<i4", "U16": "<u2", "U8": "u1",
      "BOOL": "?", "BF16": "<u2"}

def load(path):
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n].decode("utf-8"))
    meta = header.pop("__metadata__", {})
    out = {}
    for name, e in header.items():
        b, end = e["data_offsets"]
        mm = np.memmap(path, dtype=DT[e["dtype"]], mode="r", offset=8 + n + b,
                       shape=tuple(e["shape"])) if end > b else np.zeros(e["shape"], DT[e["dtype"]])
        out[name] = np.asarray(mm)
    return meta, out

meta, t = load(sys.argv[1])
assert meta["teacher"] == "vggt-1b", meta
assert meta["unicode"] == "\u00e9t\u00e9", meta
assert np.array_equal(t["f64"], np.array([[1.5, -2.25], [3.0, 1e300]])), t["f64"]
assert np.array_equal(t["f32"], np.array([0.5, 1.0, -7.0], np.float32))
assert np.array_equal(t["u8/grid"], np.arange(1, 7, dtype=np.uint8).reshape(2, 3))
assert t["scalar"].shape == () and int(t["scalar"]) == -1234567890123
assert t["empty"].shape == (0, 4)
assert np.array_equal(t["u16"], np.array([1, 65535, 7, 300], np.uint16))
assert np.array_equal(t["i32"], np.array([-5, 6], np.int32))
bf = (t["bf16"].astype(np.uint32) << 16).view(np.float32)
assert np.array_equal(bf, np.array([1.0, -2.0], np.float32)), bf
assert np.array_equal(t["mask"], np.array([True, False, True]))

# Write one back, by the spec, with numpy-produced data and a json.dumps header.
arrays = {"w/f32": np.linspace(0, 1, 6, dtype=np.float32).reshape(2, 3),
          "w/i64": np.array([7, -8], np.int64), "w/u8": np.array([[9]], np.uint8)}
header, blobs, off = {"__metadata__": {"from": "numpy"}}, [], 0
for name in ["w/i64", "w/f32", "w/u8"]:
    a = arrays[name]
    code = {"float32": "F32", "int64": "I64", "uint8": "U8"}[str(a.dtype)]
    header[name] = {"dtype": code, "shape": list(a.shape), "data_offsets": [off, off + a.nbytes]}
    blobs.append(a.astype(a.dtype.newbyteorder("<")).tobytes()); off += a.nbytes
h = json.dumps(header).encode()
h += b" " * ((8 - len(h) % 8) % 8)
with open(sys.argv[2], "wb") as f:
    f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))
print("numpy ok")
)PY";

TEST_F(TensorFileTest, NumpyReadsAndWritesBySpec) {
  // tools/bootstrap installs python3-numpy: its absence is a set-up error, not a reason to skip.
  ASSERT_EQ(std::system((testing::ProjectPython() + " -c 'import numpy' >/dev/null 2>&1").c_str()),
            0)
      << testing::ProjectPython()
      << " cannot import numpy (Debian python3-numpy; tools/bootstrap installs it)";
  const Fixture fx;
  const fs::path ours = dir_ / "ours.safetensors";
  const fs::path theirs = dir_ / "theirs.safetensors";
  const fs::path script = dir_ / "check.py";
  const fs::path log = dir_ / "check.log";
  ASSERT_TRUE(WriteSafetensors(ours, fx.Views(), kMeta).ok());
  WriteAll(script, kNumpyScript);
  const std::string cmd = testing::ProjectPython() + " '" + script.string() + "' '" +
                          ours.string() + "' '" + theirs.string() + "' >'" + log.string() +
                          "' 2>&1";
  const int rc = std::system(cmd.c_str());
  ASSERT_EQ(rc, 0) << ReadAll(log);
  EXPECT_NE(ReadAll(log).find("numpy ok"), std::string::npos) << ReadAll(log);

  auto file = SafetensorsFile::Open(theirs);
  ASSERT_TRUE(file.ok()) << file.status().message();
  EXPECT_EQ(file->metadata().at("from"), "numpy");
  auto f32 = file->Read<float>("w/f32", {2, 3});
  ASSERT_TRUE(f32.ok()) << f32.status().message();
  EXPECT_EQ(*f32, (std::vector<float>{0.0f, 0.2f, 0.4f, 0.6f, 0.8f, 1.0f}));
  auto i64 = file->Read<int64_t>("w/i64", {2});
  ASSERT_TRUE(i64.ok()) << i64.status().message();
  EXPECT_EQ(*i64, (std::vector<int64_t>{7, -8}));
  auto u8 = file->Read<uint8_t>("w/u8", {1, 1});
  ASSERT_TRUE(u8.ok()) << u8.status().message();
  EXPECT_EQ(*u8, std::vector<uint8_t>{9});
}

}  // namespace
}  // namespace giftprep

// RoboCasa365's per-episode files: model.xml.gz (gzip written here with zlib), states.npz
// (zips written here with minizip and hand-made .npy headers, plus two small files numpy wrote)
// and mp4 videos (written with the project's Mp4Writer) decoded back; and bad inputs of each.
#include "stages/replay/robocasa_files.h"

#include <gtest/gtest.h>
#include <zip.h>
#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "stages/lerobot_export/mp4_reader.h"
#include "stages/lerobot_export/mp4_writer.h"
#include "tests/support/process.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using giftprep::testing::TempDir;

// ---- helpers ---------------------------------------------------------------------------------

void WriteBytes(const fs::path& p, const std::string& bytes) {
  std::ofstream out(p, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << p;
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void WriteGzip(const fs::path& p, const std::string& content) {
  gzFile f = gzopen(p.c_str(), "wb");
  ASSERT_NE(f, nullptr) << p;
  if (!content.empty()) {
    ASSERT_EQ(gzwrite(f, content.data(), static_cast<unsigned>(content.size())),
              static_cast<int>(content.size()));
  }
  ASSERT_EQ(gzclose(f), Z_OK);
}

std::string FromHex(const char* hex) {
  std::string out;
  for (size_t i = 0; hex[i] && hex[i + 1]; i += 2) {
    out.push_back(static_cast<char>(std::stoi(std::string(hex + i, 2), nullptr, 16)));
  }
  return out;
}

// An .npy file: magic, version, little-endian header length, the dict padded with spaces to a
// multiple of 64 bytes and ended by '\n' (as np.save writes), then `data`.
std::string Npy(const std::string& dict, const std::string& data, int major = 1) {
  const size_t prefix = major == 1 ? 10 : 12;
  std::string header = dict;
  while ((prefix + header.size() + 1) % 64 != 0) header.push_back(' ');
  header.push_back('\n');
  std::string out = "\x93NUMPY";
  out.push_back(static_cast<char>(major));
  out.push_back(0);
  const size_t n = header.size();
  out.push_back(static_cast<char>(n & 0xff));
  out.push_back(static_cast<char>((n >> 8) & 0xff));
  if (major != 1) {
    out.push_back(static_cast<char>((n >> 16) & 0xff));
    out.push_back(static_cast<char>((n >> 24) & 0xff));
  }
  return out + header + data;
}

std::string F8Dict(const std::string& shape) {
  return "{'descr': '<f8', 'fortran_order': False, 'shape': " + shape + ", }";
}

template <typename T>
std::string Bytes(const std::vector<T>& v) {
  return {reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)};
}

// 0.5 * i - 1 for i in [0, n): distinct, exact in float and double.
std::vector<double> Ramp(size_t n) {
  std::vector<double> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = 0.5 * static_cast<double>(i) - 1;
  return v;
}

// A zip of `members` (name, bytes), stored or deflated, as np.savez / np.savez_compressed write.
void WriteZip(const fs::path& p, const std::vector<std::pair<std::string, std::string>>& members,
              bool deflate) {
  zipFile z = zipOpen64(p.c_str(), APPEND_STATUS_CREATE);
  ASSERT_NE(z, nullptr) << p;
  for (const auto& [name, bytes] : members) {
    zip_fileinfo info{};
    ASSERT_EQ(zipOpenNewFileInZip(z, name.c_str(), &info, nullptr, 0, nullptr, 0, nullptr,
                                  deflate ? Z_DEFLATED : 0, deflate ? Z_DEFAULT_COMPRESSION : 0),
              ZIP_OK);
    ASSERT_EQ(zipWriteInFileInZip(z, bytes.data(), static_cast<unsigned>(bytes.size())), ZIP_OK);
    ASSERT_EQ(zipCloseFileInZip(z), ZIP_OK);
  }
  ASSERT_EQ(zipClose(z, nullptr), ZIP_OK);
}

constexpr size_t kMaxValues = 1 << 20;

class RobocasaFilesTest : public ::testing::Test {
 protected:
  fs::path P(const std::string& name) const { return dir_.path() / name; }
  // An .npz with the single member "states.npy" holding `npy`.
  std::string StatesNpz(const std::string& npy, bool deflate = false) {
    const fs::path p = P(deflate ? "states_deflated.npz" : "states.npz");
    WriteZip(p, {{"states.npy", npy}}, deflate);
    return p.string();
  }
  // The error of reading "states" from an .npz holding `npy`, stored and deflated alike.
  std::string NpzError(const std::string& npy, size_t max_values = kMaxValues) {
    std::string first;
    for (const bool deflate : {false, true}) {
      const std::string p = StatesNpz(npy, deflate);
      auto m = ReadNpzMatrix(p, "states", max_values);
      EXPECT_FALSE(m.ok()) << p;
      if (m.ok()) return "";
      EXPECT_EQ(m.status().code(), StatusCode::kInvalidInput);
      EXPECT_EQ(m.status().message().rfind(p + ": states.npy: ", 0), 0) << m.status().message();
      std::string message = m.status().message().substr(p.size());
      if (!deflate) first = message;
      EXPECT_EQ(message, first);  // the same words whichever way the member is stored
    }
    return first;
  }

  TempDir dir_;
};

// ---- gzip ------------------------------------------------------------------------------------

TEST_F(RobocasaFilesTest, GzipReadsTheWholeContent) {
  // Several of the reader's 64 KiB chunks, in and out.
  std::string xml = "<mujoco model=\"kitchen\">\n";
  std::mt19937 rng(7);
  while (xml.size() < 300000) xml += "  <geom name=\"g" + std::to_string(rng()) + "\"/>\n";
  xml += "</mujoco>\n";
  WriteGzip(P("model.xml.gz"), xml);
  auto got = ReadGzipFile(P("model.xml.gz").string(), xml.size());
  ASSERT_TRUE(got.ok()) << got.status().message();
  EXPECT_EQ(*got, xml);
}

TEST_F(RobocasaFilesTest, GzipEmptyContentAndConcatenatedMembers) {
  WriteGzip(P("empty.gz"), "");
  auto empty = ReadGzipFile(P("empty.gz").string(), 10);
  ASSERT_TRUE(empty.ok()) << empty.status().message();
  EXPECT_EQ(*empty, "");

  // `cat a.gz b.gz` decompresses to both contents, as gunzip reads it.
  WriteGzip(P("a.gz"), "first ");
  WriteGzip(P("b.gz"), "second");
  WriteBytes(P("ab.gz"), ReadBytes(P("a.gz")) + ReadBytes(P("b.gz")));
  auto both = ReadGzipFile(P("ab.gz").string(), 100);
  ASSERT_TRUE(both.ok()) << both.status().message();
  EXPECT_EQ(*both, "first second");
}

TEST_F(RobocasaFilesTest, GzipMaxBytesIsTheBound) {
  const std::string content(5000, 'x');
  WriteGzip(P("m.gz"), content);
  const std::string p = P("m.gz").string();
  auto exact = ReadGzipFile(p, 5000);
  ASSERT_TRUE(exact.ok()) << exact.status().message();
  EXPECT_EQ(exact->size(), 5000u);
  auto over = ReadGzipFile(p, 4999);
  ASSERT_FALSE(over.ok());
  EXPECT_EQ(over.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(over.status().message(), p + ": decompresses to more than 4999 bytes");

  // A gzip bomb (64 MiB of zeros in about 64 KiB) stops at the bound, not after inflating it all.
  gzFile f = gzopen(P("bomb.gz").c_str(), "wb9");
  ASSERT_NE(f, nullptr);
  const std::string zeros(1 << 20, '\0');
  for (int i = 0; i < 64; ++i) ASSERT_EQ(gzwrite(f, zeros.data(), zeros.size()), 1 << 20);
  ASSERT_EQ(gzclose(f), Z_OK);
  auto bomb = ReadGzipFile(P("bomb.gz").string(), 1 << 20);
  ASSERT_FALSE(bomb.ok());
  EXPECT_NE(bomb.status().message().find("more than 1048576 bytes"), std::string::npos);
}

TEST_F(RobocasaFilesTest, GzipBadFiles) {
  const auto error = [&](const std::string& name) {
    const std::string p = P(name).string();
    auto got = ReadGzipFile(p, 1 << 20);
    EXPECT_FALSE(got.ok()) << name;
    if (got.ok()) return std::string();
    EXPECT_EQ(got.status().code(), StatusCode::kInvalidInput) << name;
    EXPECT_EQ(got.status().message().rfind(p + ": ", 0), 0) << got.status().message();
    return got.status().message().substr(p.size() + 2);
  };
  EXPECT_EQ(error("missing.gz"), "no such file");
  fs::create_directory(P("folder.gz"));
  EXPECT_EQ(error("folder.gz"), "not a regular file");
  WriteBytes(P("plain.xml.gz"), "<mujoco/>\n");
  EXPECT_EQ(error("plain.xml.gz"), "not a gzip file");
  WriteBytes(P("zero.gz"), "");
  EXPECT_EQ(error("zero.gz"), "not a gzip file");
  WriteBytes(P("one.gz"), "\x1f");
  EXPECT_EQ(error("one.gz"), "not a gzip file");

  std::string content;
  for (int i = 0; i < 2000; ++i) content += "<body name=\"b" + std::to_string(i) + "\"/>\n";
  WriteGzip(P("good.gz"), content);
  const std::string good = ReadBytes(P("good.gz"));
  WriteBytes(P("half.gz"), good.substr(0, good.size() / 2));
  EXPECT_EQ(error("half.gz"), "truncated gzip file");
  WriteBytes(P("no_trailer.gz"), good.substr(0, good.size() - 4));  // CRC kept, length cut
  EXPECT_EQ(error("no_trailer.gz"), "truncated gzip file");
  WriteBytes(P("header_only.gz"), good.substr(0, 10));
  EXPECT_EQ(error("header_only.gz"), "truncated gzip file");

  std::string flipped = good;
  for (size_t i = 20; i < 40; ++i) flipped[i] = static_cast<char>(flipped[i] ^ 0x5a);
  WriteBytes(P("corrupt.gz"), flipped);
  EXPECT_EQ(error("corrupt.gz").rfind("corrupt gzip data", 0), 0u);
  std::string bad_crc = good;
  bad_crc[bad_crc.size() - 6] = static_cast<char>(bad_crc[bad_crc.size() - 6] ^ 1);
  WriteBytes(P("bad_crc.gz"), bad_crc);
  EXPECT_EQ(error("bad_crc.gz"), "corrupt gzip data (incorrect data check)");
  WriteBytes(P("trailing.gz"), good + "garbage after the stream");
  EXPECT_EQ(error("trailing.gz").rfind("corrupt gzip data", 0), 0u);
}

// ---- npz -------------------------------------------------------------------------------------

TEST_F(RobocasaFilesTest, NpzReadsStoredAndDeflatedMembers) {
  const std::vector<double> states = Ramp(12);
  const std::vector<float> actions = {1.5F, -2.25F, 3, 4, 5, 6};
  for (const bool deflate : {false, true}) {
    const fs::path p = P(deflate ? "c.npz" : "s.npz");
    WriteZip(p,
             {{"actions.npy",
               Npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", Bytes(actions))},
              {"states.npy", Npy(F8Dict("(3, 4)"), Bytes(states))},
              {"v2.npy", Npy(F8Dict("(4, 3)"), Bytes(states), 2)},
              {"v3.npy", Npy(F8Dict("(12, 1)"), Bytes(states), 3)}},
             deflate);
    auto m = ReadNpzMatrix(p.string(), "states", kMaxValues);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->rows, 3u);
    EXPECT_EQ(m->cols, 4u);
    EXPECT_EQ(m->data, states);
    EXPECT_EQ(m->at(2, 1), 3.5);
    auto a = ReadNpzMatrix(p.string(), "actions", kMaxValues);
    ASSERT_TRUE(a.ok()) << a.status().message();
    EXPECT_EQ(a->rows, 2u);
    EXPECT_EQ(a->cols, 3u);
    EXPECT_EQ(a->data, std::vector<double>(actions.begin(), actions.end()));
    for (const char* name : {"v2", "v3"}) {
      auto v = ReadNpzMatrix(p.string(), name, kMaxValues);
      ASSERT_TRUE(v.ok()) << v.status().message();
      EXPECT_EQ(v->data, states);
      EXPECT_EQ(v->rows * v->cols, 12u);
    }
    // max_values is inclusive.
    EXPECT_TRUE(ReadNpzMatrix(p.string(), "states", 12).ok());
  }
}

// Two small files written by numpy 1.24 (np.savez and np.savez_compressed of
// states=np.arange(12.).reshape(3, 4) * 0.5 - 1, actions=np.arange(6, dtype='<f4').reshape(2, 3)):
// zipfile's zip64 local headers and numpy's own header padding.
// 632 bytes
constexpr char kNumpySavez[] =
    "504b030414000000000000002100a2f94482e0000000e00000000a0014007374617465732e6e707901001000"
    "e000000000000000e000000000000000934e554d5059010076007b276465736372273a20273c6638272c2027"
    "666f727472616e5f6f72646572273a2046616c73652c20277368617065273a2028332c2034292c207d202020"
    "2020202020202020202020202020202020202020202020202020202020202020202020202020202020202020"
    "20202020202020202020200a000000000000f0bf000000000000e0bf0000000000000000000000000000e03f"
    "000000000000f03f000000000000f83f00000000000000400000000000000440000000000000084000000000"
    "00000c4000000000000010400000000000001240504b0304140000000000000021004fe9002a980000009800"
    "00000b001400616374696f6e732e6e70790100100098000000000000009800000000000000934e554d505901"
    "0076007b276465736372273a20273c6634272c2027666f727472616e5f6f72646572273a2046616c73652c20"
    "277368617065273a2028322c2033292c207d2020202020202020202020202020202020202020202020202020"
    "20202020202020202020202020202020202020202020202020202020202020200a000000000000803f000000"
    "4000004040000080400000a040504b0102140314000000000000002100a2f94482e0000000e00000000a0000"
    "0000000000000000008001000000007374617465732e6e7079504b01021403140000000000000021004fe900"
    "2a98000000980000000b000000000000000000000080011c010000616374696f6e732e6e7079504b05060000"
    "00000200020071000000f10100000000";
// 446 bytes
constexpr char kNumpySavezCompressed[] =
    "504b030414000000080000002100a2f9448269000000e00000000a0014007374617465732e6e707901001000"
    "e00000000000000069000000000000009bec17ea1b10c9c850c650ad9e925a9c5ca46ea5a06e9366a1aea3a0"
    "9e965f54529498179f5f94920a12774bcc294e058a17672416a402f91ac63a0a269a3a0ab50a64032e0630f8"
    "b01f423f80d230f0c01e2a0fa57f4069060708c502a539a0340f941680d2420e00504b030414000000080000"
    "0021004fe9002a55000000980000000b001400616374696f6e732e6e70790100100098000000000000005500"
    "0000000000009bec17ea1b10c9c850c650ad9e925a9c5ca46ea5a06e9366a2aea3a09e965f54529498179f5f"
    "94920a12774bcc294e058a17672416a402f91a463a0ac69a3a0ab50a64032e063068b007120e4004c40d40bc"
    "c00100504b0102140314000000080000002100a2f9448269000000e00000000a000000000000000000000080"
    "01000000007374617465732e6e7079504b01021403140000000800000021004fe9002a55000000980000000b"
    "00000000000000000000008001a5000000616374696f6e732e6e7079504b0506000000000200020071000000"
    "370100000000";

TEST_F(RobocasaFilesTest, NpzReadsFilesNumpyWrote) {
  for (const char* hex : {kNumpySavez, kNumpySavezCompressed}) {
    const fs::path p = P("numpy.npz");
    WriteBytes(p, FromHex(hex));
    auto m = ReadNpzMatrix(p.string(), "states", kMaxValues);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(m->rows, 3u);
    EXPECT_EQ(m->cols, 4u);
    EXPECT_EQ(m->data, Ramp(12));
    auto a = ReadNpzMatrix(p.string(), "actions", kMaxValues);
    ASSERT_TRUE(a.ok()) << a.status().message();
    EXPECT_EQ(a->rows, 2u);
    EXPECT_EQ(a->data, (std::vector<double>{0, 1, 2, 3, 4, 5}));
  }
}

TEST_F(RobocasaFilesTest, NpzHeaderSpellings) {
  const std::string data = Bytes(Ramp(6));
  // Key order, quotes, spacing, no trailing comma, Python 2's long literals, a list shape.
  for (const std::string dict : {
           "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }",
           "{'shape': (2, 3), 'fortran_order': False, 'descr': '<f8'}",
           R"({"descr":"<f8","fortran_order":False,"shape":(2,3)})",
           "{ 'descr' : '<f8' , 'fortran_order' : False , 'shape' : ( 2 , 3 , ) }",
           "{'descr': '<f8', 'fortran_order': False, 'shape': (2L, 3L), }",
           "{'descr': '<f8', 'fortran_order': False, 'shape': [2, 3], }",
       }) {
    auto m = ReadNpzMatrix(StatesNpz(Npy(dict, data)), "states", kMaxValues);
    ASSERT_TRUE(m.ok()) << dict << ": " << m.status().message();
    EXPECT_EQ(m->rows, 2u) << dict;
    EXPECT_EQ(m->cols, 3u) << dict;
    EXPECT_EQ(m->data, Ramp(6)) << dict;
  }
  auto empty = ReadNpzMatrix(StatesNpz(Npy(F8Dict("(0, 5)"), "")), "states", kMaxValues);
  ASSERT_TRUE(empty.ok()) << empty.status().message();
  EXPECT_EQ(empty->rows, 0u);
  EXPECT_EQ(empty->cols, 5u);
  EXPECT_TRUE(empty->data.empty());
}

TEST_F(RobocasaFilesTest, NpzMissingMemberListsTheOthers) {
  const std::string npy = Npy(F8Dict("(1, 1)"), Bytes(Ramp(1)));
  WriteZip(P("ab.npz"), {{"a.npy", npy}, {"b.npy", npy}}, true);
  const std::string p = P("ab.npz").string();
  auto m = ReadNpzMatrix(p, "states", kMaxValues);
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(m.status().message(), p + ": no array 'states' (holds: a, b)");

  std::vector<std::pair<std::string, std::string>> many;
  many.reserve(40);
  for (int i = 0; i < 40; ++i) many.emplace_back("m" + std::to_string(i) + ".npy", npy);
  WriteZip(P("many.npz"), many, false);
  auto m40 = ReadNpzMatrix(P("many.npz").string(), "states", kMaxValues);
  ASSERT_FALSE(m40.ok());
  EXPECT_NE(m40.status().message().find("m31, and 8 more)"), std::string::npos)
      << m40.status().message();

  WriteZip(P("empty.npz"), {}, false);
  auto none = ReadNpzMatrix(P("empty.npz").string(), "states", kMaxValues);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message(),
            P("empty.npz").string() + ": no array 'states' (holds: nothing)");
}

TEST_F(RobocasaFilesTest, NpzWrongArrays) {
  EXPECT_EQ(NpzError(Npy("{'descr': '<i8', 'fortran_order': False, 'shape': (3, 4), }",
                         std::string(96, '\0'))),
            ": states.npy: dtype '<i8', expected float64 ('<f8')");
  EXPECT_EQ(NpzError(Npy("{'descr': '>f8', 'fortran_order': False, 'shape': (3, 4), }",
                         std::string(96, '\0'))),
            ": states.npy: dtype '>f8', expected float64 ('<f8')");
  EXPECT_EQ(NpzError(Npy("{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (3,), }",
                         std::string(24, '\0'))),
            ": states.npy: dtype is not a plain type (a structured array?), expected float64 "
            "('<f8')");
  EXPECT_EQ(NpzError(Npy(F8Dict("(3,)"), Bytes(Ramp(3)))),
            ": states.npy: shape (3,), expected 2-D");
  EXPECT_EQ(NpzError(Npy(F8Dict("()"), Bytes(Ramp(1)))), ": states.npy: shape (), expected 2-D");
  EXPECT_EQ(NpzError(Npy(F8Dict("(2, 3, 2)"), Bytes(Ramp(12)))),
            ": states.npy: shape (2, 3, 2), expected 2-D");
  EXPECT_EQ(
      NpzError(Npy("{'descr': '<f8', 'fortran_order': True, 'shape': (3, 4), }", Bytes(Ramp(12)))),
      ": states.npy: fortran_order True (column-major), expected False");
}

TEST_F(RobocasaFilesTest, NpzSizesAreBounded) {
  EXPECT_EQ(NpzError(Npy(F8Dict("(4611686018427387904, 4)"), "")),
            ": states.npy: shape (4611686018427387904, 4) overflows 64 bits");
  EXPECT_EQ(NpzError(Npy(F8Dict("(99999999999999999999999, 1)"), "")),
            ": states.npy: shape has a size over 64 bits");
  EXPECT_EQ(NpzError(Npy(F8Dict("(-3, 4)"), "")), ": states.npy: shape has a negative size");
  EXPECT_EQ(NpzError(Npy(F8Dict("(1000, 1000)"), ""), 100),
            ": states.npy: shape (1000, 1000) holds 1000000 values, more than the 100 allowed");
  // A header length field claiming 1 MiB.
  std::string long_header = Npy(F8Dict("(1, 1)"), Bytes(Ramp(1)), 2);
  long_header[8] = 0;
  long_header[9] = 0;
  long_header[10] = 0x10;
  long_header[11] = 0;
  EXPECT_EQ(NpzError(long_header),
            ": states.npy: .npy header too long (1048576 bytes, at most "
            "65536)");
}

TEST_F(RobocasaFilesTest, NpzDataMustMatchTheShape) {
  const std::string short_data = Npy(F8Dict("(3, 4)"), Bytes(Ramp(5)));
  EXPECT_EQ(NpzError(short_data), ": states.npy: holds " + std::to_string(short_data.size()) +
                                      " bytes, its header's shape 3x4 needs " +
                                      std::to_string(short_data.size() + 56) + " (truncated)");
  const std::string long_data = Npy(F8Dict("(1, 4)"), Bytes(Ramp(5)));
  EXPECT_EQ(NpzError(long_data), ": states.npy: holds " + std::to_string(long_data.size()) +
                                     " bytes, its header's shape 1x4 needs " +
                                     std::to_string(long_data.size() - 8));
  EXPECT_EQ(NpzError(Npy(F8Dict("(3, 4)"), "").substr(0, 40)),
            ": states.npy: truncated .npy header");
  EXPECT_EQ(NpzError("\x93NUMPY"), ": states.npy: not an .npy array (no \\x93NUMPY magic)");
  EXPECT_EQ(NpzError("PK not numpy at all"),
            ": states.npy: not an .npy array (no \\x93NUMPY magic)");
  std::string v9 = Npy(F8Dict("(1, 1)"), Bytes(Ramp(1)));
  v9[6] = 9;
  EXPECT_EQ(NpzError(v9), ": states.npy: .npy format version 9, expected 1, 2 or 3");
}

TEST_F(RobocasaFilesTest, NpzGarbageHeaders) {
  const std::string data = Bytes(Ramp(12));
  const std::vector<std::pair<std::string, std::string>> cases = {
      // Offset 54 is the end of the header, padded with spaces to 64 bytes with the prefix.
      {"", "header: expected '{' at offset 54"},
      {"{", "header: unexpected end at offset 54"},
      {"{'descr': '<f8'", "header: expected ',' or '}' at offset 54"},
      {"{'descr': '<f8", "header: unterminated string at offset 54"},
      {"{'descr': '<f8', 'fortran_order': Nope}", "header: unexpected character at offset 34"},
      {"[1, 2]", "header: expected '{' at offset 0"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4)} extra",
       "header: text after the dict at offset 58"},
      {"{3: 4}", "header: dict key is not a string at offset 2"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), 'x': 1}",
       "header has an unknown key 'x'"},
      {"{'descr': '<f8', 'descr': '<f8', 'fortran_order': False, 'shape': (3, 4)}",
       "header has key 'descr' twice"},
      {"{'descr': '<f8', 'shape': (3, 4)}", "header lacks 'fortran_order'"},
      {"{'descr': '<f8', 'fortran_order': 0, 'shape': (3, 4)}",
       "fortran_order is not True or False"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': 12}", "shape is not a tuple"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (3, '4')}", "shape holds a non-integer"},
      {"{'descr': '<f8', 'fortran_order': False, 'shape': " + std::string(40, '(') + "}",
       "header: nesting too deep at offset 66"},
  };
  for (const auto& [dict, want] : cases) {
    EXPECT_EQ(NpzError(Npy(dict, data)), ": states.npy: " + want) << dict;
  }

  // Random edits of a good header end in an error or a matrix, never a crash or a hang.
  const std::string good = Npy(F8Dict("(3, 4)"), data);
  std::mt19937 rng(42);
  for (int i = 0; i < 300; ++i) {
    std::string npy = good;
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits; ++e) {
      npy[8 + rng() % (npy.size() - data.size() - 8)] = static_cast<char>(rng());
    }
    auto m = ReadNpzMatrix(StatesNpz(npy, i % 2 == 1), "states", kMaxValues);
    if (m.ok()) {
      EXPECT_EQ(m->rows * m->cols, m->data.size());
    }
  }
}

TEST_F(RobocasaFilesTest, NpzBadFiles) {
  const auto error = [&](const fs::path& path) {
    const std::string p = path.string();
    auto m = ReadNpzMatrix(p, "states", kMaxValues);
    EXPECT_FALSE(m.ok()) << p;
    if (m.ok()) return std::string();
    EXPECT_EQ(m.status().code(), StatusCode::kInvalidInput);
    EXPECT_EQ(m.status().message().rfind(p + ": ", 0), 0) << m.status().message();
    return m.status().message().substr(p.size() + 2);
  };
  EXPECT_EQ(error(P("missing.npz")), "no such file");
  WriteBytes(P("text.npz"), "states = [1, 2, 3]\n");
  EXPECT_EQ(error(P("text.npz")), "not a zip file (.npz), or truncated");
  WriteGzip(P("gzip.npz"), "not a zip");
  EXPECT_EQ(error(P("gzip.npz")), "not a zip file (.npz), or truncated");

  const std::string good_path = StatesNpz(Npy(F8Dict("(64, 4)"), Bytes(Ramp(256))));
  const std::string good = ReadBytes(good_path);
  WriteBytes(P("half.npz"), good.substr(0, good.size() / 2));
  EXPECT_EQ(error(P("half.npz")), "not a zip file (.npz), or truncated");

  // A changed byte in the stored data: the member's CRC no longer matches.
  const double marker = 0.5 * 100 - 1;
  std::string needle(reinterpret_cast<const char*>(&marker), sizeof(marker));
  std::string corrupt = good;
  const size_t at = corrupt.find(needle);
  ASSERT_NE(at, std::string::npos);
  corrupt[at + 3] = static_cast<char>(corrupt[at + 3] ^ 0x10);
  WriteBytes(P("crc.npz"), corrupt);
  EXPECT_EQ(error(P("crc.npz")), "states.npy: CRC mismatch (corrupt data)");

  // Deflated data damaged mid-stream.
  WriteZip(P("deflated.npz"), {{"states.npy", Npy(F8Dict("(64, 4)"), Bytes(Ramp(256)))}}, true);
  std::string deflated = ReadBytes(P("deflated.npz"));
  for (size_t i = 120; i < 200; ++i) deflated[i] = static_cast<char>(deflated[i] ^ 0xa5);
  WriteBytes(P("bad_deflate.npz"), deflated);
  EXPECT_EQ(error(P("bad_deflate.npz")).rfind("states.npy: ", 0), 0u);
}

// ---- mp4 -------------------------------------------------------------------------------------

constexpr int kW = 64;
constexpr int kH = 48;
constexpr int kFrames = 12;

// A smooth pattern that moves with the frame: what H.264 keeps well.
uint8_t Pattern(int f, int y, int x, int c) {
  const double v = 128 + 90 * std::sin(0.08 * (x + 2 * f) + 0.6 * c) * std::cos(0.07 * y);
  return static_cast<uint8_t>(std::lround(v));
}

void WriteTestVideo(const fs::path& p, int frames) {
  lerobot_export::Mp4Options o;
  o.width = kW;
  o.height = kH;
  o.fps = 20;
  auto w = lerobot_export::Mp4Writer::Create(p, o);
  ASSERT_TRUE(w.ok()) << w.status().message();
  std::vector<uint8_t> rgb(size_t{kW} * kH * 3);
  for (int f = 0; f < frames; ++f) {
    for (int y = 0; y < kH; ++y) {
      for (int x = 0; x < kW; ++x) {
        for (int c = 0; c < 3; ++c)
          rgb[(static_cast<size_t>(y) * kW + x) * 3 + c] = Pattern(f, y, x, c);
      }
    }
    ASSERT_TRUE((*w)->AddFrame(rgb.data()).ok());
  }
  ASSERT_TRUE((*w)->Finish().ok());
}

TEST_F(RobocasaFilesTest, Mp4DecodesWhatMp4WriterWrote) {
  WriteTestVideo(P("cam.mp4"), kFrames);
  auto v = lerobot_export::DecodeVideoRgb(P("cam.mp4"), 1000, 1 << 20);
  ASSERT_TRUE(v.ok()) << v.status().message();
  EXPECT_EQ(v->frames, kFrames);
  EXPECT_EQ(v->width, kW);
  EXPECT_EQ(v->height, kH);
  EXPECT_NEAR(v->fps, 20, 1e-6);
  ASSERT_EQ(v->rgb.size(), size_t{kFrames} * kW * kH * 3);
  for (int f = 0; f < kFrames; ++f) {
    double se = 0;
    for (int y = 0; y < kH; ++y) {
      for (int x = 0; x < kW; ++x) {
        for (int c = 0; c < 3; ++c) {
          const double d =
              v->rgb[((static_cast<size_t>(f) * kH + y) * kW + x) * 3 + c] - Pattern(f, y, x, c);
          se += d * d;
        }
      }
    }
    const double mse = se / (kW * kH * 3);
    const double psnr = mse == 0 ? 99 : 10 * std::log10(255.0 * 255.0 / mse);
    EXPECT_GT(psnr, 30) << "frame " << f;
  }
  // The bounds are inclusive.
  EXPECT_TRUE(lerobot_export::DecodeVideoRgb(P("cam.mp4"), kFrames, int64_t{kW} * kH).ok());
}

TEST_F(RobocasaFilesTest, Mp4Bounds) {
  WriteTestVideo(P("cam.mp4"), kFrames);
  const std::string p = P("cam.mp4").string();
  auto frames = lerobot_export::DecodeVideoRgb(p, 5, 1 << 20);
  ASSERT_FALSE(frames.ok());
  EXPECT_EQ(frames.status().code(), StatusCode::kInvalidInput);
  EXPECT_EQ(frames.status().message(), p + ": more than 5 frames");
  auto pixels = lerobot_export::DecodeVideoRgb(p, 1000, 100);
  ASSERT_FALSE(pixels.ok());
  EXPECT_EQ(pixels.status().message(),
            p + ": frame size 64x48 is over the limit of 100 pixels (and 16384 a side)");
}

TEST_F(RobocasaFilesTest, Mp4BadFiles) {
  const auto decode = [&](const std::string& name) {
    return lerobot_export::DecodeVideoRgb(P(name), 1000, 1 << 20);
  };
  const auto error = [&](const std::string& name) {
    auto v = decode(name);
    EXPECT_FALSE(v.ok()) << name;
    if (v.ok()) return std::string();
    EXPECT_EQ(v.status().code(), StatusCode::kInvalidInput);
    const std::string p = P(name).string();
    EXPECT_EQ(v.status().message().rfind(p + ": ", 0), 0) << v.status().message();
    return v.status().message().substr(p.size() + 2);
  };
  EXPECT_EQ(error("missing.mp4"), "no such file");
  WriteBytes(P("empty.mp4"), "");
  EXPECT_EQ(error("empty.mp4").rfind("not a video file, or corrupt", 0), 0u);
  std::mt19937 rng(3);
  std::string garbage(8192, '\0');
  for (char& c : garbage) c = static_cast<char>(rng());
  WriteBytes(P("garbage.mp4"), garbage);
  EXPECT_NE(error("garbage.mp4"), "");
  WriteGzip(P("gzip.mp4"), "not a video");
  EXPECT_NE(error("gzip.mp4"), "");

  // The first half of a good file (its index, written last, is gone), and other cuts: an error
  // naming the file, or fewer frames.
  WriteTestVideo(P("good.mp4"), kFrames);
  const std::string good = ReadBytes(P("good.mp4"));
  for (const size_t cut : {good.size() / 2, good.size() - 1, size_t{64}, size_t{2000}}) {
    WriteBytes(P("cut.mp4"), good.substr(0, cut));
    auto v = decode("cut.mp4");
    if (v.ok()) {
      EXPECT_LE(v->frames, kFrames) << cut;
      EXPECT_EQ(v->rgb.size(), static_cast<size_t>(v->frames) * kW * kH * 3) << cut;
    } else {
      EXPECT_EQ(v.status().message().rfind(P("cut.mp4").string() + ": ", 0), 0)
          << v.status().message();
    }
  }

  // Damaged bytes inside the good file: no crash, and a sane outcome.
  for (int i = 0; i < 20; ++i) {
    std::string damaged = good;
    for (int e = 0; e < 8; ++e) damaged[rng() % damaged.size()] = static_cast<char>(rng());
    WriteBytes(P("damaged.mp4"), damaged);
    auto v = decode("damaged.mp4");
    if (v.ok()) {
      EXPECT_EQ(v->rgb.size(), static_cast<size_t>(v->frames) * v->width * v->height * 3);
    }
  }
}

}  // namespace
}  // namespace giftprep::replay

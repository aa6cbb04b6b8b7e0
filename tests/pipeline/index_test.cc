// The workspace index file: a round trip, and every kind of bad file (missing, truncated, extended,
// foreign, wrong version, failed checksum, lying counts and lengths, random damage) read as an
// empty index, never a crash and never a wrong entry.
#include "pipeline/index.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>

#include "pipeline/hash.h"
#include "tests/support/process.h"

namespace giftprep {
namespace {

namespace fs = std::filesystem;

IndexEntry SampleEntry(const std::string& id, int salt) {
  IndexEntry e;
  e.episode = id;
  e.record = {true, 100u + static_cast<uint64_t>(salt), 1765660000123456789LL + salt, 42};
  e.has_source = salt % 2 == 0;
  if (e.has_source) e.source = {"/data/" + id + ".txt", {true, 7, 8, 9}, HashBytes("d0" + id)};
  for (int s = 0; s < 3; ++s) {
    IndexStage st;
    st.name = "stage" + std::to_string(s);
    st.ok = s != 1;
    st.fingerprint = HashBytes(id + st.name);
    st.output_digest = HashBytes(st.fingerprint);
    st.outputs.push_back({st.name + "/" + id + "/out.txt", {true, 10, 11, 12}, HashBytes("od")});
    if (s == 2) st.inputs.push_back({"assets/x.bin", {true, 1, 2, 3}, HashBytes("id")});
    e.stages.push_back(std::move(st));
  }
  return e;
}

void ExpectSame(const IndexEntry& a, const IndexEntry& b) {
  EXPECT_EQ(a.episode, b.episode);
  EXPECT_TRUE(a.record.SameIdentity(b.record));
  EXPECT_EQ(a.has_source, b.has_source);
  if (a.has_source) {
    EXPECT_EQ(a.source.path, b.source.path);
    EXPECT_TRUE(a.source.stat.SameIdentity(b.source.stat));
    EXPECT_EQ(a.source.digest, b.source.digest);
  }
  ASSERT_EQ(a.stages.size(), b.stages.size());
  for (size_t i = 0; i < a.stages.size(); ++i) {
    const IndexStage& x = a.stages[i];
    const IndexStage& y = b.stages[i];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.ok, y.ok);
    EXPECT_EQ(x.fingerprint, y.fingerprint);
    EXPECT_EQ(x.output_digest, y.output_digest);
    ASSERT_EQ(x.outputs.size(), y.outputs.size());
    ASSERT_EQ(x.inputs.size(), y.inputs.size());
    for (size_t k = 0; k < x.outputs.size(); ++k) {
      EXPECT_EQ(x.outputs[k].path, y.outputs[k].path);
      EXPECT_TRUE(x.outputs[k].stat.SameIdentity(y.outputs[k].stat));
      EXPECT_EQ(x.outputs[k].digest, y.outputs[k].digest);
    }
    for (size_t k = 0; k < x.inputs.size(); ++k) {
      EXPECT_EQ(x.inputs[k].path, y.inputs[k].path);
      EXPECT_EQ(x.inputs[k].digest, y.inputs[k].digest);
    }
  }
}

class IndexTest : public ::testing::Test {
 protected:
  fs::path Path() const { return dir_.path() / "index.bin"; }

  std::string WriteSample(int n) {
    IndexWriter w;
    for (int i = 0; i < n; ++i) EXPECT_TRUE(w.Add(SampleEntry("demos/ep_" + std::to_string(i), i)));
    EXPECT_TRUE(w.Write(Path(), dir_.path()).ok());
    return testing::ReadText(Path());
  }

  // Loads bytes as an index; returns the number of entries and the reason when empty.
  size_t LoadBytes(const std::string& bytes, std::string* why = nullptr) {
    testing::WriteText(Path(), bytes);
    std::string reason;
    IndexReader r = IndexReader::Load(Path(), &reason);
    if (why) *why = reason;
    // Whatever was accepted decodes or is refused entry by entry, without crashing.
    for (int i = 0; i < 50; ++i) r.Find("demos/ep_" + std::to_string(i));
    return r.size();
  }

  testing::TempDir dir_;
};

TEST_F(IndexTest, RoundTrip) {
  WriteSample(20);
  std::string why;
  IndexReader r = IndexReader::Load(Path(), &why);
  ASSERT_EQ(r.size(), 20u) << why;
  for (int i = 0; i < 20; ++i) {
    const std::string id = "demos/ep_" + std::to_string(i);
    auto e = r.Find(id);
    ASSERT_TRUE(e.has_value()) << id;
    ExpectSame(*e, SampleEntry(id, i));
  }
  EXPECT_FALSE(r.Find("demos/ep_99").has_value());
  EXPECT_TRUE(r.Raw("demos/ep_99").empty());
}

TEST_F(IndexTest, RawEntriesCopyUnchanged) {
  WriteSample(5);
  IndexReader r = IndexReader::Load(Path());
  IndexWriter w;
  for (int i = 4; i >= 0; --i) w.AddRaw(r.Raw("demos/ep_" + std::to_string(i)));
  ASSERT_TRUE(w.Write(Path(), dir_.path()).ok());
  IndexReader again = IndexReader::Load(Path());
  ASSERT_EQ(again.size(), 5u);
  ExpectSame(*again.Find("demos/ep_3"), SampleEntry("demos/ep_3", 3));
}

TEST_F(IndexTest, EntryFromRecordCarriesTheRecordedFingerprint) {
  EpisodeRecord rec;
  rec.episode = "demos/ep_0";
  rec.source = {"/d/ep_0.txt", {true, 1, 2, 3}, "src"};
  StageRecord st;
  st.parts.stage = "alpha";
  st.parts.code_version = 2;
  st.parts.config["alpha.factor"] = "3";
  st.parts.inputs["assets/a"] = {"assets/a", {true, 4, 5, 6}, "in"};
  st.fingerprint = "whatever the file says";
  st.outputs.push_back({"alpha/demos/ep_0/out.txt", {true, 7, 8, 9}, "out"});
  st.output_digest = OutputDigest(st.outputs);
  rec.stages["alpha"] = st;
  const IndexEntry e = IndexEntryFromRecord(rec, {true, 10, 11, 12});
  ASSERT_EQ(e.stages.size(), 1u);
  // What the record path compares is the parts, so the index keeps their fingerprint.
  EXPECT_EQ(e.stages[0].fingerprint, st.parts.Fingerprint());
  ASSERT_EQ(e.stages[0].inputs.size(), 1u);
  EXPECT_EQ(e.stages[0].inputs[0].path, "assets/a");
  EXPECT_TRUE(e.has_source);
}

TEST_F(IndexTest, MissingEmptyAndForeignFilesGiveAnEmptyIndex) {
  std::string why;
  EXPECT_TRUE(IndexReader::Load(Path(), &why).empty());
  EXPECT_EQ(why, "no index");
  EXPECT_EQ(LoadBytes("", &why), 0u);
  EXPECT_EQ(LoadBytes(std::string(200, 'x'), &why), 0u);
  EXPECT_EQ(why, "not an index file");
  EXPECT_EQ(LoadBytes("{\"schema\": \"giftprep.manifest/1\"}", &why), 0u);
}

TEST_F(IndexTest, TruncatedOrExtendedFilesAreRefused) {
  const std::string good = WriteSample(10);
  std::string why;
  for (size_t cut :
       {size_t{0}, size_t{7}, size_t{20}, size_t{56}, good.size() / 2, good.size() - 1}) {
    EXPECT_EQ(LoadBytes(good.substr(0, cut), &why), 0u) << cut;
  }
  EXPECT_EQ(LoadBytes(good + "tail", &why), 0u);
  EXPECT_EQ(why, "index truncated or extended");
  EXPECT_EQ(LoadBytes(good, &why), 10u) << why;
}

TEST_F(IndexTest, WrongVersionIsRefused) {
  std::string bytes = WriteSample(3);
  const uint32_t version = kIndexVersion + 1;
  std::memcpy(bytes.data() + 8, &version, sizeof(version));
  std::string why;
  EXPECT_EQ(LoadBytes(bytes, &why), 0u);
  EXPECT_EQ(why, "index version 3, expected 2");
}

TEST_F(IndexTest, FailedChecksumIsRefused) {
  std::string bytes = WriteSample(3);
  bytes[bytes.size() - 3] ^= 0x40;
  std::string why;
  EXPECT_EQ(LoadBytes(bytes, &why), 0u);
  EXPECT_EQ(why, "index checksum mismatch");
}

// A file with a valid checksum whose counts and lengths lie (a writer bug, or made by hand).
TEST_F(IndexTest, LyingCountsAndLengthsAreRefusedDespiteTheChecksum) {
  auto with_payload = [](uint32_t count, const std::string& payload) {
    std::string out = "GPINDEX\n";
    auto put = [&](auto v) { out.append(reinterpret_cast<const char*>(&v), sizeof(v)); };
    put(kIndexVersion);
    put(count);
    put(static_cast<uint64_t>(payload.size()));
    return out + HashBytes(payload) + payload;
  };
  std::string why;
  EXPECT_EQ(LoadBytes(with_payload(1000000, ""), &why), 0u);
  EXPECT_EQ(why, "index entries malformed");
  // A length that never ends (every byte has its continuation bit), and one of 2^32.
  EXPECT_EQ(LoadBytes(with_payload(1, std::string(12, '\xff') + "abc"), &why), 0u);
  EXPECT_EQ(LoadBytes(with_payload(1,
                                   "\x80\x80\x80\x80\x10"
                                   "abc"),
                      &why),
            0u);
  // An entry whose body claims a billion stages: listed, but refused when decoded.
  const std::string id = "demos/ep_0";
  std::string body = static_cast<char>(id.size()) + id;
  body += std::string(24, '\0');   // the record's identity
  body += '\0';                    // no source
  body += "\x80\x94\xeb\xdc\x03";  // 1,000,000,000 stages, as a varint
  const std::string entry = static_cast<char>(body.size()) + body;
  EXPECT_EQ(LoadBytes(with_payload(1, entry), &why), 1u) << why;
  testing::WriteText(Path(), with_payload(1, entry));
  EXPECT_FALSE(IndexReader::Load(Path()).Find(id).has_value());
  EXPECT_FALSE(DecodeIndexEntry(std::string(8, '\xff')).has_value());
}

// Digests are stored as their 16 bytes; an entry with one of another form (a record edited by
// hand) is not indexed, so its episode is judged from the record.
TEST_F(IndexTest, AnEntryWithADigestThatIsNotHexIsNotIndexed) {
  IndexWriter w;
  IndexEntry odd = SampleEntry("demos/ep_0", 0);
  odd.stages[0].outputs[0].digest = "not-a-digest";
  EXPECT_FALSE(w.Add(odd));
  odd.stages[0].outputs[0].digest = std::string(32, 'A');  // upper case: not what HashBytes makes
  EXPECT_FALSE(w.Add(odd));
  EXPECT_TRUE(w.Add(SampleEntry("demos/ep_1", 1)));
  ASSERT_TRUE(w.Write(Path(), dir_.path()).ok());
  const IndexReader r = IndexReader::Load(Path());
  EXPECT_EQ(r.size(), 1u);
  EXPECT_FALSE(r.Find("demos/ep_0").has_value());
  ASSERT_TRUE(r.Find("demos/ep_1").has_value());
  ExpectSame(*r.Find("demos/ep_1"), SampleEntry("demos/ep_1", 1));
}

TEST_F(IndexTest, RandomDamageNeverCrashesOrMisreads) {
  const std::string good = WriteSample(12);
  std::mt19937 rng(7);
  for (int trial = 0; trial < 300; ++trial) {
    std::string bytes = good;
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int k = 0; k < flips; ++k)
      bytes[rng() % bytes.size()] ^= static_cast<char>(1 + rng() % 255);
    if (trial % 3 == 0) bytes.resize(rng() % bytes.size());
    if (bytes == good) continue;
    EXPECT_EQ(LoadBytes(bytes), 0u) << "trial " << trial;
  }
}

}  // namespace
}  // namespace giftprep

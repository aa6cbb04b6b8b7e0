// Crash safety of `make`: outputs are staged and renamed into place, a batch of finished episodes
// is made durable by one sync and only then are their manifest records written, and the
// workspace index is rewritten at the end; so a `make` killed at any moment leaves work stale,
// never falsely fresh, and the next `make` repairs everything to what a clean build produces.
//
// The test kills `giftprep-testcli make -j 2` with SIGKILL at random moments (fixed seed), over
// first builds and over rebuilds after a config change, sometimes twice before recovering, and
// checks after every kill (the commit batch is 1, 3 or 7 episodes, so kills land between batches;
// one kill in four then puts back an index from an earlier state or a truncated one, as a crash
// might leave it):
//   * every index entry whose record file is still the one it was made from agrees with it;
//   * every manifest record parses and is consistent with itself (fingerprint, output digest) and
//     with the output on disk when that output still carries the recorded digest; an output the
//     killed run already replaced (renamed over, record not yet written) must not be called fresh;
//   * `status --json` works, reports no failures, and every item it calls fresh has exactly the
//     output the stage would write now (recomputed from the test stages' formula);
// and after the recovering `make`: exit 0, nothing that status called fresh was rebuilt, every
// item fresh, and the output tree equals a clean build's, with no stray files.
#include <gtest/gtest.h>
#include <sys/types.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "pipeline/hash.h"
#include "pipeline/index.h"
#include "pipeline/manifest.h"
#include "tests/support/process.h"

namespace {

namespace fs = std::filesystem;
namespace gt = giftprep::testing;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr int kEpisodes = 30;
constexpr char kSleepMs[] = "3";  // per stage run, while a make is to be killed
const std::vector<std::string> kChain = {"alpha", "beta", "gamma"};

struct Config {
  int factor;           // alpha.factor (default 3)
  int offset;           // beta.offset (default 0)
  bool written = true;  // false: keys left out, defaults apply
  std::string Tail() const {
    if (!written) return "";
    return "alpha:\n  factor: " + std::to_string(factor) +
           "\nbeta:\n  offset: " + std::to_string(offset) + "\n";
  }
  std::string Value(const std::string& stage) const {
    return stage == "alpha" ? std::to_string(factor) : std::to_string(offset);
  }
};

// Defaults; alpha changes (everything rebuilds); beta only (alpha stays fresh).
const std::vector<Config> kConfigs = {{3, 0, false}, {4, 0}, {4, 2}, {3, 5}};

std::string EpisodeId(int i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "demos/ep_%02d", i);
  return buf;
}

std::string Upstream(const std::string& stage) {
  if (stage == "beta") return "alpha";
  if (stage == "gamma") return "beta";
  return "";
}

std::string ConfigKey(const std::string& stage) {
  if (stage == "alpha") return "alpha.factor";
  if (stage == "beta") return "beta.offset";
  return "";
}

// The line a chain stage writes (tests/support/test_stages.cc), `value` its config value as JSON.
std::string ExpectedLine(const std::string& stage, const std::string& value,
                         const std::string& in) {
  std::string line = stage + " v1";
  if (!ConfigKey(stage).empty()) line += " " + ConfigKey(stage) + "=" + value;
  return line + " in=" + in + "\n";
}

// The "in=" digest of a chain stage's line, or "" if the line is malformed.
std::string InDigest(const std::string& content) {
  const size_t at = content.rfind(" in=");
  if (at == std::string::npos || content.empty() || content.back() != '\n') return "";
  return content.substr(at + 4, content.size() - at - 5);
}

std::string Digest(const fs::path& p) {
  auto d = giftprep::HashFile(p);
  return d.ok() ? *d : "";
}

std::string OutPath(const std::string& stage, const std::string& id) {
  return stage + "/" + id + "/out.txt";
}

std::string Cli() { return gt::BinaryPath("giftprep-testcli").string(); }

// Every regular file under `root`, dot-names included, relative.
std::set<std::string> AllFiles(const fs::path& root) {
  std::set<std::string> out;
  std::error_code ec;
  if (!fs::exists(root, ec)) return out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_directory()) out.insert(fs::relative(e.path(), root).generic_string());
  }
  return out;
}

// Items a run log reports as built so far.
int CountRuns(const std::string& log) {
  int n = 0;
  const std::string run = R"("decision":"run")";
  for (size_t at = log.find(run); at != std::string::npos; at = log.find(run, at + 1)) {
    ++n;
  }
  return n;
}

std::string State(const json& item) { return item.at("state").get<std::string>(); }

std::vector<json> ReadJsonLines(const std::string& text) {
  std::vector<json> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty()) out.push_back(json::parse(line));
  }
  return out;
}

class CrashSafetyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(Cli())) << Cli() << " is missing (run through ctest)";
    ws_ = root_.path() / "ws";
    ASSERT_NO_FATAL_FAILURE(CreateWorkspace(ws_));
  }

  // Source files and `giftprep init`; the config tail is appended per trial.
  void CreateWorkspace(const fs::path& dir) {
    for (int i = 0; i < kEpisodes; ++i) {
      std::string text = "crash-test episode " + std::to_string(i) + "\n";
      for (int k = 0; k < i % 7; ++k) text += "payload line " + std::to_string(k * i) + "\n";
      gt::WriteText(dir / "data" / (EpisodeId(i).substr(6) + ".txt"), text);
    }
    auto r =
        gt::RunCommand({Cli(), "init", dir.string(), "--source", "data", "--pattern", "*.txt"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    if (init_text_.empty()) init_text_ = gt::ReadText(dir / "giftprep.yaml");
    ASSERT_FALSE(init_text_.empty());
  }

  // `init` ends with the `make:` section, so the batch size is appended to it.
  void SetConfig(const fs::path& dir, const Config& c, int commit_batch = 3) {
    gt::WriteText(dir / "giftprep.yaml",
                  init_text_ + "  commit_batch: " + std::to_string(commit_batch) + "\n" + c.Tail());
  }

  // Entries of the index whose record file has not changed since must say what the record says.
  // Returns how many such entries there are.
  int CheckIndex(const std::string& when) {
    const fs::path manifest = ws_ / ".giftprep" / "manifest";
    giftprep::IndexReader index = giftprep::IndexReader::Load(ws_ / ".giftprep" / "index.bin");
    int trusted = 0;
    for (int i = 0; i < kEpisodes; ++i) {
      const std::string id = EpisodeId(i);
      auto entry = index.Find(id);
      if (!entry) continue;
      giftprep::FileStat identity;
      auto loaded = giftprep::LoadEpisodeRecord(manifest, id, &identity);
      if (!loaded.ok() || !loaded->has_value() || !identity.SameIdentity(entry->record)) continue;
      ++trusted;
      const giftprep::EpisodeRecord& rec = **loaded;
      EXPECT_EQ(entry->stages.size(), rec.stages.size()) << when << ": index entry of " << id;
      for (const auto& st : entry->stages) {
        auto it = rec.stages.find(st.name);
        if (it == rec.stages.end()) {
          ADD_FAILURE() << when << ": index has " << st.name << " " << id << ", record not";
          continue;
        }
        EXPECT_EQ(st.ok, it->second.ok) << when << ": " << st.name << " " << id;
        EXPECT_EQ(st.fingerprint, it->second.parts.Fingerprint()) << when << ": " << st.name;
        EXPECT_EQ(st.output_digest, it->second.output_digest) << when << ": " << st.name;
        EXPECT_EQ(st.outputs.size(), it->second.outputs.size()) << when;
        for (size_t k = 0; k < std::min(st.outputs.size(), it->second.outputs.size()); ++k) {
          EXPECT_EQ(st.outputs[k].digest, it->second.outputs[k].digest) << when;
          EXPECT_TRUE(st.outputs[k].stat.SameIdentity(it->second.outputs[k].stat)) << when;
        }
      }
    }
    return trusted;
  }

  static fs::path Source(const fs::path& dir, const std::string& id) {
    return dir / "data" / (id.substr(6) + ".txt");
  }

  // The formula the invariants rely on matches what the stages really write.
  static void ExpectFormula(const fs::path& dir, const Config& cfg) {
    const std::string id = EpisodeId(5);
    EXPECT_EQ(gt::ReadText(dir / "out" / OutPath("alpha", id)),
              ExpectedLine("alpha", cfg.Value("alpha"), Digest(Source(dir, id))));
    EXPECT_EQ(gt::ReadText(dir / "out" / OutPath("beta", id)),
              ExpectedLine("beta", cfg.Value("beta"), Digest(dir / "out" / OutPath("alpha", id))));
    EXPECT_EQ(gt::ReadText(dir / "out" / OutPath("gamma", id)),
              ExpectedLine("gamma", "", Digest(dir / "out" / OutPath("beta", id))));
  }

  // Output tree of a clean single build with config `c`, built once per config.
  const std::map<std::string, std::string>& Reference(size_t c) {
    auto it = references_.find(c);
    if (it != references_.end()) return it->second;
    const fs::path dir = root_.path() / ("ref" + std::to_string(c));
    CreateWorkspace(dir);
    SetConfig(dir, kConfigs[c]);
    auto r = gt::RunTestCli(dir, {"make", "-j", "2"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    auto tree = gt::TreeDigests(dir / "out");
    EXPECT_EQ(tree.size(), 3u * kEpisodes + 1);
    ExpectFormula(dir, kConfigs[c]);
    return references_[c] = tree;
  }

  std::map<std::string, json> StatusItems(const std::string& when) {
    auto r = gt::RunTestCli(ws_, {"status", "--json"});
    EXPECT_EQ(r.exit_code, 0) << when << ": status failed: " << r.err;
    std::map<std::string, json> items;
    for (auto& j : ReadJsonLines(r.out)) {
      const std::string key =
          j["stage"].get<std::string>() + " " +
          (j["episode"].is_null() ? std::string() : j["episode"].get<std::string>());
      EXPECT_FALSE(items.count(key)) << when << ": status lists " << key << " twice";
      items[key] = j;
    }
    EXPECT_EQ(items.size(), 3u * kEpisodes + 1) << when;
    return items;
  }

  // Manifest-level checks. Returns the items whose recorded output was replaced on disk by the
  // killed run before it could write the record: those must not be reported fresh.
  std::set<std::string> CheckManifest(const std::string& when) {
    std::set<std::string> superseded;
    const fs::path manifest = ws_ / ".giftprep" / "manifest";
    for (int i = 0; i < kEpisodes; ++i) {
      const std::string id = EpisodeId(i);
      auto loaded = giftprep::LoadEpisodeRecord(manifest, id);
      EXPECT_TRUE(loaded.ok()) << when << ": " << loaded.status().message();
      if (!loaded.ok() || !loaded->has_value()) continue;
      const giftprep::EpisodeRecord& rec = **loaded;
      EXPECT_EQ(rec.episode, id) << when;
      const std::string source_digest = Digest(Source(ws_, id));
      if (!rec.source.path.empty()) {
        EXPECT_EQ(rec.source.digest, source_digest) << when << " " << id;
      }
      for (const auto& [stage, st] : rec.stages) {
        const std::string item = stage + " " + id;
        EXPECT_NE(std::find(kChain.begin(), kChain.end(), stage), kChain.end())
            << when << ": " << item;
        // Nothing fails in these runs; a killed run must not record a failure.
        EXPECT_TRUE(st.ok) << when << ": " << item << " recorded as failed: " << st.error;
        if (!st.ok) continue;
        EXPECT_EQ(st.fingerprint, st.parts.Fingerprint()) << when << ": " << item;
        EXPECT_EQ(st.output_digest, giftprep::OutputDigest(st.outputs)) << when << ": " << item;
        EXPECT_EQ(st.outputs.size(), 1u) << when << ": " << item;
        if (st.outputs.size() != 1) continue;
        const auto& o = st.outputs[0];
        EXPECT_EQ(o.path, OutPath(stage, id)) << when;
        const std::string key = ConfigKey(stage);
        const std::string up = Upstream(stage);
        if (!key.empty()) {
          EXPECT_EQ(st.parts.config.count(key), 1u) << when << ": " << item;
        }
        if (up.empty()) {
          EXPECT_EQ(st.parts.source_digest, source_digest) << when << ": " << item;
        } else {
          EXPECT_EQ(st.parts.upstream.count(up), 1u) << when << ": " << item;
        }
        const fs::path file = ws_ / "out" / o.path;
        const std::string content = gt::ReadText(file);
        const std::string in = InDigest(content);
        if (Digest(file) == o.digest) {
          // The file is the one recorded: it must be what these recorded inputs produce.
          const std::string value = key.empty() ? "" : st.parts.config.at(key);
          if (up.empty()) {
            EXPECT_EQ(content, ExpectedLine(stage, value, st.parts.source_digest))
                << when << ": " << item;
          } else {
            EXPECT_EQ(content, ExpectedLine(stage, value, in)) << when << ": " << item;
            EXPECT_EQ(giftprep::OutputDigest({{OutPath(up, id), {}, in}}), st.parts.upstream.at(up))
                << when << ": " << item << " content does not match its recorded upstream";
          }
        } else {
          // Replaced by the killed run after it renamed its new output into place and before it
          // wrote the record. The file must be a complete output of the run that was killed.
          superseded.insert(item);
          EXPECT_FALSE(fs::exists(file) && in.empty())
              << when << ": " << item << " torn: " << content;
          if (fs::exists(file)) {
            // Written by this kill's run or an earlier killed one: any of the configs used.
            bool well_formed = false;
            for (const Config& c : kConfigs) {
              well_formed =
                  well_formed || content == ExpectedLine(stage, key.empty() ? "" : c.Value(stage),
                                                         up.empty() ? source_digest : in);
            }
            EXPECT_TRUE(well_formed) << when << ": " << item << " holds " << content;
          }
        }
      }
    }
    auto ds = giftprep::LoadDatasetRecord(ws_ / ".giftprep" / "dataset", "summary");
    EXPECT_TRUE(ds.ok()) << when << ": " << ds.status().message();
    if (ds.ok() && ds->has_value()) {
      const giftprep::StageRecord& st = **ds;
      EXPECT_TRUE(st.ok) << when << ": summary recorded as failed: " << st.error;
      EXPECT_EQ(st.fingerprint, st.parts.Fingerprint()) << when;
      EXPECT_EQ(st.output_digest, giftprep::OutputDigest(st.outputs)) << when;
      EXPECT_EQ(st.outputs.size(), 1u) << when;
      EXPECT_EQ(st.episode_inputs.size(), static_cast<size_t>(kEpisodes)) << when;
      if (st.outputs.size() == 1 && st.outputs[0].path != "summary/index.txt") {
        ADD_FAILURE() << when << ": summary output " << st.outputs[0].path;
      } else if (st.outputs.size() == 1 &&
                 Digest(ws_ / "out" / st.outputs[0].path) != st.outputs[0].digest)
        superseded.insert("summary ");
    }
    return superseded;
  }

  // Every item status calls fresh has exactly what its stage would write now.
  void CheckFreshItems(const std::map<std::string, json>& items, const Config& cfg,
                       const std::set<std::string>& superseded, const std::string& when) {
    const fs::path manifest = ws_ / ".giftprep" / "manifest";
    for (const auto& [key, j] : items) {
      const std::string state = State(j);
      EXPECT_TRUE(state == "fresh" || state == "stale" || state == "never built" ||
                  state == "waiting")
          << when << ": " << j.dump();
      if (state != "fresh") continue;
      EXPECT_FALSE(superseded.count(key))
          << when << ": " << key << " is reported fresh but its file is not the recorded one";
      const std::string stage = j["stage"].get<std::string>();
      if (stage == "summary") {
        std::string expected;
        for (int i = 0; i < kEpisodes; ++i) {
          const std::string id = EpisodeId(i);
          EXPECT_EQ(State(items.at("gamma " + id)), "fresh")
              << when << ": summary fresh over stale " << id;
          expected += id + " " + Digest(ws_ / "out" / OutPath("gamma", id)) + "\n";
        }
        EXPECT_EQ(gt::ReadText(ws_ / "out" / "summary" / "index.txt"), expected) << when;
        auto ds = giftprep::LoadDatasetRecord(ws_ / ".giftprep" / "dataset", "summary");
        ASSERT_TRUE(ds.ok() && ds->has_value()) << when;
        EXPECT_EQ(Digest(ws_ / "out" / "summary" / "index.txt"), (**ds).outputs.at(0).digest)
            << when;
        continue;
      }
      const std::string id = j["episode"].get<std::string>();
      const std::string up = Upstream(stage);
      if (!up.empty()) {
        EXPECT_EQ(State(items.at(up + " " + id)), "fresh")
            << when << ": " << key << " fresh over stale " << up;
      }
      auto loaded = giftprep::LoadEpisodeRecord(manifest, id);
      ASSERT_TRUE(loaded.ok() && loaded->has_value())
          << when << ": " << key << " fresh without a record";
      auto it = (**loaded).stages.find(stage);
      ASSERT_NE(it, (**loaded).stages.end())
          << when << ": " << key << " fresh without a stage record";
      ASSERT_TRUE(it->second.ok && it->second.outputs.size() == 1) << when << ": " << key;
      const fs::path file = ws_ / "out" / OutPath(stage, id);
      EXPECT_EQ(Digest(file), it->second.outputs[0].digest) << when << ": " << key;
      const std::string in =
          up.empty() ? Digest(Source(ws_, id)) : Digest(ws_ / "out" / OutPath(up, id));
      EXPECT_EQ(gt::ReadText(file),
                ExpectedLine(stage, ConfigKey(stage).empty() ? "" : cfg.Value(stage), in))
          << when << ": " << key << " is fresh but not what the stage writes now";
    }
  }

  // The recovering make, then everything must be fresh and equal to a clean build.
  void RecoverAndVerify(size_t c, const std::map<std::string, json>& before,
                        const std::string& when) {
    const Config& cfg = kConfigs[c];
    auto r = gt::RunTestCli(ws_, {"make", "-j", "2"});
    ASSERT_EQ(r.exit_code, 0) << when << ": recovering make failed:\n" << r.out << r.err;
    const size_t at = r.out.find("; log ");
    ASSERT_NE(at, std::string::npos) << r.out;
    std::string log = r.out.substr(at + 6);
    while (!log.empty() && (log.back() == '\n' || log.back() == '\r')) log.pop_back();
    std::set<std::string> ran;
    for (const auto& j : ReadJsonLines(gt::ReadText(ws_ / log))) {
      if (!j.contains("decision")) continue;
      EXPECT_NE(j["decision"].get<std::string>(), "failed") << when << ": " << j.dump();
      if (j["decision"] != "run") continue;
      const std::string key =
          j["stage"].get<std::string>() + " " + j.value("episode", std::string());
      EXPECT_TRUE(ran.insert(key).second) << when << ": " << key << " ran twice";
    }
    for (const auto& [key, j] : before) {
      if (j["state"] == "fresh") {
        EXPECT_FALSE(ran.count(key)) << when << ": " << key << " was fresh but rebuilt";
      }
      if (j["state"] == "never built") {
        EXPECT_TRUE(ran.count(key)) << when << ": " << key << " was never built";
      }
    }
    for (const auto& key : ran)
      EXPECT_TRUE(before.count(key)) << when << ": ran unknown item " << key;

    auto after = StatusItems(when + ", after recovery");
    for (const auto& [key, j] : after) EXPECT_EQ(State(j), "fresh") << when << ": " << j.dump();
    CheckFreshItems(after, cfg, {}, when + ", after recovery");
    EXPECT_EQ(gt::TreeDigests(ws_ / "out"), Reference(c))
        << when << ": output tree differs from a clean build";
    std::set<std::string> expected_files = {"summary/index.txt"};
    for (const auto& stage : kChain) {
      for (int i = 0; i < kEpisodes; ++i) expected_files.insert(OutPath(stage, EpisodeId(i)));
    }
    EXPECT_EQ(AllFiles(ws_ / "out"), expected_files) << when << ": stray files in the output tree";
    EXPECT_TRUE(AllFiles(ws_ / ".giftprep" / "staging").empty()) << when << ": staging not cleaned";
    std::set<std::string> expected_records;
    for (int i = 0; i < kEpisodes; ++i) expected_records.insert(EpisodeId(i) + ".json");
    const auto records = AllFiles(ws_ / ".giftprep" / "manifest");
    for (const auto& f : records) {
      if (!expected_records.contains(f)) stray_manifest_files_.insert(f);
    }
    for (const auto& f : expected_records)
      EXPECT_TRUE(records.count(f)) << when << ": no record " << f;
  }

  gt::TempDir root_;
  fs::path ws_;
  std::string init_text_;
  std::map<size_t, std::map<std::string, std::string>> references_;
  std::set<std::string> stray_manifest_files_;
};

TEST_F(CrashSafetyTest, KilledMakeNeverLeavesFalselyFreshWorkAndRecovers) {
  const std::map<std::string, std::string> sleep_env = {{"GIFTPREP_TEST_SLEEP_MS", kSleepMs}};
  const fs::path logs = root_.path() / "logs";
  fs::create_directories(logs);

  // One full run with the same sleep, in a scratch copy, gives the time per item. Kill moments are
  // then chosen by progress (after k items are in the run log, plus a fraction of an item), so
  // they spread over the whole run however loaded the machine is.
  const fs::path probe = root_.path() / "probe";
  ASSERT_NO_FATAL_FAILURE(CreateWorkspace(probe));
  const auto t0 = Clock::now();
  auto full = gt::RunTestCli(probe, {"make", "-j", "2"}, sleep_env);
  const auto full_ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - t0).count();
  ASSERT_EQ(full.exit_code, 0) << full.err;
  ExpectFormula(probe, kConfigs[0]);
  references_[0] =
      gt::TreeDigests(probe / "out");  // a clean build with config 0 (the sleep changes no output)
  ASSERT_EQ(references_[0].size(), 3u * kEpisodes + 1);
  const int item_ms = std::max(2, static_cast<int>(2 * full_ms / (3 * kEpisodes + 1)));

  std::mt19937 rng(20240611);
  constexpr int kTrials = 20;
  int kills = 0;
  int killed_mid_run = 0;
  int partial_states = 0;
  int superseded_total = 0;
  int index_trusted = 0;
  int index_replaced = 0;
  std::vector<std::string> old_indexes;  // the index after each recovery, to put back later
  std::string superseded_example;
  size_t cfg = 0;
  bool first = true;
  for (int trial = 0; trial < kTrials; ++trial) {
    const int n_kills = 1 + static_cast<int>(rng() % 2);  // sometimes crash twice before recovering
    std::map<std::string, json> before;
    for (int k = 0; k < n_kills; ++k) {
      if (!first) {  // a different config, so the kill hits a rebuild over existing outputs
        cfg = (cfg + 1 + rng() % (kConfigs.size() - 1)) % kConfigs.size();
      }
      first = false;
      const int batch = std::vector<int>{1, 3, 7}[rng() % 3];
      SetConfig(ws_, kConfigs[cfg], batch);
      // One kill in five at a time from the start (startup, locking, the first items); the others
      // after `items` items were logged, `extra_ms` into the next ones.
      const bool by_time = rng() % 5 == 0;
      const int items = by_time ? 0 : static_cast<int>(rng() % 61);
      const int extra_ms = static_cast<int>(rng() % (by_time ? 41 : 2 * item_ms + 1));
      const std::string when = "trial " + std::to_string(trial) + " kill " + std::to_string(k) +
                               " (config " + std::to_string(cfg) + ", batch " +
                               std::to_string(batch) + ", after " + std::to_string(items) +
                               " items + " + std::to_string(extra_ms) + " ms)";
      const pid_t pid = gt::SpawnCommand(
          {Cli(), "-w", ws_.string(), "make", "-j", "2"}, sleep_env,
          (logs / ("t" + std::to_string(trial) + "-" + std::to_string(k))).string());
      ASSERT_GT(pid, 0);
      int rc = 0;
      bool exited = false;
      if (!by_time) {
        const std::string suffix = "-" + std::to_string(pid) + ".jsonl";
        fs::path run_log;
        while (!(exited = gt::TryWaitProcess(pid, rc))) {
          if (run_log.empty()) {
            std::error_code ec;
            for (const auto& e : fs::directory_iterator(ws_ / ".giftprep" / "runs", ec)) {
              if (e.path().filename().string().ends_with(suffix)) run_log = e.path();
            }
          }
          if (!run_log.empty() && CountRuns(gt::ReadText(run_log)) >= items) break;
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
      }
      if (!exited) {
        std::this_thread::sleep_for(std::chrono::milliseconds(extra_ms));
        ::kill(pid, SIGKILL);
        rc = gt::WaitProcess(pid);
      }
      ++kills;
      if (rc == -SIGKILL) {
        ++killed_mid_run;
      } else {
        EXPECT_EQ(rc, 0) << when << ": make finished, but not cleanly";
      }
      const auto superseded = CheckManifest(when);
      superseded_total += static_cast<int>(superseded.size());
      index_trusted += CheckIndex(when);
      // What a crash can leave of the index: one from an earlier state, or a torn one.
      if (rng() % 4 == 0 && !old_indexes.empty()) {
        const std::string& old = old_indexes[rng() % old_indexes.size()];
        gt::WriteText(ws_ / ".giftprep" / "index.bin",
                      rng() % 2 ? old : old.substr(0, rng() % (old.size() + 1)));
        ++index_replaced;
        index_trusted += CheckIndex(when + ", index put back");
      }
      before = StatusItems(when);
      CheckFreshItems(before, kConfigs[cfg], superseded, when);
      if (!superseded.empty() && superseded_example.empty() &&
          before.contains(*superseded.begin())) {
        superseded_example = before.at(*superseded.begin()).dump();
      }
      size_t fresh = 0;
      for (const auto& [key, j] : before) fresh += State(j) == "fresh" ? 1 : 0;
      if (fresh > 0 && fresh < before.size()) ++partial_states;
      if (HasFatalFailure()) return;
    }
    RecoverAndVerify(cfg, before, "trial " + std::to_string(trial) + " recovery");
    if (HasFatalFailure()) return;
    old_indexes.push_back(gt::ReadText(ws_ / ".giftprep" / "index.bin"));
    EXPECT_EQ(giftprep::IndexReader::Load(ws_ / ".giftprep" / "index.bin").size(),
              static_cast<size_t>(kEpisodes))
        << "trial " << trial << ": the recovering make did not write a full index";
  }
  EXPECT_GT(index_replaced, 0) << "no trial put back an old index";
  // The kills must have landed inside runs, leaving half-built states, for the checks to mean much.
  EXPECT_GE(killed_mid_run, kills * 3 / 4) << "most kills should land inside a run";
  EXPECT_GE(partial_states, kills / 2) << "too few kills left a mix of fresh and stale work";
  std::cout << "[ info ] full run " << full_ms << " ms; " << kills << " kills, " << killed_mid_run
            << " mid-run, " << partial_states << " left partial work, " << superseded_total
            << " output(s) replaced before their record (e.g. " << superseded_example << "); "
            << index_trusted << " index entries matched their record, " << index_replaced
            << " index(es) put back; " << stray_manifest_files_.size()
            << " stray file(s) left in the manifest folder"
            << (stray_manifest_files_.empty() ? ""
                                              : " (e.g. " + *stray_manifest_files_.begin() + ")")
            << "\n";
}

}  // namespace

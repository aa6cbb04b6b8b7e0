// Concurrent `make` runs on one workspace: a plain make holds the
// workspace lock exclusively, so a second one is refused with exit 3 (naming the holder) or, with
// --wait, queues and then finds everything up to date; `--shard I/N` runs share the workspace lock,
// run side by side, split the episodes without overlap, and leave the dataset stages to a plain
// make, which a running shard keeps out. Whatever the interleaving, the end state equals a clean
// single-process build, and every entry of the workspace index (which concurrent shards overwrite,
// each with the entries it can vouch for) that matches its record file agrees with the record.
#include <gtest/gtest.h>
#include <sys/types.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "pipeline/index.h"
#include "pipeline/manifest.h"
#include "tests/support/process.h"

namespace {

namespace fs = std::filesystem;
namespace gt = giftprep::testing;
using nlohmann::json;

constexpr int kEpisodes = 30;
const std::vector<std::string> kChain = {"alpha", "beta", "gamma"};
constexpr size_t kItems = 3 * kEpisodes + 1;  // three chain stages per episode, and summary

std::string EpisodeId(int i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "demos/ep_%02d", i);
  return buf;
}

std::string Cli() { return gt::BinaryPath("giftprep-testcli").string(); }

std::vector<std::string> MakeArgv(const fs::path& ws, const std::vector<std::string>& args) {
  std::vector<std::string> argv = {Cli(), "-w", ws.string(), "make"};
  argv.insert(argv.end(), args.begin(), args.end());
  return argv;
}

double NowSeconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::vector<json> ReadJsonLines(const std::string& text) {
  std::vector<json> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty()) out.push_back(json::parse(line));
  }
  return out;
}

std::string State(const json& item) { return item.at("state").get<std::string>(); }

struct RunLog {
  std::string name;
  std::vector<json> lines;

  double EventTime(const std::string& event) const {
    for (const auto& j : lines) {
      if (j.value("event", "") == event) return j.at("t").get<double>();
    }
    return -1;
  }
  const json* End() const {
    for (const auto& j : lines) {
      if (j.value("event", "") == "end") return &j;
    }
    return nullptr;
  }
  // "stage episode" of every item this run built ("summary " for the dataset stage).
  std::vector<std::string> Ran() const {
    std::vector<std::string> out;
    for (const auto& j : lines) {
      if (j.value("decision", "") == "run") {
        out.push_back(j.at("stage").get<std::string>() + " " + j.value("episode", std::string()));
      }
    }
    return out;
  }
};

class ConcurrencyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(Cli())) << Cli() << " is missing (run through ctest)";
    ws_ = root_.path() / "ws";
    ASSERT_NO_FATAL_FAILURE(CreateWorkspace(ws_));
    logs_ = root_.path() / "logs";
    fs::create_directories(logs_);
  }

  void TearDown() override {
    for (pid_t pid : spawned_) {  // never leave a child behind after a failed assertion
      int code = 0;
      if (!gt::TryWaitProcess(pid, code)) {
        ::kill(pid, SIGKILL);
        gt::WaitProcess(pid);
      }
    }
  }

  static void CreateWorkspace(const fs::path& dir) {
    for (int i = 0; i < kEpisodes; ++i) {
      gt::WriteText(dir / "data" / (EpisodeId(i).substr(6) + ".txt"),
                    "concurrency episode " + std::to_string(i) + "\n" + std::string(i, 'x') + "\n");
    }
    auto r =
        gt::RunCommand({Cli(), "init", dir.string(), "--source", "data", "--pattern", "*.txt"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }

  pid_t Spawn(const std::vector<std::string>& args, int sleep_ms, const std::string& log) {
    const pid_t pid = gt::SpawnCommand(MakeArgv(ws_, args),
                                       {{"GIFTPREP_TEST_SLEEP_MS", std::to_string(sleep_ms)}},
                                       (logs_ / log).string());
    EXPECT_GT(pid, 0);
    if (pid > 0) spawned_.push_back(pid);
    return pid;
  }
  int Wait(pid_t pid) {
    const int code = gt::WaitProcess(pid);
    spawned_.erase(std::remove(spawned_.begin(), spawned_.end(), pid), spawned_.end());
    return code;
  }
  std::string Out(const std::string& log) { return gt::ReadText(logs_ / (log + ".out")); }
  std::string Err(const std::string& log) { return gt::ReadText(logs_ / (log + ".err")); }

  std::vector<RunLog> RunLogs() {
    std::vector<RunLog> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(ws_ / ".giftprep" / "runs", ec)) {
      if (e.path().extension() != ".jsonl") continue;
      out.push_back({e.path().filename().string(), ReadJsonLines(gt::ReadText(e.path()))});
    }
    std::sort(out.begin(), out.end(), [](const RunLog& a, const RunLog& b) {
      return a.EventTime("start") < b.EventTime("start");
    });
    return out;
  }

  size_t CountRunLogs() {
    size_t n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(ws_ / ".giftprep" / "runs", ec)) {
      n += e.path().extension() == ".jsonl" ? 1 : 0;
    }
    return n;
  }

  std::map<std::string, json> StatusItems(const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args = {"status", "--json"};
    args.insert(args.end(), extra.begin(), extra.end());
    auto r = gt::RunTestCli(ws_, args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::map<std::string, json> items;
    for (auto& j : ReadJsonLines(r.out)) {
      items[j["stage"].get<std::string>() + " " +
            (j["episode"].is_null() ? "" : j["episode"].get<std::string>())] = j;
    }
    return items;
  }

  // Every record parses, everything is fresh, and the outputs equal a clean single-process build.
  void ExpectCleanEndState() {
    for (int i = 0; i < kEpisodes; ++i) {
      auto rec = giftprep::LoadEpisodeRecord(ws_ / ".giftprep" / "manifest", EpisodeId(i));
      ASSERT_TRUE(rec.ok()) << rec.status().message();
      ASSERT_TRUE(rec->has_value()) << EpisodeId(i) << " has no record";
      for (const auto& s : kChain) {
        ASSERT_TRUE((**rec).stages.count(s)) << EpisodeId(i) << " lacks " << s;
        EXPECT_TRUE((**rec).stages.at(s).ok) << EpisodeId(i) << " " << s;
      }
    }
    auto ds = giftprep::LoadDatasetRecord(ws_ / ".giftprep" / "dataset", "summary");
    ASSERT_TRUE(ds.ok()) << ds.status().message();
    ASSERT_TRUE(ds->has_value());
    EXPECT_TRUE((**ds).ok);
    const auto items = StatusItems();
    EXPECT_EQ(items.size(), kItems);
    for (const auto& [key, j] : items) EXPECT_EQ(State(j), "fresh") << j.dump();
    EXPECT_EQ(gt::TreeDigests(ws_ / "out"), Reference());
    ExpectIndexAgrees();
  }

  size_t IndexSize() const {
    return giftprep::IndexReader::Load(ws_ / ".giftprep" / "index.bin").size();
  }

  void ExpectIndexAgrees() {
    const auto index = giftprep::IndexReader::Load(ws_ / ".giftprep" / "index.bin");
    for (int i = 0; i < kEpisodes; ++i) {
      auto entry = index.Find(EpisodeId(i));
      giftprep::FileStat identity;
      auto rec =
          giftprep::LoadEpisodeRecord(ws_ / ".giftprep" / "manifest", EpisodeId(i), &identity);
      if (!entry || !rec.ok() || !rec->has_value() || !identity.SameIdentity(entry->record)) {
        continue;
      }
      for (const auto& st : entry->stages) {
        ASSERT_TRUE((**rec).stages.count(st.name)) << EpisodeId(i) << " " << st.name;
        const auto& r = (**rec).stages.at(st.name);
        EXPECT_EQ(st.fingerprint, r.parts.Fingerprint()) << EpisodeId(i) << " " << st.name;
        EXPECT_EQ(st.output_digest, r.output_digest) << EpisodeId(i) << " " << st.name;
      }
    }
  }

  const std::map<std::string, std::string>& Reference() {
    if (reference_.empty()) {
      const fs::path dir = root_.path() / "reference";
      CreateWorkspace(dir);
      auto r = gt::RunTestCli(dir, {"make", "-j", "1"});
      EXPECT_EQ(r.exit_code, 0) << r.err;
      reference_ = gt::TreeDigests(dir / "out");
      EXPECT_EQ(reference_.size(), kItems);
    }
    return reference_;
  }

  // Polls for `pred` up to 10 s.
  template <typename Pred>
  bool WaitFor(Pred pred) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (pred()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return pred();
  }

  gt::TempDir root_;
  fs::path ws_, logs_;
  std::vector<pid_t> spawned_;
  std::map<std::string, std::string> reference_;
};

TEST_F(ConcurrencyTest, TwoPlainMakesStartedTogetherOneBuildsTheOtherIsRefused) {
  const pid_t a = Spawn({"-j", "2"}, 20, "a");
  const pid_t b = Spawn({"-j", "2"}, 20, "b");
  ASSERT_GT(a, 0);
  ASSERT_GT(b, 0);
  const int ra = Wait(a);
  const int rb = Wait(b);
  ASSERT_TRUE((ra == 0 && rb == 3) || (ra == 3 && rb == 0))
      << "exit codes " << ra << " and " << rb << "\na: " << Err("a") << "\nb: " << Err("b");
  const std::string winner = ra == 0 ? "a" : "b";
  const std::string loser = ra == 0 ? "b" : "a";
  EXPECT_NE(Err(loser).find("is in use by"), std::string::npos) << Err(loser);
  EXPECT_NE(Err(loser).find("--wait"), std::string::npos) << Err(loser);
  EXPECT_NE(Out(winner).find(std::to_string(kItems) + " built"), std::string::npos) << Out(winner);

  // The refused run left no trace: one run log, each item built once.
  const auto logs = RunLogs();
  ASSERT_EQ(logs.size(), 1u);
  const auto ran = logs[0].Ran();
  EXPECT_EQ(ran.size(), kItems);
  EXPECT_EQ(std::set<std::string>(ran.begin(), ran.end()).size(), ran.size());
  ExpectCleanEndState();
}

TEST_F(ConcurrencyTest, RefusalNamesTheHolderAndStatusReadsWholeRecordsMeanwhile) {
  const pid_t a = Spawn({"-j", "2"}, 20, "a");
  ASSERT_GT(a, 0);
  const fs::path holder = ws_ / ".giftprep" / "lock";  // the holder describes itself in it
  const std::string who = "giftprep pid " + std::to_string(a) + " (make";
  ASSERT_TRUE(WaitFor([&] { return gt::ReadText(holder).find(who) != std::string::npos; }))
      << "holder file: " << gt::ReadText(holder);

  auto second = gt::RunTestCli(ws_, {"make"});
  EXPECT_EQ(second.exit_code, 3) << second.out << second.err;
  EXPECT_NE(second.err.find("is in use by " + who), std::string::npos) << second.err;
  auto shard = gt::RunTestCli(ws_, {"make", "--shard", "0/2"});
  EXPECT_EQ(shard.exit_code, 3) << shard.out << shard.err;
  EXPECT_NE(shard.err.find("is in use by " + who), std::string::npos) << shard.err;
  auto clean = gt::RunTestCli(ws_, {"clean", "--all"});
  EXPECT_EQ(clean.exit_code, 3) << clean.out << clean.err;
  const double refused_at = NowSeconds();

  // status takes no lock: while the make writes records, it must see only whole ones.
  int rounds = 0;
  int code = -1;
  bool done = false;
  while (!(done = gt::TryWaitProcess(a, code))) {
    const auto items = StatusItems();
    EXPECT_EQ(items.size(), kItems);
    for (const auto& [key, j] : items) {
      EXPECT_TRUE(State(j) != "failed" && State(j) != "blocked") << j.dump();
    }
    for (int i = 0; i < kEpisodes; ++i) {
      auto rec = giftprep::LoadEpisodeRecord(ws_ / ".giftprep" / "manifest", EpisodeId(i));
      EXPECT_TRUE(rec.ok()) << rec.status().message();
    }
    ++rounds;
    if (HasFailure()) break;
  }
  if (!done) code = Wait(a);
  spawned_.clear();
  ASSERT_EQ(code, 0) << Err("a");
  EXPECT_GE(rounds, 2) << "the make ended too soon to overlap with status";
  const auto logs = RunLogs();
  ASSERT_EQ(logs.size(), 1u) << "refused runs must not write run logs";
  ASSERT_GT(logs[0].EventTime("end"), refused_at)
      << "the make ended before the refused commands ran";
  EXPECT_EQ(logs[0].Ran().size(), kItems);
  ExpectCleanEndState();
}

TEST_F(ConcurrencyTest, TwoWaitingMakesRunOneAfterTheOther) {
  const double spawned_at = NowSeconds();
  const pid_t a = Spawn({"-j", "2", "--wait"}, 20, "a");
  const pid_t b = Spawn({"-j", "2", "--wait"}, 20, "b");
  ASSERT_GT(a, 0);
  ASSERT_GT(b, 0);
  const int ra = Wait(a);
  const int rb = Wait(b);
  EXPECT_EQ(ra, 0) << Err("a");
  EXPECT_EQ(rb, 0) << Err("b");
  const auto logs = RunLogs();
  ASSERT_EQ(logs.size(), 2u);
  const RunLog& first = logs[0];
  const RunLog& second = logs[1];
  EXPECT_EQ(first.Ran().size(), kItems);
  EXPECT_TRUE(second.Ran().empty())
      << "the queued make rebuilt " << second.Ran().size() << " item(s)";
  ASSERT_NE(second.End(), nullptr);
  EXPECT_EQ((*second.End())["built"].get<int>(), 0);
  EXPECT_EQ((*second.End())["up_to_date"].get<size_t>(), kItems);
  // Mutual exclusion, and the second really queued behind the first.
  EXPECT_GE(second.EventTime("start"), first.EventTime("end"));
  EXPECT_LT(spawned_at, first.EventTime("end") - 0.2)
      << "the first make was too quick to make the other wait";
  const std::string queued = (Out("a").find("make: 0 built") != std::string::npos) ? "a" : "b";
  EXPECT_NE(Out(queued).find("make: 0 built, " + std::to_string(kItems) + " up to date"),
            std::string::npos)
      << Out("a") << Out("b");
  ExpectCleanEndState();
}

TEST_F(ConcurrencyTest, FourShardsSplitTheEpisodesThenAPlainMakeBuildsTheDatasetStage) {
  std::vector<pid_t> pids;
  for (int i = 0; i < 4; ++i) {
    pids.push_back(
        Spawn({"-j", "1", "--shard", std::to_string(i) + "/4"}, 30, "shard" + std::to_string(i)));
    ASSERT_GT(pids.back(), 0);
  }
  for (int i = 0; i < 4; ++i) {
    const std::string name = "shard" + std::to_string(i);
    EXPECT_EQ(Wait(pids[i]), 0) << Err(name);
    EXPECT_NE(Out(name).find("1 waiting"), std::string::npos) << Out(name);
  }
  const auto logs = RunLogs();
  ASSERT_EQ(logs.size(), 4u);
  std::map<std::string, int> times_built;
  std::map<std::string, std::set<std::string>> shards_of_episode;
  double latest_start = 0;
  double earliest_end = 1e300;
  std::set<std::string> tags;
  for (const auto& log : logs) {
    const size_t at = log.name.find("-shard-");
    ASSERT_NE(at, std::string::npos) << log.name;
    const std::string tag = log.name.substr(at);
    tags.insert(tag);
    const auto ran = log.Ran();
    EXPECT_FALSE(ran.empty()) << log.name << " built nothing";
    for (const auto& key : ran) {
      ++times_built[key];
      shards_of_episode[key.substr(key.find(' ') + 1)].insert(tag);
    }
    latest_start = std::max(latest_start, log.EventTime("start"));
    earliest_end = std::min(earliest_end, log.EventTime("end"));
  }
  EXPECT_EQ(tags, (std::set<std::string>{"-shard-0-of-4.jsonl", "-shard-1-of-4.jsonl",
                                         "-shard-2-of-4.jsonl", "-shard-3-of-4.jsonl"}));
  std::map<std::string, int> catalog;
  for (int i = 0; i < kEpisodes; ++i) {
    for (const auto& s : kChain) catalog[s + " " + EpisodeId(i)] = 1;
  }
  EXPECT_EQ(times_built, catalog) << "every (stage, episode) must be built by exactly one shard";
  for (const auto& [episode, shards] : shards_of_episode) {
    EXPECT_EQ(shards.size(), 1u) << episode << " was split over shards";
  }
  EXPECT_LT(latest_start, earliest_end) << "the shards did not run side by side";

  auto sharded = StatusItems({"--shard", "0/4"});
  ASSERT_TRUE(sharded.count("summary "));
  EXPECT_EQ(State(sharded["summary "]), "waiting");
  auto items = StatusItems();
  ASSERT_EQ(items.size(), kItems);
  for (const auto& [key, j] : items) {
    EXPECT_EQ(State(j), key == "summary " ? "never built" : "fresh") << j.dump();
  }

  ExpectIndexAgrees();  // the last shard to finish wrote it
  EXPECT_LE(IndexSize(), static_cast<size_t>(kEpisodes));

  auto plain = gt::RunTestCli(ws_, {"make"});
  ASSERT_EQ(plain.exit_code, 0) << plain.err;
  const auto after = RunLogs();
  ASSERT_EQ(after.size(), 5u);
  EXPECT_EQ(after.back().Ran(), std::vector<std::string>{"summary "});
  EXPECT_EQ(IndexSize(), static_cast<size_t>(kEpisodes)) << "the plain make completes the index";
  ExpectCleanEndState();
}

TEST_F(ConcurrencyTest, RunningShardsKeepOutAPlainMakeAndTheSameShard) {
  std::vector<pid_t> pids;
  for (int i = 0; i < 4; ++i) {
    pids.push_back(
        Spawn({"-j", "1", "--shard", std::to_string(i) + "/4"}, 60, "shard" + std::to_string(i)));
    ASSERT_GT(pids.back(), 0);
  }
  // A shard's run log appears once it holds its locks.
  ASSERT_TRUE(WaitFor([&] { return CountRunLogs() == 4; })) << CountRunLogs() << " shard logs";

  auto plain = gt::RunTestCli(ws_, {"make"});
  EXPECT_EQ(plain.exit_code, 3) << plain.out << plain.err;
  EXPECT_NE(plain.err.find("is in use by"), std::string::npos) << plain.err;
  auto same = gt::RunTestCli(ws_, {"make", "--shard", "2/4"});
  EXPECT_EQ(same.exit_code, 3) << same.out << same.err;
  EXPECT_NE(same.err.find("shard 2/4 is in use by giftprep pid " + std::to_string(pids[2])),
            std::string::npos)
      << same.err;
  const double refused_at = NowSeconds();
  const pid_t queued = Spawn({"--wait"}, 0, "queued");
  ASSERT_GT(queued, 0);

  for (int i = 0; i < 4; ++i) EXPECT_EQ(Wait(pids[i]), 0) << Err("shard" + std::to_string(i));
  EXPECT_EQ(Wait(queued), 0) << Err("queued");
  const auto logs = RunLogs();
  ASSERT_EQ(logs.size(), 5u) << "refused runs must not write run logs";
  double last_shard_end = 0;
  for (size_t i = 0; i < 4; ++i) {
    ASSERT_NE(logs[i].name.find("-shard-"), std::string::npos) << logs[i].name;
    ASSERT_GT(logs[i].EventTime("end"), refused_at)
        << "a shard ended before the refused commands ran";
    last_shard_end = std::max(last_shard_end, logs[i].EventTime("end"));
  }
  EXPECT_EQ(logs[4].name.find("-shard-"), std::string::npos) << logs[4].name;
  EXPECT_GE(logs[4].EventTime("start"), last_shard_end) << "the plain make ran beside the shards";
  EXPECT_EQ(logs[4].Ran(), std::vector<std::string>{"summary "});
  ExpectCleanEndState();
}

// A refused make must never name a holder that has finished: the holder's text lives in the lock
// file it holds and is emptied on release (and a killed holder's pid is checked for life).
TEST_F(ConcurrencyTest, RefusalNeverNamesAFinishedHolder) {
  auto first = gt::RunTestCli(ws_, {"make"});
  ASSERT_EQ(first.exit_code, 0) << first.err;
  for (int round = 0; round < 5; ++round) {
    const std::string tag = "r" + std::to_string(round);
    const pid_t a = Spawn({"--force"}, 10, tag + "a");
    const pid_t b = Spawn({"--force"}, 10, tag + "b");
    ASSERT_GT(a, 0);
    ASSERT_GT(b, 0);
    const int ra = Wait(a);
    const int rb = Wait(b);
    ASSERT_TRUE((ra == 0 && rb == 3) || (ra == 3 && rb == 0)) << ra << " " << rb;
    const pid_t winner = ra == 0 ? a : b;
    const std::string loser_err = Err(tag + (ra == 0 ? "b" : "a"));
    EXPECT_NE(loser_err.find("giftprep pid " + std::to_string(winner) + " "), std::string::npos)
        << "round " << round << ": the refusal does not name the running make (pid " << winner
        << "): " << loser_err;
  }
}

}  // namespace

#include "pipeline/engine.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <exception>
#include <functional>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <string_view>
#include <thread>
#include <unordered_set>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/index.h"
#include "pipeline/lock.h"
#include "pipeline/manifest.h"
#include "pipeline/parallel.h"
#include "pipeline/progress.h"
#include "pipeline/run_log.h"

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* ItemStateName(ItemState s) {
  switch (s) {
    case ItemState::kFresh:
      return "fresh";
    case ItemState::kStale:
      return "stale";
    case ItemState::kNeverBuilt:
      return "never built";
    case ItemState::kFailed:
      return "failed";
    case ItemState::kBlocked:
      return "blocked";
    case ItemState::kWaiting:
      return "waiting";
  }
  return "?";
}

namespace {

struct StagePlan {
  Stage* stage = nullptr;
  const StageInfo* info = nullptr;
  std::map<std::string, std::string> config;  // key -> canonical JSON
  bool forced = false;
  std::vector<const StageInfo*> episode_upstream;
  std::vector<std::string> dataset_upstream;
};

// Whether the stage is for the episode's source kind. The engine passes over it otherwise: it
// neither runs nor lists nor counts it, and its dependents see no entry for it.
bool AppliesTo(const StageInfo& info, const EpisodeRef& episode) {
  return info.AppliesToSourceKind(episode.source_kind());
}

// What a stage reading the committed outputs that `record` lists is given of them.
UpstreamOutputs OutputsOf(const fs::path& output_dir, const StageRecord& record,
                          bool episode_artifact) {
  UpstreamOutputs u;
  for (const auto& o : record.outputs) {
    u.files.push_back(output_dir / o.path);
    u.relative_paths.push_back(fs::path(o.path).generic_string());
    u.file_digests.push_back(o.digest);
  }
  u.digest = record.output_digest;
  u.episode_artifact = episode_artifact;
  return u;
}

struct Outcome {
  ItemState state = ItemState::kNeverBuilt;
  std::vector<std::string> reasons;
  std::string output_digest;  // valid when fresh
  bool pending = false;       // stale and not (yet) rebuilt in this run
  bool planned = false;       // dry run: pending, and this make would run it
  bool config_error = false;  // failed because of a mistake in the configuration
};

struct Evaluation {
  Outcome outcome;
  FingerprintParts parts;
  bool can_run = false;
};

struct EpisodeState {
  const EpisodeRef* ref = nullptr;
  std::optional<EpisodeRecord> record;
  std::string load_error;
  bool dirty = false;          // record needs writing (new results, refreshed stat identities)
  bool wrote_outputs = false;  // outputs were committed that the unwritten record describes
  // `record` is exactly what the record file of identity `record_identity` holds.
  bool record_synced = false;
  FileStat record_identity;
  // Settled from the workspace index alone: every stage that applies is fresh, with neither a
  // `record` nor `outcomes` in memory (what dependents read of it comes from the index), so a
  // no-op over 100,000 episodes holds neither.
  bool from_index = false;
  std::optional<IndexEntry> stored_entry;  // the index entry of the record this run wrote
  std::map<std::string, Outcome> outcomes;
};

std::string JoinReasons(const std::vector<std::string>& reasons) {
  std::string all;
  for (const auto& r : reasons) all += (all.empty() ? "" : "; ") + r;
  return all;
}

std::string FirstReason(const Outcome& outcome) {
  return outcome.reasons.empty() ? "" : outcome.reasons.front();
}

// The parts of a stage's fingerprint that its declaration and its config give.
FingerprintParts DeclaredParts(const StagePlan& plan) {
  FingerprintParts parts;
  parts.stage = plan.info->name;
  parts.code_version = plan.info->code_version;
  parts.schema_version = plan.info->schema_version;
  parts.config = plan.config;
  return parts;
}

StageRecord* FindStageRecord(EpisodeState& ep, const std::string& stage) {
  if (!ep.record) return nullptr;
  auto it = ep.record->stages.find(stage);
  return it == ep.record->stages.end() ? nullptr : &it->second;
}

Outcome FailedOutcome(std::string reason) {
  return {ItemState::kFailed, {std::move(reason)}, "", false};
}

// The outcome when an upstream stage of the episode keeps this one from being judged now: it
// failed (this one is blocked), or it is not up to date yet. Otherwise the upstream digests go
// into `parts`.
std::optional<Outcome> UpstreamStop(const EpisodeState& ep, const StagePlan& plan,
                                    bool built_before, bool dry_run, FingerprintParts& parts) {
  for (const StageInfo* up : plan.episode_upstream) {
    if (!AppliesTo(*up, *ep.ref)) continue;
    const Outcome& uo = ep.outcomes.at(up->name);
    if (uo.state == ItemState::kFailed || uo.state == ItemState::kBlocked) {
      return Outcome{ItemState::kBlocked, {"upstream " + up->name + " failed"}, "", false};
    }
    if (uo.pending) {
      return Outcome{built_before ? ItemState::kStale : ItemState::kNeverBuilt,
                     {"upstream " + up->name + (dry_run ? " will rebuild" : " is not up to date")},
                     "",
                     true};
    }
    parts.upstream[up->name] = uo.output_digest;
  }
  return std::nullopt;
}

// The same for the dataset stages that a dataset stage reads.
std::optional<Outcome> DatasetUpstreamStop(const StagePlan& plan,
                                           const std::map<std::string, Outcome>& dataset_outcomes,
                                           bool built_before, FingerprintParts& parts) {
  for (const auto& up : plan.dataset_upstream) {
    const Outcome& uo = dataset_outcomes.at(up);
    if (uo.state != ItemState::kFresh) {
      const char* why = !uo.pending  ? " failed"
                        : uo.planned ? " will rebuild"
                                     : " is not up to date";
      Outcome stop{uo.pending ? (built_before ? ItemState::kStale : ItemState::kNeverBuilt)
                              : ItemState::kBlocked,
                   {"upstream " + up + why},
                   "",
                   true};
      stop.planned = uo.planned;  // a dry run would build this one after it
      return stop;
    }
    parts.upstream[up] = uo.output_digest;
  }
  return std::nullopt;
}

std::string HostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof(buf) - 1) != 0) return "host";
  return buf;
}

// Collects staged outputs: every file the stage writes lands in a private staging folder and is
// committed by rename only after the stage returns Ok.
class StagingSink : public OutputSink {
 public:
  using ProgressHook = std::function<void(uint64_t, uint64_t, const std::string&)>;
  StagingSink(fs::path dir, ProgressHook progress)
      : dir_(std::move(dir)), progress_(std::move(progress)) {}
  fs::path StagePath(const std::string& relative) override {
    const fs::path rel = fs::path(relative).lexically_normal();
    if (relative.empty() || rel.is_absolute() || rel.begin()->string() == "..") {
      bad_path_ = relative;
      return dir_ / "invalid-output-path";
    }
    std::error_code ec;
    fs::create_directories((dir_ / rel).parent_path(), ec);
    return dir_ / rel;
  }
  void Warn(std::string message) override { warnings_.push_back(std::move(message)); }
  void Metrics(nlohmann::json metrics) override { metrics_ = std::move(metrics); }
  void ReportProgress(uint64_t done, uint64_t total, const std::string& unit) override {
    if (progress_) progress_(done, total, unit);
  }
  const fs::path& dir() const { return dir_; }
  const std::vector<std::string>& warnings() const { return warnings_; }
  const nlohmann::json& metrics() const { return metrics_; }
  const std::string& bad_path() const { return bad_path_; }

 private:
  fs::path dir_;
  ProgressHook progress_;
  std::vector<std::string> warnings_;
  nlohmann::json metrics_;
  std::string bad_path_;
};

// Each plan's per-episode upstream stages, sorted by name.
std::vector<std::vector<const StageInfo*>> SortedUpstream(const std::vector<StagePlan>& plans) {
  std::vector<std::vector<const StageInfo*>> out;
  for (const StagePlan& plan : plans) {
    std::vector<const StageInfo*> ups = plan.episode_upstream;
    std::sort(ups.begin(), ups.end(),
              [](const StageInfo* a, const StageInfo* b) { return a->name < b->name; });
    out.push_back(std::move(ups));
  }
  return out;
}

class Runner {
 public:
  Runner(const Workspace& ws, const Registry& registry, std::vector<StagePlan> plans, int jobs,
         const IndexReader* index)
      : ws_(ws), registry_(registry), plans_(std::move(plans)), jobs_(jobs), index_(index) {}

  const std::vector<StagePlan>& plans() const { return plans_; }
  int jobs() const { return jobs_; }
  const IndexReader* index() const { return index_; }
  // Where stages' in-item progress goes (make only).
  void set_progress(Progress* progress) { progress_ = progress; }

  void LoadRecord(EpisodeState& ep) const {
    auto rec = LoadEpisodeRecord(ws_.ManifestDir(), ep.ref->id, &ep.record_identity);
    if (rec.ok()) {
      ep.record = std::move(*rec);
      ep.record_synced = ep.record.has_value();
    } else {
      ep.load_error = rec.status().message();
    }
  }

  // Settles every per-episode stage of the episode as fresh from its index entry, when the entry
  // proves it: the record file is still the one the entry was made from, each stage's current
  // fingerprint equals the recorded one, and the source, every output and every extra input keep
  // their recorded identities. Short of that it returns false with `ep` untouched, and the
  // episode is judged from its record, which also names the reasons.
  bool SettleFromIndex(EpisodeState& ep, bool selected) const {
    if (!index_ || index_->empty()) return false;
    // Reused by each worker, so decoding an entry allocates nothing once warm.
    thread_local IndexEntry entry;
    if (!index_->FindInto(ep.ref->id, entry) ||
        !manifest_dir_.Stat(ep.ref->id + ".json").SameIdentity(entry.record)) {
      return false;
    }
    std::vector<const IndexStage*> fresh;  // the stages found fresh so far, upstream first
    for (size_t p = 0; p < plans_.size(); ++p) {
      const StagePlan& plan = plans_[p];
      if (plan.info->scope != StageScope::kPerEpisode) continue;
      const IndexStage* st = FindIndexStage(entry, plan.info->name);
      if (!AppliesTo(*plan.info, *ep.ref)) {
        if (st) return false;  // the record still holds a stage to forget
        continue;
      }
      if (!st || !st->ok || (plan.forced && selected) ||
          !IndexedStageFresh(ep, p, entry, *st, fresh)) {
        return false;
      }
      fresh.push_back(st);
    }
    ep.from_index = true;
    return true;
  }

  // What the index says of an episode's committed outputs of `up` (its entry's stage `st`).
  UpstreamOutputs IndexedOutputs(const IndexStage* st, const StageInfo& up) const {
    StageRecord r;
    if (st) {
      r.outputs = st->outputs;
      r.output_digest = st->output_digest;
    }
    return OutputsOf(ws_.output_dir, r, up.provides_episode);
  }

  static const IndexStage* FindIndexStage(const IndexEntry& entry, const std::string& stage) {
    for (const auto& s : entry.stages) {
      if (s.name == stage) return &s;
    }
    return nullptr;
  }

  // Whether the indexed stage is fresh: what Evaluate and Judge decide from the record, for the
  // case where nothing needs re-hashing. Outputs are looked at last: their stats are most of a
  // no-op's system time, and a changed fingerprint makes them moot.
  bool IndexedStageFresh(const EpisodeState& ep, size_t plan_index, const IndexEntry& entry,
                         const IndexStage& st, const std::vector<const IndexStage*>& fresh) const {
    const StagePlan& plan = plans_[plan_index];
    std::string_view source_digest;
    if (plan.info->reads_source) {
      if (!entry.has_source || entry.source.path != ep.ref->source_path.native() ||
          !root_dir_.StatBelow(ep.ref->source_path).SameIdentity(entry.source.stat)) {
        return false;
      }
      source_digest = entry.source.digest;
    }
    FingerprintPrefix::Pairs upstream;
    for (const StageInfo* up : sorted_upstream_[plan_index]) {
      if (!AppliesTo(*up, *ep.ref)) continue;
      auto it = std::find_if(fresh.begin(), fresh.end(),
                             [&](const IndexStage* f) { return f->name == up->name; });
      if (it == fresh.end()) return false;
      upstream.emplace_back(up->name, (*it)->output_digest);
    }
    FingerprintPrefix::Pairs inputs;
    std::vector<std::string> keys;
    const std::vector<fs::path> extra = plan.stage->ExtraInputs(*ep.ref, ws_.config);
    keys.reserve(extra.size());
    for (const fs::path& path : extra) {
      keys.push_back(InputKey(path));
      auto it = std::find_if(st.inputs.begin(), st.inputs.end(),
                             [&](const OutputRecord& in) { return in.path == keys.back(); });
      if (it == st.inputs.end() || !StatFile(path).SameIdentity(it->stat)) return false;
      inputs.emplace_back(keys.back(), it->digest);
    }
    std::sort(inputs.begin(), inputs.end());
    inputs.erase(std::unique(inputs.begin(), inputs.end(),
                             [](const auto& a, const auto& b) { return a.first == b.first; }),
                 inputs.end());
    std::optional<FingerprintPrefix> scratch;
    const FingerprintPrefix& prefix = PrefixFor(plan_index, *ep.ref, scratch);
    if (prefix.Finish(upstream, source_digest, "", inputs) != st.fingerprint) return false;
    return std::all_of(st.outputs.begin(), st.outputs.end(), [&](const OutputRecord& o) {
      return output_dir_.Stat(o.path).SameIdentity(o.stat);
    });
  }

  // The declared parts of plan `plan_index`'s fingerprint, with the episode's source entry for a
  // stage that reads the source: hashed once per stage and source when the runner is made.
  const FingerprintPrefix& PrefixFor(size_t plan_index, const EpisodeRef& episode,
                                     std::optional<FingerprintPrefix>& scratch) const {
    const StagePlan& plan = plans_[plan_index];
    const EpisodeSource* key = plan.info->reads_source ? episode.source.get() : nullptr;
    for (const auto& [source, prefix] : prefixes_[plan_index]) {
      if (source == key) return prefix;
    }
    scratch.emplace(PrefixParts(plan, episode));  // an episode from outside the workspace
    return *scratch;
  }

  static FingerprintParts PrefixParts(const StagePlan& plan, const EpisodeRef& episode) {
    FingerprintParts parts = DeclaredParts(plan);
    if (plan.info->reads_source) {
      parts.config["sources." + episode.source_name()] = episode.source_config_text();
    }
    return parts;
  }

  // Per plan: (source, prefix) for each source of the workspace's episodes (one entry with a
  // null source for a stage that does not read the source).
  using Prefixes = std::vector<std::vector<std::pair<const EpisodeSource*, FingerprintPrefix>>>;
  static Prefixes MakePrefixes(const std::vector<StagePlan>& plans,
                               const std::vector<EpisodeRef>& episodes) {
    std::vector<const EpisodeRef*> one_per_source;
    for (const EpisodeRef& e : episodes) {
      if (one_per_source.empty() || one_per_source.back()->source != e.source) {
        const bool seen = std::any_of(one_per_source.begin(), one_per_source.end(),
                                      [&](const EpisodeRef* o) { return o->source == e.source; });
        if (!seen) one_per_source.push_back(&e);
      }
    }
    Prefixes out(plans.size());
    for (size_t p = 0; p < plans.size(); ++p) {
      if (!plans[p].info->reads_source) {
        out[p].emplace_back(nullptr, FingerprintPrefix(DeclaredParts(plans[p])));
        continue;
      }
      for (const EpisodeRef* e : one_per_source) {
        out[p].emplace_back(e->source.get(), FingerprintPrefix(PrefixParts(plans[p], *e)));
      }
    }
    return out;
  }

  // Extra inputs are keyed relative to the workspace, so the same workspace mounted elsewhere
  // stays fresh.
  std::string InputKey(const fs::path& path) const {
    const fs::path rel = path.lexically_relative(ws_.root);
    return !rel.empty() && *rel.begin() != ".." ? rel.generic_string() : path.string();
  }

  StatusOr<std::string> SourceDigest(EpisodeState& ep) const {
    const fs::path& path = ep.ref->source_path;
    const FileStat st = StatFile(path);
    if (!st.exists) return NotFound(path.string() + ": source file is missing");
    if (ep.record && ep.record->source.path == path.string() &&
        ep.record->source.stat.SameIdentity(st)) {
      return ep.record->source.digest;
    }
    std::string digest;
    {
      std::lock_guard<std::mutex> lock(source_mu_);
      auto it = source_memo_.find(path.string());
      if (it != source_memo_.end() && it->second.first.SameIdentity(st)) digest = it->second.second;
    }
    if (digest.empty()) {
      GP_ASSIGN_OR_RETURN(digest, HashFile(path));
      std::lock_guard<std::mutex> lock(source_mu_);
      source_memo_[path.string()] = {st, digest};
    }
    if (!ep.record) ep.record = EpisodeRecord{ep.ref->id, {}, {}};
    ep.record->source = {path.string(), st, digest};
    ep.dirty = true;
    return digest;
  }

  // Checks recorded outputs against the disk: unchanged identity is trusted, anything else is
  // re-hashed. A re-hash that matches refreshes the identity (when `refresh`).
  void VerifyOutputs(StageRecord& rec, std::vector<std::string>& reasons, bool& dirty) const {
    for (auto& o : rec.outputs) {
      const fs::path p = ws_.output_dir / o.path;
      const FileStat st = StatFile(p);
      if (st.SameIdentity(o.stat)) continue;
      if (!st.exists) {
        reasons.push_back("output missing: " + o.path);
        continue;
      }
      auto digest = HashFile(p);
      if (!digest.ok() || *digest != o.digest) {
        reasons.push_back("output modified: " + o.path);
        continue;
      }
      o.stat = st;
      dirty = true;
    }
  }

  // `selected`: the episode was chosen by -e / --shard; forcing applies only to those.
  Evaluation Evaluate(EpisodeState& ep, const StagePlan& plan, bool dry_run, bool selected) const {
    Evaluation ev;
    ev.parts = DeclaredParts(plan);
    const StageInfo& info = *plan.info;
    // A stage that reads the source also reads its `sources[]` entry (a per-source option such as
    // an asset root changes its output), so the entry is part of its fingerprint.
    if (info.reads_source) {
      ev.parts.config["sources." + ep.ref->source_name()] = ep.ref->source_config_text();
    }
    const bool built_before = FindStageRecord(ep, info.name) != nullptr;
    if (auto stop = UpstreamStop(ep, plan, built_before, dry_run, ev.parts)) {
      ev.outcome = std::move(*stop);
      return ev;
    }
    if (info.reads_source) {
      auto digest = SourceDigest(ep);
      if (!digest.ok()) {
        ev.outcome = FailedOutcome(digest.status().message());
        return ev;
      }
      ev.parts.source_digest = *digest;
    }
    // Looked up after SourceDigest, which may have created the record.
    StageRecord* rec = FindStageRecord(ep, info.name);
    if (Status hashed = HashExtraInputs(*ep.ref, plan, rec, ev.parts); !hashed.ok()) {
      ev.outcome = FailedOutcome(hashed.message());
      return ev;
    }
    return Judge(ep, plan, rec, std::move(ev.parts), selected);
  }

  // The digests of the files the stage reads besides artifacts, into `parts.inputs`. A recorded
  // digest is reused while the file's identity is unchanged.
  Status HashExtraInputs(const EpisodeRef& episode, const StagePlan& plan, const StageRecord* rec,
                         FingerprintParts& parts) const {
    for (const fs::path& path : plan.stage->ExtraInputs(episode, ws_.config)) {
      const std::string key = InputKey(path);
      const FileStat st = StatFile(path);
      if (!st.exists) {
        return NotFound(path.string() + ": input file is missing (read by " + plan.info->name +
                        ")");
      }
      std::string digest;
      if (rec) {
        auto it = rec->parts.inputs.find(key);
        if (it != rec->parts.inputs.end() && it->second.stat.SameIdentity(st))
          digest = it->second.digest;
      }
      if (digest.empty()) {
        GP_ASSIGN_OR_RETURN(digest, HashFile(path));
      }
      parts.inputs[key] = {key, st, std::move(digest)};
    }
    return Status::Ok();
  }

  // Compares the parts with the record: fresh (remembering touched inputs' new stats), or the
  // state to show and the reasons to run it.
  Evaluation Judge(EpisodeState& ep, const StagePlan& plan, StageRecord* rec,
                   FingerprintParts parts, bool selected) const {
    Evaluation ev;
    ev.parts = std::move(parts);
    std::vector<std::string> reasons;
    ItemState state = ItemState::kStale;
    if (!rec) {
      state = ItemState::kNeverBuilt;
      reasons.push_back(ep.load_error.empty() ? "never built"
                                              : "never built (" + ep.load_error + ")");
    } else if (!rec->ok) {
      state = ItemState::kFailed;
      reasons.push_back("failed: " + rec->error);
    } else {
      reasons = ExplainPartsChange(rec->parts, ev.parts);
      if (reasons.empty()) VerifyOutputs(*rec, reasons, ep.dirty);
    }
    if (reasons.empty() && plan.forced && selected) reasons.emplace_back("forced");
    if (!reasons.empty()) {
      ev.outcome = {state, std::move(reasons), "", true};
      ev.can_run = true;
      return ev;
    }
    // A touched input with unchanged content: remember its new stat to skip the re-hash.
    for (const auto& [key, in] : ev.parts.inputs) {
      OutputRecord& known = rec->parts.inputs[key];
      if (!known.stat.SameIdentity(in.stat)) {
        known = in;
        ep.dirty = true;
      }
    }
    ev.outcome = {ItemState::kFresh, {}, rec->output_digest, false};
    return ev;
  }

  // Commits staged files into the output folder, hashing each; returns their records.
  StatusOr<std::vector<OutputRecord>> Commit(const StagingSink& sink,
                                             const std::string& stage) const {
    std::vector<OutputRecord> outputs;
    std::vector<fs::path> staged;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(sink.dir(), ec); !ec && it != fs::end(it);
         it.increment(ec)) {
      if (it->is_regular_file()) staged.push_back(it->path());
    }
    if (ec) return IoError(sink.dir().string() + ": cannot list staged outputs: " + ec.message());
    std::sort(staged.begin(), staged.end());
    // No fsync here: the batch's SyncFilesystem makes these renames durable before any record
    // that names them is written.
    for (const auto& file : staged) {
      const std::string rel = stage + "/" + file.lexically_relative(sink.dir()).generic_string();
      const fs::path final_path = ws_.output_dir / rel;
      GP_ASSIGN_OR_RETURN(std::string digest, HashFile(file));
      GP_RETURN_IF_ERROR(MakeDirs(final_path.parent_path()));
      fs::rename(file, final_path, ec);
      if (ec) return IoError(final_path.string() + ": cannot commit output: " + ec.message());
      outputs.push_back({rel, StatFile(final_path), std::move(digest)});
    }
    return outputs;
  }

  // A staging folder this process has just created, never one left by another run: host and pid
  // repeat (pid reuse; every Slurm job may be pid 1 in its own namespace), so the name carries a
  // per-process random token and the folder is claimed by a create_directory that must succeed.
  fs::path NewStagingDir() const {
    static std::atomic<uint64_t> counter{0};
    static const std::string token = [] {
      std::random_device rd;
      char buf[17];
      std::snprintf(buf, sizeof(buf), "%08x%08x", rd(), rd());
      return std::string(buf);
    }();
    std::error_code ec;
    fs::create_directories(ws_.StagingDir(), ec);
    while (true) {
      const fs::path dir = ws_.StagingDir() / (HostName() + "-" + std::to_string(::getpid()) + "-" +
                                               token + "-" + std::to_string(counter++));
      if (fs::create_directory(dir, ec)) return dir;
      if (ec) return dir;  // MakeDirs in RunInto reports the filesystem's refusal
    }
  }

  void RemoveStaleOutputs(const std::vector<OutputRecord>& old_outputs,
                          const std::vector<OutputRecord>& new_outputs) const {
    std::set<std::string> keep;
    for (const auto& o : new_outputs) keep.insert(o.path);
    for (const auto& o : old_outputs) {
      if (keep.contains(o.path)) continue;
      std::error_code ec;
      fs::remove(ws_.output_dir / o.path, ec);
    }
  }

  // Runs `stage_body` into a staging folder and turns the result into a record. `item` names it
  // on the progress line.
  StageRecord RunInto(const std::string& item, const std::string& output_folder,
                      FingerprintParts parts,
                      const std::function<Status(OutputSink&)>& stage_body) const {
    StageRecord rec;
    rec.fingerprint = parts.Fingerprint();
    rec.parts = std::move(parts);
    StagingSink::ProgressHook hook;
    if (progress_) {
      hook = [this, &item](uint64_t done, uint64_t total, const std::string& unit) {
        progress_->ReportWork(item, done, total, unit);
      };
    }
    StagingSink sink(NewStagingDir(), std::move(hook));
    const auto t0 = Clock::now();
    Status s = MakeDirs(sink.dir());
    if (s.ok()) {
      try {
        s = stage_body(sink);
      } catch (const std::exception& e) {
        s = Internal(std::string("uncaught exception: ") + e.what());
      } catch (...) {
        s = Internal("uncaught exception of unknown type");
      }
      if (progress_) progress_->WorkDone();
    }
    if (s.ok() && !sink.bad_path().empty()) {
      s = Internal("stage asked for output path '" + sink.bad_path() + "' outside its folder");
    }
    if (s.ok()) {
      auto outputs = Commit(sink, output_folder);
      if (outputs.ok()) {
        rec.outputs = std::move(*outputs);
      } else {
        s = outputs.status();
      }
    }
    std::error_code ec;
    fs::remove_all(sink.dir(), ec);
    rec.duration_s = std::chrono::duration<double>(Clock::now() - t0).count();
    rec.finished_at = NowUtcIso8601();
    rec.warnings = sink.warnings();
    rec.metrics = sink.metrics();
    rec.ok = s.ok();
    if (!s.ok()) {
      rec.error = s.message();
      rec.config_error = s.code() == StatusCode::kInvalidConfig;
    }
    rec.output_digest = OutputDigest(rec.outputs);
    return rec;
  }

  // Runs one per-episode stage and records the result in memory; the record is written when the
  // episode's batch commits. Returns the new outcome.
  Outcome Execute(EpisodeState& ep, const StagePlan& plan, FingerprintParts parts) const {
    std::map<std::string, UpstreamOutputs> upstream;
    for (const StageInfo* up : plan.episode_upstream) {
      if (!AppliesTo(*up, *ep.ref)) continue;
      upstream[up->name] =
          OutputsOf(ws_.output_dir, ep.record->stages.at(up->name), up->provides_episode);
    }
    if (!ep.record) ep.record = EpisodeRecord{ep.ref->id, {}, {}};
    const std::string source_digest = parts.source_digest;
    StageRecord rec =
        RunInto(plan.info->name + " " + ep.ref->id, plan.info->OutputFolder(), std::move(parts),
                [&](OutputSink& sink) {
                  EpisodeContext ctx{*ep.ref, ws_.config, upstream, sink, source_digest};
                  return plan.stage->RunEpisode(ctx);
                });
    StageRecord& slot = ep.record->stages[plan.info->name];
    std::vector<OutputRecord> old_outputs = slot.outputs;
    if (!rec.ok) rec.outputs = old_outputs;  // kept for `clean`; a failed record is never fresh
    slot = rec;
    ep.dirty = true;
    if (!rec.ok) return {ItemState::kFailed, {rec.error}, "", false, false, rec.config_error};
    ep.wrote_outputs = true;
    // Removed before the record that drops them is written: a crash in between leaves the old
    // record naming a missing file, which is stale, not fresh.
    RemoveStaleOutputs(old_outputs, rec.outputs);
    return {ItemState::kFresh, {}, rec.output_digest, false};
  }

  // Makes the outputs committed so far durable: the one durable point of a batch.
  // (The output folder can be missing when nothing was built yet; staging is on its filesystem.)
  [[nodiscard]] Status SyncOutputs() const {
    std::error_code ec;
    return SyncFilesystem(fs::is_directory(ws_.output_dir, ec) ? ws_.output_dir : ws_.state_dir);
  }
  // Makes the records written so far durable.
  [[nodiscard]] Status SyncRecords() const { return SyncFilesystem(ws_.state_dir); }

  // Writes the episode's record, not durably (SyncRecords or the next batch's SyncOutputs makes
  // it so). The caller has made the outputs it names durable.
  [[nodiscard]] Status StoreRecord(EpisodeState& ep) const {
    if (!ep.dirty || !ep.record) return Status::Ok();
    assert(!ep.from_index);
    ep.record_synced = false;
    EpisodeRecord stored;
    GP_RETURN_IF_ERROR(StoreEpisodeRecord(ws_.ManifestDir(), *ep.record,
                                          {.temp_dir = ws_.RecordTempDir(),
                                           .durable = false,
                                           .identity = &ep.record_identity,
                                           .as_stored = &stored}));
    ep.stored_entry = IndexEntryFromRecord(stored, ep.record_identity);
    ep.dirty = false;
    ep.wrote_outputs = false;
    return Status::Ok();
  }

  // The entry of the episode in the next index, or nullopt when its record on disk is unknown
  // or differs from what this run holds.
  std::optional<IndexEntry> NextIndexEntry(const EpisodeState& ep) const {
    if (ep.stored_entry) return ep.stored_entry;
    if (ep.from_index || ep.dirty || !ep.record_synced || !ep.record) return std::nullopt;
    return IndexEntryFromRecord(*ep.record, ep.record_identity);
  }

  // Records a failure found before the stage could run (an unreadable source or input), keeping
  // the outputs of its last good run for `clean`.
  void RecordFailure(EpisodeState& ep, const std::string& stage, const Evaluation& ev) const {
    if (!ep.record) ep.record = EpisodeRecord{ep.ref->id, {}, {}};
    StageRecord failure;
    failure.ok = false;
    failure.parts = ev.parts;
    failure.fingerprint = ev.parts.Fingerprint();
    failure.error = ev.outcome.reasons.empty() ? "failed" : ev.outcome.reasons.front();
    failure.finished_at = NowUtcIso8601();
    if (auto it = ep.record->stages.find(stage); it != ep.record->stages.end()) {
      failure.outputs = it->second.outputs;
    }
    ep.record->stages[stage] = failure;
    ep.dirty = true;
  }

  // Drops what the record holds of a stage that is not for the episode's source kind (a record
  // written before the stage declared its kinds, or before the source changed kind), so that
  // `inspect` shows only the stages that are the episode's.
  void ForgetStage(EpisodeState& ep, const std::string& stage) const {
    if (!ep.record) return;
    auto it = ep.record->stages.find(stage);
    if (it == ep.record->stages.end()) return;
    RemoveStaleOutputs(it->second.outputs, {});
    ep.record->stages.erase(it);
    ep.dirty = true;
  }

  // Dataset stages read every episode's outcome of their per-episode upstream stages.
  struct DatasetEvaluation {
    Evaluation ev;
    const std::vector<EpisodeState>* episodes = nullptr;
    std::vector<DatasetEpisode> inputs;  // filled only when the stage runs
    std::map<std::string, std::string> episode_inputs;
    std::optional<StageRecord> record;
    // What the run (when the stage ran) took and reported, for the run log.
    double duration_s = 0;
    std::vector<std::string> warnings;
    nlohmann::json metrics;
  };

  DatasetEvaluation EvaluateDataset(const std::vector<EpisodeState>& episodes,
                                    const StagePlan& plan,
                                    const std::map<std::string, Outcome>& dataset_outcomes,
                                    bool dry_run) const {
    DatasetEvaluation de;
    de.episodes = &episodes;
    de.ev.parts = DeclaredParts(plan);
    auto loaded = LoadDatasetRecord(ws_.DatasetRecordDir(), plan.info->name);
    std::string load_error;
    if (loaded.ok()) {
      de.record = std::move(*loaded);
    } else {
      load_error = loaded.status().message();
    }
    if (auto stop =
            DatasetUpstreamStop(plan, dataset_outcomes, de.record.has_value(), de.ev.parts)) {
      de.ev.can_run = dry_run && stop->planned;
      de.ev.outcome = std::move(*stop);
      return de;
    }
    if (auto waiting = CollectEpisodes(episodes, plan, dry_run, de)) {
      de.ev.outcome = std::move(*waiting);
      return de;
    }
    JudgeDataset(plan, load_error, dry_run, de);
    return de;
  }

  // Every episode's input digest, and the digest of them all into the parts; or, while some
  // episode is not settled (an upstream stage of it is still to build), the waiting outcome.
  std::optional<Outcome> CollectEpisodes(const std::vector<EpisodeState>& episodes,
                                         const StagePlan& plan, bool dry_run,
                                         DatasetEvaluation& de) const {
    size_t unsettled = 0;
    size_t unplanned = 0;  // unsettled, and not built by this make
    std::string example;
    std::string example_left;  // the first of those
    Hasher all;
    for (const auto& ep : episodes) {
      std::string digest;
      if (!EpisodeInput(ep, plan, digest, nullptr)) {
        if (unsettled++ == 0) example = ep.ref->id;
        if (!PendingUpstreamPlanned(ep, plan) && unplanned++ == 0) example_left = ep.ref->id;
        continue;
      }
      all.AddField(ep.ref->id).AddField(digest);
      de.episode_inputs.emplace_hint(de.episode_inputs.end(), ep.ref->id, digest);
    }
    if (dry_run && unsettled > 0 && unplanned == 0) {
      // Every episode it waits for builds earlier in this make: a real run would build it too.
      de.ev.can_run = true;
      return Outcome{
          de.record ? ItemState::kStale : ItemState::kNeverBuilt,
          {std::to_string(unsettled) + " episode(s) rebuild first (e.g. " + example + ")"},
          "",
          true};
    }
    if (unsettled > 0) {
      std::string why = std::to_string(unsettled) + " episode(s) not up to date (e.g. " +
                        (example_left.empty() ? example : example_left) + ")";
      if (dry_run && unplanned < unsettled) {  // status plans no build: nothing to say there
        why += ", " + std::to_string(unsettled - unplanned) + " of them built by this make";
      }
      return Outcome{ItemState::kWaiting, {std::move(why)}, "", true};
    }
    de.ev.parts.episodes_digest = all.HexDigest();
    return std::nullopt;
  }

  // True when every upstream item of `ep` still pending is one this (dry) run would build.
  static bool PendingUpstreamPlanned(const EpisodeState& ep, const StagePlan& plan) {
    if (ep.from_index) return true;  // nothing pending
    for (const StageInfo* up : plan.episode_upstream) {
      if (!AppliesTo(*up, *ep.ref)) continue;
      const Outcome& uo = ep.outcomes.at(up->name);
      if (uo.pending && !uo.planned) return false;
    }
    return true;
  }

  // The digest of what a dataset stage is given of one episode, and that (into `input`, when
  // given); false while an upstream stage of the episode is still to build.
  bool EpisodeInput(const EpisodeState& ep, const StagePlan& plan, std::string& digest,
                    DatasetEpisode* given) const {
    DatasetEpisode input{EpisodeRef{}, true, "", {}};
    Hasher one;
    one.AddField(ep.ref->id);
    // Settled from the index: its entry is decoded once here, for every upstream stage.
    thread_local IndexEntry entry;
    const bool indexed = ep.from_index && index_->FindInto(ep.ref->id, entry);
    for (const StageInfo* up : plan.episode_upstream) {
      if (!AppliesTo(*up, *ep.ref)) continue;
      if (ep.from_index) {
        const IndexStage* st = indexed ? FindIndexStage(entry, up->name) : nullptr;
        one.AddField(up->name).AddField(st ? st->output_digest : "");
        if (given) input.upstream[up->name] = IndexedOutputs(st, *up);
        continue;
      }
      const Outcome& uo = ep.outcomes.at(up->name);
      if (uo.state == ItemState::kFresh) {
        one.AddField(up->name).AddField(uo.output_digest);
        if (given) {
          input.upstream[up->name] =
              OutputsOf(ws_.output_dir, ep.record->stages.at(up->name), up->provides_episode);
        }
      } else if (!uo.pending) {  // failed or blocked: settled, passed on as a failure
        input.ok = false;
        if (input.error.empty()) input.error = RootFailure(ep);
        one.AddField(up->name).AddField("failed:" + input.error);
      } else {
        return false;
      }
    }
    digest = one.HexDigest();
    if (given) {
      input.episode = *ep.ref;
      *given = std::move(input);
    }
    return true;
  }

  // Compares the parts with the dataset stage's record, as Judge does for an episode's stage.
  void JudgeDataset(const StagePlan& plan, const std::string& load_error, bool dry_run,
                    DatasetEvaluation& de) const {
    std::vector<std::string> reasons;
    ItemState state = ItemState::kStale;
    if (!de.record) {
      state = ItemState::kNeverBuilt;
      reasons.push_back(load_error.empty() ? "never built" : "never built (" + load_error + ")");
    } else if (!de.record->ok) {
      state = ItemState::kFailed;
      reasons.push_back("failed: " + de.record->error);
    } else {
      reasons =
          DatasetChanges(plan.info->name, de.ev.parts, de.episode_inputs, dry_run, *de.record);
    }
    if (reasons.empty() && plan.forced) reasons.emplace_back("forced");
    if (reasons.empty()) {
      de.ev.outcome = {ItemState::kFresh, {}, de.record->output_digest, false};
      return;
    }
    de.ev.outcome = {state, std::move(reasons), "", true};
    de.ev.can_run = true;
  }

  // Why a dataset stage with a good record is stale: its parts, the episodes that changed, or
  // its outputs on disk. A re-hash that matches refreshes the record's stats (not in a dry run).
  std::vector<std::string> DatasetChanges(const std::string& stage, const FingerprintParts& parts,
                                          const std::map<std::string, std::string>& episode_inputs,
                                          bool dry_run, StageRecord& record) const {
    std::vector<std::string> reasons;
    for (auto& r : ExplainPartsChange(record.parts, parts)) {
      if (r != "episode inputs changed") reasons.push_back(std::move(r));
    }
    if (record.parts.episodes_digest != parts.episodes_digest) {
      reasons.push_back(DescribeEpisodeChanges(record.episode_inputs, episode_inputs));
    }
    bool dirty = false;
    if (reasons.empty()) VerifyOutputs(record, reasons, dirty);
    if (dirty && !dry_run) {  // only a stat refresh: durable with the run's last sync
      StoreDatasetRecord(ws_.DatasetRecordDir(), stage, record, ws_.RecordTempDir(), false)
          .IgnoreError();
    }
    return reasons;
  }

  // "stage: error" of the first failed stage of the episode, in dependency order. Taken from the
  // record, so the text (and the dataset fingerprint) is the same in every later run.
  std::string RootFailure(const EpisodeState& ep) const {
    for (const auto& plan : plans_) {
      auto it = ep.outcomes.find(plan.info->name);
      if (it == ep.outcomes.end() || it->second.state != ItemState::kFailed) continue;
      if (ep.record) {
        auto rec = ep.record->stages.find(plan.info->name);
        if (rec != ep.record->stages.end() && !rec->second.ok)
          return plan.info->name + ": " + rec->second.error;
      }
      return plan.info->name + ": " +
             (it->second.reasons.empty() ? "failed" : it->second.reasons.front());
    }
    return "failed";
  }

  static std::string DescribeEpisodeChanges(const std::map<std::string, std::string>& was,
                                            const std::map<std::string, std::string>& now) {
    std::vector<std::string> changed;
    std::vector<std::string> added;
    std::vector<std::string> removed;
    for (const auto& [id, d] : now) {
      auto it = was.find(id);
      if (it == was.end()) {
        added.push_back(id);
      } else if (it->second != d) {
        changed.push_back(id);
      }
    }
    for (const auto& [id, d] : was) {
      if (!now.contains(id)) removed.push_back(id);
    }
    auto list = [](const std::string& what, const std::vector<std::string>& ids) {
      std::string s = what + " " + std::to_string(ids.size()) + " (" + ids.front();
      if (ids.size() > 1) s += ", " + ids[1];
      if (ids.size() > 2) s += ", …";
      return s + ")";
    };
    std::string out;
    if (!changed.empty()) out += list("episodes changed", changed);
    if (!added.empty()) out += std::string(out.empty() ? "" : "; ") + list("episodes added", added);
    if (!removed.empty())
      out += std::string(out.empty() ? "" : "; ") + list("episodes removed", removed);
    return out.empty() ? "episode inputs changed" : out;
  }

  // The episode inputs of the dataset stage's last successful run, when every part of its
  // fingerprint but the episodes (code, schema, configuration, upstream dataset stages, extra
  // inputs) is what it runs with now; else null.
  static const std::map<std::string, std::string>* ReusableInputs(const DatasetEvaluation& de) {
    if (!de.record || !de.record->ok) return nullptr;
    const FingerprintParts& was = de.record->parts;
    const FingerprintParts& now = de.ev.parts;
    const auto digests = [](const FingerprintParts& p) {
      std::map<std::string, std::string> out;
      for (const auto& [path, in] : p.inputs) out[path] = in.digest;
      return out;
    };
    const bool same = was.stage == now.stage && was.code_version == now.code_version &&
                      was.schema_version == now.schema_version && was.config == now.config &&
                      was.upstream == now.upstream && was.source_digest == now.source_digest &&
                      digests(was) == digests(now);
    return same ? &de.record->episode_inputs : nullptr;
  }

  Outcome ExecuteDataset(DatasetEvaluation& de, const StagePlan& plan) const {
    const std::map<std::string, std::string>* before = ReusableInputs(de);
    for (const auto& ep : *de.episodes) {  // all settled: EvaluateDataset checked
      std::string digest;
      DatasetEpisode input;
      if (EpisodeInput(ep, plan, digest, &input)) {
        if (before) {
          auto was = before->find(ep.ref->id);
          input.changed = was == before->end() || was->second != digest;
        }
        de.inputs.push_back(std::move(input));
      }
    }
    std::map<std::string, UpstreamOutputs> dataset_upstream;
    for (const auto& up : plan.dataset_upstream) {
      // Fresh (EvaluateDataset checked), so its record was stored before this stage runs.
      auto loaded = LoadDatasetRecord(ws_.DatasetRecordDir(), up);
      if (loaded.ok() && loaded->has_value())
        dataset_upstream[up] = OutputsOf(ws_.output_dir, **loaded, false);
    }
    // A failed last run keeps the outputs of the run before it, which are still on disk.
    UpstreamOutputs previous =
        de.record ? OutputsOf(ws_.output_dir, *de.record, false) : UpstreamOutputs{};
    StageRecord rec =
        RunInto(plan.info->name, plan.info->OutputFolder(), de.ev.parts, [&](OutputSink& sink) {
          DatasetContext ctx{de.inputs, ws_.config, sink, std::move(dataset_upstream),
                             std::move(previous)};
          return plan.stage->RunDataset(ctx);
        });
    rec.episode_inputs = de.episode_inputs;
    de.duration_s = rec.duration_s;
    de.warnings = rec.warnings;
    de.metrics = rec.metrics;
    std::vector<OutputRecord> old_outputs;
    if (de.record) old_outputs = de.record->outputs;
    if (!rec.ok) rec.outputs = old_outputs;
    // The outputs are durable before the record that names them is written.
    Status stored = SyncOutputs();
    if (stored.ok()) {
      stored = StoreDatasetRecord(ws_.DatasetRecordDir(), plan.info->name, rec, ws_.RecordTempDir(),
                                  false);
    }
    if (!stored.ok())
      return {ItemState::kFailed, {"cannot write record: " + stored.message()}, "", false};
    if (!rec.ok) return {ItemState::kFailed, {rec.error}, "", false, false, rec.config_error};
    RemoveStaleOutputs(old_outputs, rec.outputs);
    return {ItemState::kFresh, {}, rec.output_digest, false};
  }

 private:
  const Workspace& ws_;
  const Registry& registry_;
  std::vector<StagePlan> plans_;
  int jobs_;
  const IndexReader* index_;
  Progress* progress_ = nullptr;
  const OpenFolder output_dir_{ws_.output_dir};
  // Record files and sources are looked up from these, with short relative paths.
  const OpenFolder manifest_dir_{ws_.ManifestDir()};
  const OpenFolder root_dir_{ws_.root};
  // Per plan: its per-episode upstream stages in name order (the order a fingerprint hashes them).
  std::vector<std::vector<const StageInfo*>> sorted_upstream_ = SortedUpstream(plans_);
  const Prefixes prefixes_ = MakePrefixes(plans_, ws_.episodes);
  mutable std::mutex source_mu_;
  mutable std::map<std::string, std::pair<FileStat, std::string>> source_memo_;
};

int ResolveJobs(const Workspace& ws, int requested) {
  if (requested > 0) return requested;
  const int configured = ws.config["make"]["jobs"].get<int>();
  if (configured > 0) return configured;
  return static_cast<int>(std::max(1U, std::thread::hardware_concurrency()));
}

StatusOr<std::vector<StagePlan>> BuildPlans(const Workspace& ws, const Registry& registry,
                                            const PlanOptions& options) {
  GP_ASSIGN_OR_RETURN(std::vector<Stage*> stages, registry.Closure(options.targets));
  for (const auto& f : options.force_stages) {
    if (!registry.FindStage(f)) return InvalidInput("--force=" + f + ": no such stage");
    if (std::find_if(stages.begin(), stages.end(), [&](Stage* s) { return s->Info().name == f; }) ==
        stages.end()) {
      return InvalidInput("--force=" + f + ": stage is not among the targets");
    }
  }
  std::vector<StagePlan> plans;
  for (Stage* s : stages) {
    StagePlan p;
    p.stage = s;
    p.info = &s->Info();
    for (const auto& key : p.info->config_keys) p.config[key] = LookupDotted(ws.config, key).dump();
    p.forced = options.force_all || options.force_stages.contains(p.info->name);
    for (const auto& up : p.info->upstream) {
      const StageInfo& up_info = registry.FindStage(up)->Info();
      if (up_info.scope == StageScope::kPerEpisode) {
        p.episode_upstream.push_back(&up_info);
      } else {
        p.dataset_upstream.push_back(up);
      }
    }
    plans.push_back(std::move(p));
  }
  return plans;
}

bool HasDatasetStage(const std::vector<StagePlan>& plans) {
  return std::any_of(plans.begin(), plans.end(),
                     [](const StagePlan& p) { return p.info->scope == StageScope::kDataset; });
}

// Episode states for the whole catalog; `selected[i]` says whether episode i was chosen.
struct Catalog {
  std::vector<EpisodeState> episodes;
  std::vector<bool> selected;
};

StatusOr<Catalog> PrepareCatalog(const Workspace& ws, const PlanOptions& options, bool need_all) {
  // Without -e every episode is chosen: no copies of the catalog then.
  std::set<std::string> chosen_ids;
  const bool all = options.episode_patterns.empty();
  if (!all) {
    GP_ASSIGN_OR_RETURN(std::vector<EpisodeRef> chosen,
                        SelectEpisodes(ws.episodes, options.episode_patterns));
    for (const auto& e : chosen) chosen_ids.insert(e.id);
  }
  Catalog c;
  c.episodes.reserve(ws.episodes.size());
  for (const auto& e : ws.episodes) {
    const bool sel = (all || chosen_ids.contains(e.id)) && InShard(e.id, options.shard);
    if (!sel && !need_all) continue;
    EpisodeState st;
    st.ref = &e;
    c.episodes.push_back(std::move(st));
    c.selected.push_back(sel);
  }
  return c;
}

// Selected episodes first, then the rest, each group in catalog order.
std::vector<size_t> SelectedFirst(const std::vector<bool>& selected) {
  std::vector<size_t> order;
  for (size_t i = 0; i < selected.size(); ++i) {
    if (selected[i]) order.push_back(i);
  }
  for (size_t i = 0; i < selected.size(); ++i) {
    if (!selected[i]) order.push_back(i);
  }
  return order;
}

// Counts the item into `summary` when given; lists it otherwise, and when it is not fresh.
void AddItem(ItemStatus item, StatusSummary* summary, std::vector<ItemStatus>& items) {
  if (summary) {
    auto [counts, first] = summary->counts.try_emplace(item.stage);
    if (first) summary->stages.push_back(item.stage);
    ++counts->second[item.state];
    if (item.state == ItemState::kFresh) return;
  }
  items.push_back(std::move(item));
}

// The per-episode items of the selected episodes, stage by stage.
std::vector<ItemStatus> EpisodeItems(const std::vector<StagePlan>& plans, const Catalog& catalog,
                                     StatusSummary* summary) {
  std::vector<ItemStatus> items;
  for (const auto& plan : plans) {
    if (plan.info->scope != StageScope::kPerEpisode) continue;
    for (size_t i = 0; i < catalog.episodes.size(); ++i) {
      const EpisodeState& ep = catalog.episodes[i];
      if (!catalog.selected[i] || !AppliesTo(*plan.info, *ep.ref)) continue;
      if (ep.from_index) {
        AddItem({plan.info->name, ep.ref->id, ItemState::kFresh, {}}, summary, items);
        continue;
      }
      const Outcome& o = ep.outcomes.at(plan.info->name);
      AddItem({plan.info->name, ep.ref->id, o.state, o.reasons}, summary, items);
    }
  }
  return items;
}

// The workspace lock, the state folders and the open run log that a build needs; a dry run
// writes nothing and gets an empty lock. Staging leftovers are cleared when no other make can
// be staging.
StatusOr<WorkspaceLock> BeginRun(const Workspace& ws, const MakeOptions& options, RunLog& log) {
  if (options.dry_run) return WorkspaceLock();
  GP_RETURN_IF_ERROR(PrepareStateDirs(ws));
  const bool shard = options.shard.active();
  GP_ASSIGN_OR_RETURN(WorkspaceLock lock,
                      WorkspaceLock::Acquire(ws.state_dir, shard ? options.shard.ToString() : "",
                                             options.wait_for_lock));
  if (lock.exclusive()) {  // nobody else can be staging now: leftovers are from crashes
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(ws.StagingDir(), ec)) fs::remove_all(e.path(), ec);
  }
  GP_RETURN_IF_ERROR(MakeDirs(ws.RecordTempDir()));
  const std::string tag = shard ? "-shard-" + std::to_string(options.shard.index) + "-of-" +
                                      std::to_string(options.shard.count)
                                : "";
  GP_RETURN_IF_ERROR(log.Open(ws.RunLogDir(), tag));
  return lock;
}

// The run log's line for a stage that ran and succeeded.
nlohmann::json RunEntry(const std::string& stage, const std::string& episode,
                        const std::string& reason, const StageRecord& rec) {
  nlohmann::json entry = {{"stage", stage},
                          {"episode", episode},
                          {"decision", "run"},
                          {"reason", reason},
                          {"duration_s", rec.duration_s}};
  if (!rec.warnings.empty()) entry["warnings"] = rec.warnings;
  if (!rec.metrics.is_null()) entry["metrics"] = rec.metrics;
  return entry;
}

// Episode records waiting to be written, committed in batches. A batch's durable point is one
// SyncFilesystem of the outputs its episodes committed; only then are their records written. So
// after a crash at any moment a record names only outputs that are durable (its items are fresh
// and right) or is the older one (its items are stale: the outputs it names were replaced or
// removed, which the digest check sees), and a record lost or torn with the machine is stale or
// unreadable, never fresh. Records themselves are made durable by the next batch's sync or by
// Finish.
class CommitBatch {
 public:
  using OnFailure = std::function<void(EpisodeState&, const Status&)>;
  CommitBatch(const Runner& runner, size_t max_episodes, double max_interval_s, OnFailure failed)
      : runner_(runner),
        max_episodes_(max_episodes),
        max_interval_s_(max_interval_s),
        failed_(std::move(failed)),
        last_commit_(Clock::now()) {}

  // Queues the episode's record; commits the batch when it is full or the last commit is
  // `max_interval_s` old. Safe from any worker.
  void Add(EpisodeState& ep) {
    std::vector<EpisodeState*> batch;
    {
      std::lock_guard<std::mutex> lock(mu_);
      pending_.push_back(&ep);
      const double since = std::chrono::duration<double>(Clock::now() - last_commit_).count();
      if (pending_.size() < max_episodes_ && since < max_interval_s_) return;
      batch.swap(pending_);
      last_commit_ = Clock::now();
    }
    Commit(batch);
  }

  // Called by the worker of `ep` when one of its items has finished: once `max_interval_s` has
  // passed since the last commit, commits the queue together with `ep`'s record as it stands, so
  // a crash in an episode of long stages loses at most that long of its finished work.
  void AddPartial(EpisodeState& ep) {
    std::vector<EpisodeState*> batch;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (std::chrono::duration<double>(Clock::now() - last_commit_).count() < max_interval_s_) {
        return;
      }
      batch.swap(pending_);
      last_commit_ = Clock::now();
    }
    batch.push_back(&ep);  // only its worker touches it, and that worker is here
    Commit(batch);
  }

  // Commits what is queued and makes every record written so far durable.
  void Finish() {
    std::vector<EpisodeState*> batch;
    {
      std::lock_guard<std::mutex> lock(mu_);
      batch.swap(pending_);
    }
    Commit(batch);
    std::lock_guard<std::mutex> lock(commit_mu_);
    if (!records_unsynced_) return;
    if (Status s = runner_.SyncRecords(); !s.ok()) failed_(sync_failure_, s);
    records_unsynced_ = false;
  }

 private:
  void Commit(const std::vector<EpisodeState*>& batch) {
    if (batch.empty()) return;
    std::lock_guard<std::mutex> lock(commit_mu_);  // batches commit one at a time, in order
    const bool outputs = std::any_of(batch.begin(), batch.end(),
                                     [](const EpisodeState* ep) { return ep->wrote_outputs; });
    if (outputs) {
      if (Status s = runner_.SyncOutputs(); !s.ok()) {
        for (EpisodeState* ep : batch) failed_(*ep, s);  // records stay unwritten: stale
        return;
      }
    }
    for (EpisodeState* ep : batch) {
      Status s = runner_.StoreRecord(*ep);
      if (!s.ok()) failed_(*ep, s.WithContext("cannot write manifest record"));
      records_unsynced_ = true;
    }
  }

  const Runner& runner_;
  const size_t max_episodes_;
  const double max_interval_s_;
  OnFailure failed_;
  std::mutex mu_;  // guards pending_ and last_commit_
  std::vector<EpisodeState*> pending_;
  Clock::time_point last_commit_;
  std::mutex commit_mu_;  // guards records_unsynced_
  bool records_unsynced_ = false;
  EpisodeState sync_failure_;  // stands for "no one episode" in a failure of the last sync
};

// One `make` over a catalog: what it decides and does for each item, and the tallies, streams
// and stop flag that the episode workers share.
class MakeRun {
 public:
  MakeRun(const Workspace& ws, const Runner& runner, const MakeOptions& options, RunLog& log,
          size_t n_selected)
      : runner_(runner),
        options_(options),
        out_(options.out ? *options.out : std::cout),
        err_(options.err ? *options.err : std::cerr),
        log_(log),
        progress_(err_, n_selected, options.tty_progress,
                  ws.config["make"]["progress_interval_s"].get<double>(), "episodes"),
        commits_(runner, ws.config["make"]["commit_batch"].get<size_t>(),
                 ws.config["make"]["commit_interval_s"].get<double>(),
                 [this](EpisodeState& ep, const Status& s) { CommitFailed(ep, s); }) {
    if (!options.dry_run) progress_.StartTicker();
  }

  Progress& progress() { return progress_; }

  // Every per-episode stage of every episode. Selected episodes go first so that progress and a
  // stop at a failure apply to them; the rest are only checked, for the dataset stages. A dry run
  // prints its plan, in catalog order.
  [[nodiscard]] Status BuildEpisodes(Catalog& catalog);

  // The dataset stages, in dependency order, once the episodes are settled.
  void BuildDatasetStages(const Catalog& catalog);

  MakeSummary Finish(Clock::time_point started);

  // The next workspace index: the entries this run can vouch for, and the old entries of the
  // episodes it did not look at. Written only when it differs from the one read.
  void WriteIndex(const Workspace& ws, const Catalog& catalog) const;

 private:
  void CommitFailed(EpisodeState& ep, const Status& s);
  void CountFreshEpisode(const EpisodeState& ep);
  std::string ProcessEpisode(EpisodeState& ep, bool selected);
  std::string ProcessItem(EpisodeState& ep, const StagePlan& plan, bool selected);
  std::string CountPlanned(const std::string& stage, const std::string& episode,
                           const Outcome& outcome);
  void SettleWithoutRunning(EpisodeState& ep, const std::string& stage, const Evaluation& ev);
  void ReportRun(const EpisodeState& ep, const std::string& stage, const std::string& reason,
                 const Outcome& outcome);
  void CountUpToDate(const std::string& stage);
  void EpisodeDone();
  Outcome BuildDatasetStage(const Catalog& catalog, const StagePlan& plan,
                            const std::map<std::string, Outcome>& dataset_outcomes);
  Outcome RunDatasetStage(Runner::DatasetEvaluation& de, const StagePlan& plan,
                          const std::string& reason);
  // Callers hold mu_.
  void PrintFailed(const std::string& stage, const std::string& episode, const std::string& why);

  const Runner& runner_;
  const MakeOptions& options_;
  std::ostream& out_;  // dry-run plan
  std::ostream& err_;  // progress, failures, warnings
  RunLog& log_;
  Progress progress_;
  std::mutex mu_;  // guards summary_, up_to_date_per_stage_, out_ and err_ while episodes build
  MakeSummary summary_;
  std::map<std::string, size_t> up_to_date_per_stage_;
  std::atomic<bool> stop_{false};
  bool stopped_ = false;  // stop_ once the selected episodes are done
  std::atomic<size_t> done_{0};
  CommitBatch commits_;  // last: its failure callback uses the members above
};

Status MakeRun::BuildEpisodes(Catalog& catalog) {
  const std::vector<size_t> order = SelectedFirst(catalog.selected);
  const auto n_selected =
      static_cast<size_t>(std::count(catalog.selected.begin(), catalog.selected.end(), true));
  std::vector<std::string> plan_lines(catalog.episodes.size());
  auto process = [&](size_t k) {
    const size_t i = order[k];
    plan_lines[i] = ProcessEpisode(catalog.episodes[i], catalog.selected[i]);
  };
  const auto jobs = static_cast<size_t>(runner_.jobs());
  Status s = ParallelFor(n_selected, jobs, process, &stop_);
  stopped_ = stop_.load();
  if (s.ok() && !stopped_) {
    s = ParallelFor(order.size() - n_selected, jobs, [&](size_t k) { process(n_selected + k); });
  }
  commits_.Finish();  // dataset stages read the records, and a run ends durable
  progress_.Finish();
  for (const auto& lines : plan_lines) out_ << lines;
  return s;
}

// Returns the episode's dry-run plan lines.
std::string MakeRun::ProcessEpisode(EpisodeState& ep, bool selected) {
  if (runner_.SettleFromIndex(ep, selected)) {
    if (selected) CountFreshEpisode(ep);
    return "";
  }
  runner_.LoadRecord(ep);
  const bool build = selected && !options_.dry_run;
  std::string plan_lines;
  for (const auto& plan : runner_.plans()) {
    if (plan.info->scope != StageScope::kPerEpisode) continue;
    if (AppliesTo(*plan.info, *ep.ref)) {
      plan_lines += ProcessItem(ep, plan, selected);
    } else if (build) {
      runner_.ForgetStage(ep, plan.info->name);
    }
  }
  if (build && ep.dirty) commits_.Add(ep);
  if (selected) EpisodeDone();
  return plan_lines;
}

void MakeRun::CountFreshEpisode(const EpisodeState& ep) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& plan : runner_.plans()) {  // settled from the index: every stage fresh
      if (plan.info->scope != StageScope::kPerEpisode || !AppliesTo(*plan.info, *ep.ref)) continue;
      ++summary_.up_to_date;
      ++up_to_date_per_stage_[plan.info->name];
    }
  }
  EpisodeDone();
}

// A batch whose record could not be written: its items are not done (a later make redoes them).
void MakeRun::CommitFailed(EpisodeState& ep, const Status& s) {
  std::lock_guard<std::mutex> lock(mu_);
  ++summary_.failed;
  PrintFailed("commit", ep.ref ? ep.ref->id : "(all)", s.message());
  log_.Write({{"decision", "failed"},
              {"episode", ep.ref ? ep.ref->id : ""},
              {"reason", "commit"},
              {"error", s.message()}});
  if (!options_.keep_going) stop_ = true;
}

void MakeRun::WriteIndex(const Workspace& ws, const Catalog& catalog) const {
  const IndexReader* old = runner_.index();
  // Unchanged when every episode was settled from it and it holds no one else.
  const bool unchanged = old->size() == catalog.episodes.size() &&
                         std::all_of(catalog.episodes.begin(), catalog.episodes.end(),
                                     [](const EpisodeState& ep) { return ep.from_index; });
  if (unchanged) return;
  IndexWriter next;
  next.Reserve(old->bytes());
  std::unordered_set<std::string_view> seen;
  seen.reserve(catalog.episodes.size());
  for (const EpisodeState& ep : catalog.episodes) {
    seen.insert(ep.ref->id);
    if (ep.from_index) {
      next.AddRaw(old->Raw(ep.ref->id));
    } else if (std::optional<IndexEntry> entry = runner_.NextIndexEntry(ep)) {
      (void)next.Add(*entry);  // one it cannot hold is judged from its record next time
    }
  }
  for (const EpisodeRef& e : ws.episodes) {
    if (seen.contains(e.id)) continue;
    const std::string_view raw = old->Raw(e.id);
    if (!raw.empty()) next.AddRaw(raw);
  }
  next.Write(ws.IndexPath(), ws.RecordTempDir()).IgnoreError();  // only a cache
}

// Decides what one stage of one episode needs and does it; returns its dry-run plan line.
std::string MakeRun::ProcessItem(EpisodeState& ep, const StagePlan& plan, bool selected) {
  const std::string& stage = plan.info->name;
  const Evaluation ev = runner_.Evaluate(ep, plan, options_.dry_run, selected);
  ep.outcomes[stage] = ev.outcome;
  if (!selected) return "";
  if (ev.outcome.state == ItemState::kFresh) {
    CountUpToDate(stage);
    return "";
  }
  if (options_.dry_run) {
    ep.outcomes[stage].planned = ev.outcome.state != ItemState::kBlocked;
    return CountPlanned(stage, ep.ref->id, ev.outcome);
  }
  if (!ev.can_run || stop_.load()) {
    SettleWithoutRunning(ep, stage, ev);
    return "";
  }
  ep.outcomes[stage] = runner_.Execute(ep, plan, ev.parts);
  ReportRun(ep, stage, JoinReasons(ev.outcome.reasons), ep.outcomes[stage]);
  commits_.AddPartial(ep);
  return "";
}

std::string MakeRun::CountPlanned(const std::string& stage, const std::string& episode,
                                  const Outcome& outcome) {
  std::lock_guard<std::mutex> lock(mu_);
  if (outcome.state == ItemState::kBlocked) {
    ++summary_.blocked;
    return "blocked   " + stage + " " + episode + ": " + FirstReason(outcome) + "\n";
  }
  ++summary_.would_run;
  return "would run " + stage + " " + episode + ": " + JoinReasons(outcome.reasons) + "\n";
}

// An item that does not run: blocked by a failed upstream, failed before it could run (an
// unreadable source), or left because the run is stopping (neither counted nor logged then).
void MakeRun::SettleWithoutRunning(EpisodeState& ep, const std::string& stage,
                                   const Evaluation& ev) {
  const ItemState state = ev.outcome.state;
  if (state == ItemState::kFailed) runner_.RecordFailure(ep, stage, ev);
  const std::string why = FirstReason(ev.outcome);
  std::lock_guard<std::mutex> lock(mu_);
  if (state == ItemState::kFailed) {
    ++summary_.failed;
    PrintFailed(stage, ep.ref->id, why);
    log_.Write(
        {{"stage", stage}, {"episode", ep.ref->id}, {"decision", "failed"}, {"reason", why}});
    if (!options_.keep_going) stop_ = true;
  } else if (state == ItemState::kBlocked) {
    ++summary_.blocked;
    log_.Write(
        {{"stage", stage}, {"episode", ep.ref->id}, {"decision", "blocked"}, {"reason", why}});
  }
}

void MakeRun::ReportRun(const EpisodeState& ep, const std::string& stage, const std::string& reason,
                        const Outcome& outcome) {
  const StageRecord& rec = ep.record->stages.at(stage);
  progress_.AddStageTime(stage, rec.duration_s);
  std::lock_guard<std::mutex> lock(mu_);
  if (outcome.state == ItemState::kFresh) {
    ++summary_.built;
    // Shown once, when the work is done; the record keeps them for `status` and the report.
    for (const std::string& w : rec.warnings) {
      progress_.Print("warning: " + stage + " " + ep.ref->id + ": " + w + "\n");
    }
    log_.Write(RunEntry(stage, ep.ref->id, reason, rec));
    return;
  }
  ++summary_.failed;
  if (outcome.config_error) ++summary_.failed_on_config;
  const std::string why = FirstReason(outcome);
  PrintFailed(stage, ep.ref->id, why);
  log_.Write({{"stage", stage},
              {"episode", ep.ref->id},
              {"decision", "failed"},
              {"reason", reason},
              {"error", why},
              {"duration_s", rec.duration_s}});
  if (!options_.keep_going) stop_ = true;
}

void MakeRun::PrintFailed(const std::string& stage, const std::string& episode,
                          const std::string& why) {
  progress_.Print("FAILED " + stage + " " + episode + ": " + why + "\n");
}

void MakeRun::CountUpToDate(const std::string& stage) {
  std::lock_guard<std::mutex> lock(mu_);
  ++summary_.up_to_date;
  ++up_to_date_per_stage_[stage];
}

void MakeRun::EpisodeDone() {
  const size_t done = ++done_;
  size_t built = 0;
  size_t failed = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    built = summary_.built;
    failed = summary_.failed;
  }
  progress_.Update(done, built, failed);
}

void MakeRun::BuildDatasetStages(const Catalog& catalog) {
  std::map<std::string, Outcome> dataset_outcomes;
  for (const auto& plan : runner_.plans()) {
    if (plan.info->scope != StageScope::kDataset) continue;
    Outcome o = BuildDatasetStage(catalog, plan, dataset_outcomes);
    dataset_outcomes[plan.info->name] = std::move(o);
  }
}

Outcome MakeRun::BuildDatasetStage(const Catalog& catalog, const StagePlan& plan,
                                   const std::map<std::string, Outcome>& dataset_outcomes) {
  const std::string& stage = plan.info->name;
  if (options_.shard.active() || stopped_) {
    ++summary_.waiting;
    return {ItemState::kWaiting, {}, "", true};
  }
  auto de = runner_.EvaluateDataset(catalog.episodes, plan, dataset_outcomes, options_.dry_run);
  const Outcome& o = de.ev.outcome;
  const std::string reason = JoinReasons(o.reasons);
  if (o.state == ItemState::kFresh) {
    CountUpToDate(stage);
  } else if (o.state == ItemState::kWaiting || !de.ev.can_run) {
    ++summary_.waiting;
    out_ << "waiting   " << stage << ": " << reason << "\n";
  } else if (options_.dry_run) {
    ++summary_.would_run;
    out_ << "would run " << stage << ": " << reason << "\n";
    Outcome planned = o;
    planned.planned = true;
    return planned;
  } else {
    return RunDatasetStage(de, plan, reason);
  }
  return o;
}

Outcome MakeRun::RunDatasetStage(Runner::DatasetEvaluation& de, const StagePlan& plan,
                                 const std::string& reason) {
  const std::string& stage = plan.info->name;
  Outcome o = runner_.ExecuteDataset(de, plan);
  if (o.state == ItemState::kFresh) {
    ++summary_.built;
    nlohmann::json entry = {
        {"stage", stage}, {"decision", "run"}, {"reason", reason}, {"duration_s", de.duration_s}};
    if (!de.warnings.empty()) entry["warnings"] = de.warnings;
    if (!de.metrics.is_null()) entry["metrics"] = de.metrics;
    log_.Write(entry);
  } else {
    ++summary_.failed;
    if (o.config_error) ++summary_.failed_on_config;
    progress_.Print("FAILED " + stage + ": " + o.reasons.front() + "\n");
    log_.Write({{"stage", stage},
                {"decision", "failed"},
                {"reason", reason},
                {"error", o.reasons.front()}});
  }
  return o;
}

MakeSummary MakeRun::Finish(Clock::time_point started) {
  progress_.Summary();
  for (const auto& [stage, n] : up_to_date_per_stage_) {
    log_.Write({{"stage", stage}, {"decision", "up_to_date"}, {"count", n}});
  }
  summary_.seconds = std::chrono::duration<double>(Clock::now() - started).count();
  summary_.run_log = log_.path().string();
  log_.Write({{"event", "end"},
              {"built", summary_.built},
              {"up_to_date", summary_.up_to_date},
              {"failed", summary_.failed},
              {"blocked", summary_.blocked},
              {"waiting", summary_.waiting},
              {"seconds", summary_.seconds}});
  return summary_;
}

}  // namespace

StatusOr<std::vector<ItemStatus>> Engine::Status(const PlanOptions& options) const {
  return Judge(options, nullptr);
}

StatusOr<StatusSummary> Engine::Summarize(const PlanOptions& options) const {
  StatusSummary summary;
  GP_ASSIGN_OR_RETURN(summary.not_fresh, Judge(options, &summary));
  return summary;
}

StatusOr<std::vector<ItemStatus>> Engine::Judge(const PlanOptions& options,
                                                StatusSummary* summary) const {
  GP_ASSIGN_OR_RETURN(std::vector<StagePlan> plans, BuildPlans(ws_, registry_, options));
  const bool dataset = HasDatasetStage(plans) && !options.shard.active();
  GP_ASSIGN_OR_RETURN(Catalog catalog, PrepareCatalog(ws_, options, dataset));
  const IndexReader index = IndexReader::Load(ws_.IndexPath());
  Runner runner(ws_, registry_, plans, ResolveJobs(ws_, options.jobs), &index);
  const auto jobs = static_cast<size_t>(runner.jobs());
  GP_RETURN_IF_ERROR(ParallelFor(catalog.episodes.size(), jobs, [&](size_t i) {
    EpisodeState& ep = catalog.episodes[i];
    if (runner.SettleFromIndex(ep, catalog.selected[i])) return;
    runner.LoadRecord(ep);
    for (const auto& plan : plans) {
      if (plan.info->scope != StageScope::kPerEpisode || !AppliesTo(*plan.info, *ep.ref)) continue;
      ep.outcomes[plan.info->name] = runner.Evaluate(ep, plan, false, catalog.selected[i]).outcome;
    }
  }));
  std::vector<ItemStatus> items = EpisodeItems(plans, catalog, summary);
  std::map<std::string, Outcome> dataset_outcomes;
  for (const auto& plan : plans) {
    if (plan.info->scope != StageScope::kDataset) continue;
    Outcome o;
    if (options.shard.active()) {
      o = {ItemState::kWaiting, {"dataset stages do not run under --shard"}, "", true};
    } else {
      o = runner.EvaluateDataset(catalog.episodes, plan, dataset_outcomes, true).ev.outcome;
    }
    AddItem({plan.info->name, "", o.state, o.reasons}, summary, items);
    dataset_outcomes[plan.info->name] = o;
  }
  return items;
}

StatusOr<MakeSummary> Engine::Make(const MakeOptions& options) const {
  const auto started = Clock::now();
  GP_ASSIGN_OR_RETURN(std::vector<StagePlan> plans, BuildPlans(ws_, registry_, options));
  const bool dataset = HasDatasetStage(plans) && !options.shard.active();
  GP_ASSIGN_OR_RETURN(Catalog catalog, PrepareCatalog(ws_, options, dataset));
  WorkspaceLock lock;  // declared first: released after the run log is closed
  RunLog log;
  GP_ASSIGN_OR_RETURN(lock, BeginRun(ws_, options, log));
  const IndexReader index = IndexReader::Load(ws_.IndexPath());
  Runner runner(ws_, registry_, plans, ResolveJobs(ws_, options.jobs), &index);
  const auto n_selected =
      static_cast<size_t>(std::count(catalog.selected.begin(), catalog.selected.end(), true));
  log.Write({{"event", "start"},
             {"episodes", n_selected},
             {"stages", registry_.StageNames()},
             {"jobs", runner.jobs()},
             {"shard", options.shard.ToString()}});
  MakeRun run(ws_, runner, options, log, n_selected);
  runner.set_progress(&run.progress());
  GP_RETURN_IF_ERROR(run.BuildEpisodes(catalog));
  run.BuildDatasetStages(catalog);
  if (!options.dry_run) run.WriteIndex(ws_, catalog);
  return run.Finish(started);
}

StatusOr<CleanResult> Engine::Clean(const CleanOptions& options) const {
  for (const auto& s : options.stages) {
    if (!registry_.FindStage(s)) return InvalidInput("clean " + s + ": no such stage");
  }
  GP_ASSIGN_OR_RETURN(std::vector<EpisodeRef> chosen,
                      SelectEpisodes(ws_.episodes, options.episodes));
  CleanResult result;
  std::error_code ec;
  if (!fs::exists(ws_.state_dir, ec)) return result;
  std::optional<WorkspaceLock> lock;
  if (!options.dry_run) {
    GP_ASSIGN_OR_RETURN(lock, WorkspaceLock::Acquire(ws_.state_dir, "", options.wait_for_lock));
    GP_RETURN_IF_ERROR(MakeDirs(ws_.RecordTempDir()));
  }
  auto wanted = [&](const std::string& s) {
    return options.stages.empty() ||
           std::find(options.stages.begin(), options.stages.end(), s) != options.stages.end();
  };
  auto remove_output = [&](const std::string& path) {
    if (options.dry_run ? fs::exists(ws_.output_dir / path, ec)
                        : fs::remove(ws_.output_dir / path, ec)) {
      result.files.push_back(path);
    }
  };
  for (const auto& e : chosen) {
    auto rec = LoadEpisodeRecord(ws_.ManifestDir(), e.id);
    if (!rec.ok()) {  // unreadable record: drop it, its outputs are re-derived on the next make
      if (!options.dry_run) fs::remove(EpisodeRecordPath(ws_.ManifestDir(), e.id), ec);
      continue;
    }
    if (!rec->has_value()) continue;
    EpisodeRecord& r = **rec;
    for (auto it = r.stages.begin(); it != r.stages.end();) {
      if (!wanted(it->first)) {
        ++it;
        continue;
      }
      for (const auto& o : it->second.outputs) remove_output(o.path);
      it = r.stages.erase(it);
    }
    if (!options.dry_run) {
      GP_RETURN_IF_ERROR(StoreEpisodeRecord(ws_.ManifestDir(), r, ws_.RecordTempDir()));
    }
  }
  if (!options.episodes.empty()) return result;
  for (const Stage* s : registry_.TopoOrder()) {
    if (s->Info().scope != StageScope::kDataset || !wanted(s->Info().name)) continue;
    auto rec = LoadDatasetRecord(ws_.DatasetRecordDir(), s->Info().name);
    if (rec.ok() && rec->has_value()) {
      for (const auto& o : (*rec)->outputs) remove_output(o.path);
    }
    if (!options.dry_run) fs::remove(ws_.DatasetRecordDir() / (s->Info().name + ".json"), ec);
  }
  return result;
}

}  // namespace giftprep

#include "stages/report/report_stage.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/json_file.h"
#include "pipeline/parallel.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/affordance_doc.h"
#include "stages/cache/cache_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/goal_masks/goal_masks_doc.h"
#include "stages/report/checks.h"
#include "stages/report/measure.h"
#include "stages/report/report_html.h"
#include "stages/report/report_options.h"
#include "stages/report/thumbnail.h"

namespace giftprep::report {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char kMeasurementsFile[] = "measurements.json";

std::vector<std::string> WithOptional(const Registry& registry, std::vector<std::string> base) {
  for (const char* s : kOptionalUpstream) {
    if (registry.FindStage(s)) base.emplace_back(s);
  }
  return base;
}

size_t Jobs(const DatasetContext& ctx) {
  const json& j = ctx.Option("make.jobs");
  if (j.is_number_integer() && j.get<int64_t>() > 0) return static_cast<size_t>(j.get<int64_t>());
  return std::max(1U, std::thread::hardware_concurrency());
}

// ---------------------------------------------------------------- report_episode (per episode)

class ReportEpisodeStage : public Stage {
 public:
  explicit ReportEpisodeStage(const Registry& registry) {
    info_.name = "report_episode";
    info_.code_version = kReportCodeVersion;
    info_.schema_version = "report_episode/1";
    // The only threshold a measurement depends on: counting saturated values needs the level.
    info_.config_keys = {"report.features.saturation_level"};
    info_.upstream =
        WithOptional(registry, {"replay", "goal_masks", "affordance", "teacher_features", "cache"});
    info_.output_folder = "report";
  }
  const StageInfo& Info() const override { return info_; }
  Status RunEpisode(EpisodeContext& ctx) override {
    GP_ASSIGN_OR_RETURN(const ReportOptions opt, ParseReportOptions(ctx.Option("report")));
    MeasureOptions mo;
    mo.saturation_level = opt.saturation_level;
    json m = MeasureEpisode(ctx.episode.id, ctx.upstream, mo);
    if (m.is_null()) return Status::Ok();  // not an episode of any root stage
    const fs::path path =
        ctx.sink.StagePath("episodes/" + ctx.episode.id + "/" + kMeasurementsFile);
    return WriteFileAtomic(path, m.dump(1) + "\n", path.parent_path());
  }

 private:
  StageInfo info_;
};

// ---------------------------------------------------------------- report (dataset)

// What re-verifying one episode's files found.
struct Integrity {
  size_t files = 0;
  uint64_t bytes = 0;
  fs::path cache_file;
  std::string cache_label;     // its path under <output_dir>
  std::string cache_recorded;  // digest recorded when the cache stage committed it
};

// `label`: the file's path under <output_dir>, as the stage committed it.
void VerifyFile(const std::string& stage, const fs::path& file, const std::string& label,
                const std::string& recorded, bool hash, EpisodeResult& r, Integrity& in) {
  const std::string& id = r.id;
  const bool is_cache = stage == "cache";
  const std::string check = is_cache ? "cache_integrity" : "artifact_integrity";
  r.Ran(check);
  std::error_code ec;
  const uintmax_t size = fs::file_size(file, ec);
  if (ec) {
    r.Add(check, label + ": missing (it was committed when " + stage +
                     " built it); `giftprep make` rebuilds it");
    return;
  }
  ++in.files;
  in.bytes += size;
  if (hash) {
    auto digest = HashFile(file);
    if (!digest.ok()) {
      r.Add(check, label + ": cannot be read: " + digest.status().message());
      return;
    }
    if (is_cache) {
      in.cache_file = file;
      in.cache_label = label;
      in.cache_recorded = recorded;
    }
    if (*digest != recorded) {
      // This run's make re-hashed every output whose size, mtime or inode changed and rebuilt
      // those that differ, so a mismatch seen here is one the stat cache cannot see.
      r.Add(check, label + ": content digest " + digest->substr(0, 16) + "… differs from the " +
                       recorded.substr(0, 16) +
                       "… recorded when it was built; its size, mtime and inode are unchanged, "
                       "so `giftprep make` trusts it (silent corruption, or a tool that restores "
                       "mtimes). Rebuild it: giftprep make --force=" +
                       stage + " -e " + id);
    }
  }
  if (file.extension() == ".safetensors") {
    auto st = SafetensorsFile::Open(file);
    if (!st.ok()) r.Add(check, label + ": invalid safetensors header: " + st.status().message());
  }
}

void Examine(const DatasetEpisode& de, const ReportOptions& opt, EpisodeResult& r, Integrity& in) {
  r.id = de.episode.id;
  r.Ran("build_failures");  // every episode either built or failed
  const auto m = de.upstream.find("report_episode");
  const fs::path mpath = m == de.upstream.end() ? fs::path() : m->second.Find(kMeasurementsFile);
  if (!de.ok) {
    r.status = "failed";
    r.error = de.error;
    EvaluateFailure(r);
  } else if (mpath.empty()) {
    r.status = "no_artifact";
  } else if (auto doc = ReadJsonFile(mpath); !doc.ok()) {
    r.Add("schema_conformance", doc.status().message());
  } else {
    r.measurements = std::move(*doc);
    r.instruction = r.measurements.value("instruction", "");
    if (!r.measurements.value("excluded", json()).is_null()) {
      r.status = "excluded";
    } else {
      r.frames = r.measurements.value("frames", int64_t{0});
      EvaluateMeasurements(opt, r);
    }
  }
  // Every committed file, failed episodes' partial outputs included: cache files always (the
  // training reads them), the other artifacts unless report.verify_digests is off.
  for (const auto& [stage, up] : de.upstream) {
    const bool hash = stage == "cache" || opt.verify_artifact_digests;
    for (size_t k = 0; k < up.files.size() && k < up.file_digests.size(); ++k) {
      VerifyFile(stage, up.files[k], up.relative_paths[k], up.file_digests[k], hash, r, in);
    }
  }
  if (!opt.verify_artifact_digests && !r.ran.contains("artifact_integrity")) {
    r.NotApplicable("artifact_integrity", "report.verify_digests is false");
  }
}

// One episode's entry of cache/index.json against its committed cache file.
void CheckIndexEntry(const cache::CacheIndexEntry& e, const fs::path& dir, const Integrity& in,
                     EpisodeResult& r) {
  std::error_code ec;
  if (!fs::equivalent(dir / e.path, in.cache_file, ec)) {
    r.Add("cache_integrity",
          "cache/index.json path '" + e.path + "' is not its committed file " + in.cache_label);
  }
  const uintmax_t size = fs::file_size(in.cache_file, ec);
  if (!ec && e.bytes != size) {
    r.Add("cache_integrity", "cache/index.json says " + std::to_string(e.bytes) +
                                 " bytes, the file has " + std::to_string(size));
  }
  if (e.digest != in.cache_recorded) {
    r.Add("cache_integrity", "cache/index.json digest " + e.digest.substr(0, 16) +
                                 "… is not the one the cache stage recorded (" +
                                 in.cache_recorded.substr(0, 16) + "…): the index is out of date");
  }
  if (r.status == "checked" && e.frames != static_cast<uint64_t>(r.frames)) {
    r.Add("cache_integrity", "cache/index.json says " + std::to_string(e.frames) +
                                 " frames, the episode has " + std::to_string(r.frames));
  }
}

// cache/index.json against the cache files: entries, paths, sizes, digests, frames, totals.
json CheckIndex(const DatasetContext& ctx, std::vector<EpisodeResult>& results,
                const std::vector<Integrity>& integrity, json& dataset_findings) {
  json summary = {{"index", "cache/index.json"}};
  auto up = ctx.dataset_upstream.find("cache_index");
  fs::path path;
  std::string recorded;
  if (up != ctx.dataset_upstream.end()) {
    for (size_t k = 0; k < up->second.files.size(); ++k) {
      if (up->second.files[k].filename() == "index.json") {
        path = up->second.files[k];
        recorded = up->second.file_digests[k];
      }
    }
  }
  if (path.empty()) {
    dataset_findings.push_back("cache/index.json: not committed (cache_index wrote nothing)");
    return summary;
  }
  auto digest = HashFile(path);
  if (!digest.ok()) {
    dataset_findings.push_back("cache/index.json: " + digest.status().message());
    return summary;
  }
  summary["digest_matches_record"] = *digest == recorded;
  if (*digest != recorded) {
    dataset_findings.push_back("cache/index.json: content digest " + digest->substr(0, 16) +
                               "… differs from the " + recorded.substr(0, 16) +
                               "… recorded when it was built (rebuild: giftprep make "
                               "--force=cache_index)");
  }
  StatusOr<json> text = ReadJsonFile(path);
  StatusOr<cache::CacheIndexDoc> index =
      text.ok() ? cache::ParseCacheIndex(*text, "cache/index.json") : text.status();
  if (!index.ok()) {
    dataset_findings.push_back(index.status().message());
    return summary;
  }
  std::map<std::string, const cache::CacheIndexEntry*> entries;
  for (const cache::CacheIndexEntry& e : index->episodes) entries[e.episode_id] = &e;
  const fs::path dir = path.parent_path();
  uint64_t frames = 0, bytes = 0;
  size_t matched = 0;
  for (size_t i = 0; i < results.size(); ++i) {
    EpisodeResult& r = results[i];
    const Integrity& in = integrity[i];
    auto it = entries.find(r.id);
    if (in.cache_file.empty()) {
      if (it != entries.end()) {
        r.Add("cache_integrity", "cache/index.json lists it, but no cache file is committed");
        entries.erase(it);
      }
      continue;
    }
    if (it == entries.end()) {
      r.Add("cache_integrity",
            "its cache file " + in.cache_label + " is not listed in cache/index.json");
      continue;
    }
    CheckIndexEntry(*it->second, dir, in, r);
    ++matched;
    frames += it->second->frames;
    bytes += it->second->bytes;
    entries.erase(it);
  }
  for (const auto& [id, e] : entries) {
    dataset_findings.push_back("cache/index.json lists " + id +
                               ", which is not an episode with a committed cache file");
  }
  if (index->total_frames != frames || index->total_bytes != bytes) {
    dataset_findings.push_back(
        "cache/index.json totals " +
        json{{"frames", index->total_frames}, {"bytes", index->total_bytes}}.dump() +
        " differ from its entries (" + std::to_string(frames) + " frames, " +
        std::to_string(bytes) + " bytes)");
  }
  summary["entries"] = index->episodes.size();
  summary["entries_matched"] = matched;
  summary["frames"] = frames;
  summary["bytes"] = bytes;
  summary["teacher_id"] = index->shape ? json(index->shape->teacher_id) : json();
  summary["views"] = index->shape ? json(index->shape->views) : json();
  return summary;
}

std::string ThresholdText(const std::string& check, const ReportOptions& o) {
  auto n = [](double v) { return json(v).dump(); };
  if (check == "goal_mask_empty")
    return "max_empty_fraction " + n(o.max_empty_fraction) +
           (o.mask_views.empty() ? "" : " on " + json(o.mask_views).dump());
  if (check == "anchor_late") return "max_frame_fraction " + n(o.max_anchor_frame_fraction);
  if (check == "rot6d_decode") return "max_decode_error " + n(o.max_decode_error);
  if (check == "grasp_distance")
    return "[" + n(o.min_grasp_distance) + ", " + n(o.max_grasp_distance) + "] m";
  if (check == "closure_consistency")
    return "max_mismatch_fraction " + n(o.max_closure_mismatch_fraction);
  if (check == "pose_jumps")
    return n(o.max_translation_step) + " m, " + n(o.max_rotation_step) + " rad per step";
  if (check == "pose_quality")
    return "inlier ratio >= " + n(o.min_inlier_ratio) + ", RMSE <= " + n(o.max_rmse) +
           " m, unconfident frames <= " + n(o.max_unconfident_fraction) + " (relevant entities)";
  if (check == "features_fp16_saturation")
    return "level " + n(o.saturation_level) + " x 65504, tolerance " + n(o.max_saturated_fraction);
  if (check == "artifact_integrity" && !o.verify_artifact_digests) return "headers only";
  return "";
}

// frames_checked: the episodes measured with frames, and a dataset finding when there is none.
size_t EpisodesWithFrames(const std::vector<EpisodeResult>& results, json& findings) {
  size_t with_frames = 0;
  for (const EpisodeResult& r : results) with_frames += r.status == "checked" && r.frames > 0;
  if (with_frames == 0) {
    findings.push_back("no frame was checked: " + std::to_string(results.size()) +
                       " episode(s) listed, none built with frames (`giftprep status` lists the "
                       "episodes; is sources[].kind right for the files?)");
  }
  return with_frames;
}

json Aggregate(const std::vector<EpisodeResult>& results, const json& cache_findings,
               const ReportOptions& opt) {
  json checks = json::array();
  json no_frames = json::array();
  const size_t with_frames = EpisodesWithFrames(results, no_frames);
  for (const CheckDef& c : Checks()) {
    json failing = json::array();
    size_t ran = std::string(c.name) == "frames_checked" ? with_frames : 0;
    size_t na = 0;
    std::map<std::string, size_t> reasons;
    for (const EpisodeResult& r : results) {
      bool fails = false;
      for (const Finding& f : r.findings) fails = fails || f.check == c.name;
      if (fails) failing.push_back(r.id);
      if (r.ran.contains(c.name)) {
        ++ran;
      } else if (auto it = r.not_applicable.find(c.name); it != r.not_applicable.end()) {
        ++na;
        ++reasons[it->second];
      }
    }
    const json dataset = std::string(c.name) == "cache_integrity"  ? cache_findings
                         : std::string(c.name) == "frames_checked" ? no_frames
                                                                   : json::array();
    std::vector<std::pair<size_t, std::string>> by_count;
    for (const auto& [why, count] : reasons) by_count.push_back({count, why});
    std::sort(by_count.rbegin(), by_count.rend());
    json na_reasons = json::array();
    for (size_t i = 0; i < by_count.size() && i < 5; ++i)
      na_reasons.push_back({{"reason", by_count[i].second}, {"episodes", by_count[i].first}});
    const std::string status = !failing.empty() || !dataset.empty() ? "fail"
                               : ran == 0                           ? "not_applicable"
                                                                    : "pass";
    json entry = {{"name", c.name},
                  {"title", c.title},
                  {"severity", SeverityName(c.severity)},
                  {"tests", c.tests},
                  {"threshold", ThresholdText(c.name, opt)},
                  {"status", status},
                  {"checked", ran},
                  {"failing", failing.size()},
                  {"not_applicable", na},
                  {"not_applicable_reasons", na_reasons},
                  {"failing_episodes", failing},
                  {"dataset_findings", dataset}};
    if (status == "not_applicable") {
      entry["reason"] =
          by_count.empty() ? std::string("no episode was checked") : by_count.front().second;
    }
    checks.push_back(std::move(entry));
  }
  return checks;
}

// Dataset-wide figures, compared by the drift section of the next report.
json Metrics(const std::vector<EpisodeResult>& results, const json& checks,
             const json& cache_summary, const json& integrity_totals) {
  std::map<std::string, double> m;
  std::map<std::string, double> empty, frames, area;
  double anchor_sum = 0, anchor_n = 0, grasp_sum = 0, grasp_n = 0, grasp_max = 0;
  double rot_max = 0, closure_bad = 0, closure_n = 0, step_t = 0, step_r = 0;
  double feat_max = 0, feat_bad = 0, feat_sat = 0;
  for (const EpisodeResult& r : results) {
    ++m["episodes." + r.status];
    if (r.status != "checked") continue;
    const json& x = r.measurements;
    m["frames"] += static_cast<double>(r.frames);
    const json views = x.value("goal_masks", json::object()).value("views", json::object());
    for (const auto& [view, v] : views.items()) {
      empty[view] += v.value("empty_frames", 0.0);
      frames[view] += v.value("frames", 0.0);
      area[view] += v.value("mean_area_fraction", 0.0) * v.value("frames", 0.0);
    }
    const json& an = x.value("anchor", json::object());
    if (an.value("frame", -1) >= 0 && an.value("frames", 0) > 0) {
      anchor_sum += an.value("frame", 0.0) / an.value("frames", 1.0);
      ++anchor_n;
    }
    const json& g = x.value("grasp", json::object());
    if (g.value("distance_m", json()).is_number()) {
      const double d = g["distance_m"];
      grasp_sum += d, ++grasp_n, grasp_max = std::max(grasp_max, d);
    }
    const json& rot = x.value("rot6d", json::object());
    if (rot.value("max_error", json()).is_number())
      rot_max = std::max(rot_max, rot["max_error"].get<double>());
    for (const json& s : x.value("closure", json::object()).value("slots", json::array())) {
      closure_bad += s.value("mismatches", 0.0);
      closure_n += s.value("frames", 0.0);
    }
    for (const json& e : x.value("poses", json::object()).value("entities", json::array())) {
      step_t = std::max(step_t, e.value("max_translation_step_m", 0.0));
      step_r = std::max(step_r, e.value("max_rotation_step_rad", 0.0));
    }
    const json& f = x.value("features", json::object());
    feat_max = std::max(feat_max, f.value("max_abs", 0.0));
    feat_bad += f.value("nan", 0.0) + f.value("inf", 0.0);
    feat_sat += f.value("saturated", 0.0);
  }
  m["episodes"] = static_cast<double>(results.size());
  for (const json& c : checks)
    m["failing." + c["name"].get<std::string>()] = c["failing"].get<double>();
  for (const auto& [view, n] : frames) {
    if (n <= 0) continue;
    m["goal_masks.empty_fraction." + view] = empty[view] / n;
    m["goal_masks.mean_area_fraction." + view] = area[view] / n;
  }
  if (anchor_n > 0) m["anchor.mean_frame_fraction"] = anchor_sum / anchor_n;
  if (grasp_n > 0) {
    m["grasp.mean_distance_m"] = grasp_sum / grasp_n;
    m["grasp.max_distance_m"] = grasp_max;
  }
  m["rot6d.max_error"] = rot_max;
  if (closure_n > 0) m["closure.mismatch_fraction"] = closure_bad / closure_n;
  m["poses.max_translation_step_m"] = step_t;
  m["poses.max_rotation_step_rad"] = step_r;
  m["features.max_abs"] = feat_max;
  m["features.non_finite"] = feat_bad;
  m["features.saturated"] = feat_sat;
  m["cache.frames"] = cache_summary.value("frames", 0.0);
  m["cache.bytes"] = cache_summary.value("bytes", 0.0);
  m["files_verified"] = integrity_totals.value("files", 0.0);
  return m;
}

json Drift(const DatasetContext& ctx, const json& metrics, const json& episodes) {
  json out = {{"previous", {{"found", false}}},  {"metrics", json::array()},
              {"episodes_added", json::array()}, {"episodes_removed", json::array()},
              {"newly_failing", json::array()},  {"no_longer_failing", json::array()}};
  fs::path path;
  std::string recorded;
  for (size_t k = 0; k < ctx.previous.files.size(); ++k) {
    if (ctx.previous.files[k].filename() == "report.json") {
      path = ctx.previous.files[k];
      recorded = ctx.previous.file_digests[k];
    }
  }
  if (path.empty()) {
    out["previous"]["reason"] = "no previous report (this is the first)";
    return out;
  }
  auto prev = ReadJsonFile(path);
  if (!prev.ok() || !prev->is_object() || prev->value("schema", "") != "giftprep.report") {
    out["previous"]["reason"] = "the previous report.json is unreadable";
    return out;
  }
  auto digest = HashFile(path);
  out["previous"] = {{"found", true},
                     {"path", "report/report.json"},
                     {"modified_since_written", !digest.ok() || *digest != recorded},
                     {"episodes", prev->value("episodes", json::array()).size()}};
  const json pm = prev->value("metrics", json::object());
  std::set<std::string> names;
  for (const auto& [k, v] : pm.items()) names.insert(k);
  for (const auto& [k, v] : metrics.items()) names.insert(k);
  for (const std::string& k : names) {
    const json was = pm.value(k, json()), now = metrics.value(k, json());
    json row = {{"name", k}, {"previous", was}, {"current", now}};
    if (was.is_number() && now.is_number()) {
      row["delta"] = now.get<double>() - was.get<double>();
    } else {
      row["delta"] = nullptr;
    }
    out["metrics"].push_back(std::move(row));
  }
  std::map<std::string, std::set<std::string>> before;
  for (const json& e : prev->value("episodes", json::array())) {
    if (!e.is_object() || !e.value("episode_id", json()).is_string()) continue;
    before[e["episode_id"]] = e.value("failing_checks", json::array()).get<std::set<std::string>>();
  }
  for (const json& e : episodes) {
    const std::string id = e["episode_id"];
    const std::set<std::string> now = e["failing_checks"].get<std::set<std::string>>();
    auto it = before.find(id);
    if (it == before.end()) {
      out["episodes_added"].push_back(id);
      continue;
    }
    json newly = json::array(), fixed = json::array();
    for (const std::string& c : now)
      if (!it->second.contains(c)) newly.push_back(c);
    for (const std::string& c : it->second)
      if (!now.contains(c)) fixed.push_back(c);
    if (!newly.empty()) out["newly_failing"].push_back({{"episode_id", id}, {"checks", newly}});
    if (!fixed.empty()) out["no_longer_failing"].push_back({{"episode_id", id}, {"checks", fixed}});
    before.erase(it);
  }
  for (const auto& [id, unused] : before) out["episodes_removed"].push_back(id);
  return out;
}

json EpisodeJson(const EpisodeResult& r) {
  json findings = json::array();
  for (const Finding& f : r.findings) {
    const CheckDef* c = FindCheck(f.check);
    findings.push_back({{"check", f.check},
                        {"severity", c ? SeverityName(c->severity) : "error"},
                        {"message", f.message}});
  }
  json e = {{"episode_id", r.id},
            {"status", r.status},
            {"instruction", r.instruction},
            {"frames", r.frames},
            {"failing_checks", r.FailingChecks()},
            {"findings", findings},
            {"not_applicable", r.not_applicable}};
  if (!r.error.empty()) e["error"] = r.error;
  if (r.status == "excluded") e["excluded"] = r.measurements.value("excluded", json());
  const json& x = r.measurements;
  if (r.status == "checked" && x.is_object()) {
    json metrics = json::object();
    if (x.value("anchor", json::object()).contains("entity"))
      metrics["anchor"] = {{"entity", x["anchor"]["entity"]},
                           {"frame", x["anchor"]["frame"]},
                           {"from", x["anchor"]["from"]}};
    if (x.value("grasp", json::object()).contains("distance_m"))
      metrics["grasp_distance_m"] = x["grasp"]["distance_m"];
    if (x.value("rot6d", json::object()).contains("max_error"))
      metrics["rot6d_max_error"] = x["rot6d"]["max_error"];
    json masks = json::object();
    const json views = x.value("goal_masks", json::object()).value("views", json::object());
    for (const auto& [view, v] : views.items())
      masks[view] = {{"empty_frames", v["empty_frames"]},
                     {"mean_area_fraction", v["mean_area_fraction"]}};
    if (!masks.empty()) metrics["goal_masks"] = masks;
    if (x.value("features", json::object()).contains("max_abs")) {
      const json& f = x["features"];
      metrics["features"] = {
          {"dtype", f["dtype"]}, {"max_abs", f["max_abs"]}, {"nan", f["nan"]}, {"inf", f["inf"]}};
    }
    e["metrics"] = metrics;
  }
  return e;
}

json Histograms(const std::vector<EpisodeResult>& results) {
  std::vector<std::vector<double>> counts(kTokenChannels);
  std::vector<double> under(kTokenChannels, 0), over(kTokenChannels, 0);
  for (int c = 0; c < kTokenChannels; ++c)
    counts[static_cast<size_t>(c)].assign(static_cast<size_t>(TokenChannelBins(c).bins), 0);
  std::map<std::string, std::vector<double>> areas;
  for (const EpisodeResult& r : results) {
    if (r.status != "checked") continue;
    const json& h = r.measurements.value("token_histogram", json::array());
    for (size_t c = 0; c < h.size() && c < counts.size(); ++c) {
      const json& cj = h[c].value("counts", json::array());
      for (size_t b = 0; b < cj.size() && b < counts[c].size(); ++b)
        counts[c][b] += cj[b].get<double>();
      under[c] += h[c].value("underflow", 0.0);
      over[c] += h[c].value("overflow", 0.0);
    }
    const json by_view = r.measurements.value("mask_area_histogram", json::object());
    for (const auto& [view, bins] : by_view.items()) {
      std::vector<double>& a = areas[view];
      a.resize(static_cast<size_t>(kAreaLogBins + 1), 0);
      for (size_t b = 0; b < bins.size() && b < a.size(); ++b) a[b] += bins[b].get<double>();
    }
  }
  json channels = json::array();
  for (int c = 0; c < kTokenChannels; ++c) {
    const ChannelBins b = TokenChannelBins(c);
    channels.push_back({{"channel", c},
                        {"name", TokenChannelName(c)},
                        {"label", TokenChannelLabel(c)},
                        {"lo", b.lo},
                        {"hi", b.hi},
                        {"counts", counts[static_cast<size_t>(c)]},
                        {"underflow", under[static_cast<size_t>(c)]},
                        {"overflow", over[static_cast<size_t>(c)]}});
  }
  json edges = json::array();
  for (int b = 1; b <= kAreaLogBins; ++b) edges.push_back(AreaBinLow(b));
  return {{"token_channels", channels},
          {"mask_area",
           {{"bins", "bin 0: empty frames (area 0); bins 1.." + std::to_string(kAreaLogBins) +
                         ": log10-spaced lower edges from 1e-4 to 1 (" +
                         std::to_string(kAreaBinsPerDecade) + " per decade)"},
            {"lower_edges", edges},
            {"views", areas}}}};
}

// Where a failing episode's thumbnail should look: the view and frame its failing check names
// (the first empty goal-mask frame of a failing view, the first non-finite feature).
struct FailingSpot {
  std::string view;
  int64_t frame = 0;
  std::string kind;  // "first empty goal-mask frame"
};

std::optional<FailingSpot> FailingSpotOf(const EpisodeResult& r, const ReportOptions& opt) {
  if (!r.measurements.is_object()) return std::nullopt;
  const std::set<std::string> failing = r.FailingChecks();
  if (failing.contains("goal_mask_empty")) {
    const json views =
        r.measurements.value("goal_masks", json::object()).value("views", json::object());
    for (const auto& [view, v] : views.items()) {
      const bool considered =
          opt.mask_views.empty() ||
          std::find(opt.mask_views.begin(), opt.mask_views.end(), view) != opt.mask_views.end();
      const double frames = v.value("frames", 0.0), empty = v.value("empty_frames", 0.0);
      if (considered && frames > 0 && empty / frames > opt.max_empty_fraction) {
        return FailingSpot{view, v.value("first_empty_frame", int64_t{0}),
                           "first empty goal-mask frame"};
      }
    }
  }
  if (failing.contains("features_finite")) {
    const json bad =
        r.measurements.value("features", json::object()).value("first_non_finite", json());
    if (bad.is_object() && bad.value("view", json()).is_string()) {
      return FailingSpot{bad["view"].get<std::string>(), bad.value("frame", int64_t{0}),
                         "first non-finite feature"};
    }
  }
  return std::nullopt;
}

EpisodeCard MakeCard(const DatasetEpisode& de, const EpisodeResult& r, const ReportOptions& opt) {
  EpisodeCard card;
  card.episode_id = r.id;
  card.instruction = r.instruction;
  for (const std::string& c : r.FailingChecks()) card.failing_checks.push_back(c);
  card.failing = !card.failing_checks.empty();
  if (r.measurements.is_object()) {
    card.tracks = r.measurements.value("tracks", json());
    card.pose_quality = r.measurements.value("pose_quality", json());
  }
  const UpstreamOutputs& root = RootArtifact(de.upstream);
  const fs::path doc_path = root.Find(episode::kDocFile);
  auto doc = doc_path.empty() ? StatusOr<episode::EpisodeDoc>(NotFound("no episode artifact"))
                              : episode::ReadEpisodeDoc(doc_path);
  if (!doc.ok()) {
    card.why = "no thumbnail: " + doc.status().message();
    return card;
  }
  if (card.instruction.empty()) card.instruction = doc->instruction;
  const int64_t T = doc->NumFrames();
  if (T <= 0 || doc->cameras.empty()) {
    card.why = "no thumbnail: the episode keeps no frame";
    return card;
  }
  // The primary view: the teacher's first view (the cache's order), else the first camera.
  const std::string primary =
      r.measurements.is_object() ? r.measurements.value("primary_view", "") : "";
  const std::optional<FailingSpot> spot = FailingSpotOf(r, opt);
  const int64_t view_index = std::max(
      0, doc->CameraIndex(spot && doc->CameraIndex(spot->view) >= 0 ? spot->view : primary));
  const episode::CameraDoc& view = doc->cameras[static_cast<size_t>(view_index)];
  const std::string& camera = view.name;
  json anchor = r.measurements.is_object() ? r.measurements.value("anchor", json()) : json();
  if (!anchor.is_object() || !anchor.contains("entity")) {
    // A failed episode has no measurements; its affordance artifact may still exist.
    auto aff = de.upstream.find("affordance");
    const fs::path ap =
        aff == de.upstream.end() ? fs::path() : aff->second.Find(affordance::kAffordanceDocFile);
    auto a = ap.empty() ? StatusOr<affordance::AffordanceDoc>(NotFound(""))
                        : affordance::ReadAffordanceDoc(ap);
    if (a.ok()) {
      anchor = affordance::ToJson(a->anchor);
      anchor["entity_index"] = -1;
      for (size_t e = 0; e < doc->NumSceneEntities(); ++e)
        if (a->anchor.entity == doc->entities[e].name) anchor["entity_index"] = e;
    }
  }
  int64_t frame = 0;
  card.frame_kind = "first frame";
  const int64_t anchor_frame = anchor.is_object() ? anchor.value("frame", int64_t{-1}) : -1;
  if (spot && spot->frame >= 0 && spot->frame < T) {
    frame = spot->frame;
    card.frame_kind = spot->kind;
  } else if (opt.thumbnail_frame == "anchor" && anchor_frame >= 0 && anchor_frame < T) {
    frame = anchor_frame;
    card.frame_kind = "anchor frame";
  }
  ThumbnailRequest req;
  req.views = root.Find(episode::kViewsFile);
  req.frames = root.Find(episode::kFramesFile);
  if (doc->poses_from == episode::PosesFrom::kObjectPoses) {
    auto op = de.upstream.find("object_poses");
    if (op != de.upstream.end()) {
      for (const fs::path& f : op->second.files)
        if (f.extension() == ".safetensors" && req.poses.empty()) req.poses = f;
    }
  }
  auto gm = de.upstream.find("goal_masks");
  if (gm != de.upstream.end()) req.goal_masks = gm->second.Find(goal_masks::kGoalMasksTensorFile);
  req.camera = camera;
  req.view_index = view_index;
  req.frame = frame;
  req.anchor_entity = anchor.is_object() ? anchor.value("entity_index", int64_t{-1}) : -1;
  req.pixel_centre = view.pixel_centres == episode::PixelCentres::kInteger ? 0.0 : 0.5;
  card.camera = camera;
  card.frame = frame;
  card.anchor = anchor.is_object() ? anchor.value("entity", "") : "";
  auto thumb = RenderThumbnail(req);
  if (!thumb.ok()) {
    card.why = "no thumbnail: " + thumb.status().message();
    return card;
  }
  card.png_base64 = Base64(thumb->png);
  card.width = thumb->width;
  card.height = thumb->height;
  card.anchor_drawn = thumb->anchor_drawn;
  card.anchor_u = thumb->anchor_u;
  card.anchor_v = thumb->anchor_v;
  if (!card.anchor.empty() && !thumb->anchor_drawn)
    card.why = "anchor " + card.anchor + " not drawn: " + thumb->anchor_note;
  return card;
}

class ReportStage : public Stage {
 public:
  explicit ReportStage(const Registry& registry) {
    info_.name = "report";
    info_.code_version = kReportCodeVersion;
    info_.schema_version = "report/1";
    info_.config_keys = {"report"};
    // Every per-episode stage whose files it re-verifies, and the cache index.
    info_.upstream = WithOptional(registry, {"report_episode", "replay", "goal_masks", "affordance",
                                             "teacher_features", "cache", "cache_index"});
    info_.scope = StageScope::kDataset;
    info_.options_schema = ReportOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseReportOptions(LookupDotted(config, "report")).status();
  }
  Status RunDataset(DatasetContext& ctx) override;

 private:
  StageInfo info_;
};

// The report's summary: episode counts, frames, and which checks fail.
json Summary(const std::vector<EpisodeResult>& results, const json& checks, const json& metrics) {
  json summary = {{"episodes", results.size()}, {"frames", metrics.value("frames", 0.0)}};
  for (const char* s : {"checked", "failed", "excluded", "no_artifact"}) {
    summary[s] = static_cast<int64_t>(metrics.value("episodes." + std::string(s), 0.0));
  }
  json failing_checks = json::array();
  size_t errors = 0, warnings = 0;
  for (const json& c : checks) {
    if (c["status"] != "fail") continue;
    failing_checks.push_back(c["name"]);
    (c["severity"] == "error" ? errors : warnings) += 1;
  }
  size_t with_errors = 0, with_warnings = 0;
  for (const EpisodeResult& r : results) {
    bool e = false, w = false;
    for (const Finding& f : r.findings) {
      const CheckDef* c = FindCheck(f.check);
      (c && c->severity == Severity::kWarning ? w : e) = true;
    }
    with_errors += e;
    with_warnings += w && !e;
  }
  summary["passed"] = errors == 0;
  summary["failing_error_checks"] = errors;
  summary["failing_warning_checks"] = warnings;
  summary["failing_checks"] = failing_checks;
  summary["episodes_with_errors"] = with_errors;
  summary["episodes_with_only_warnings"] = with_warnings;
  return summary;
}

struct Thumbnails {
  std::vector<size_t> chosen;  // result positions, in the order shown
  size_t failing = 0;          // episodes with findings
  size_t failing_shown = 0;
  size_t sample = 0;  // of the others
};

// Failing episodes first (most failing error checks, then warning checks, then by id, as the
// failing table), then a sample of the rest, evenly spaced.
Thumbnails ChooseThumbnails(const std::vector<EpisodeResult>& results, const ReportOptions& opt) {
  std::vector<size_t> failing, passing;
  for (size_t i = 0; i < results.size(); ++i) {
    if (results[i].status == "no_artifact") continue;
    (results[i].findings.empty() ? passing : failing).push_back(i);
  }
  auto rank = [&](size_t i) {
    size_t errors = 0, warnings = 0;
    for (const std::string& c : results[i].FailingChecks()) {
      const CheckDef* def = FindCheck(c);
      (def != nullptr && def->severity == Severity::kWarning ? warnings : errors) += 1;
    }
    return std::pair{errors, warnings};
  };
  std::stable_sort(failing.begin(), failing.end(),
                   [&](size_t a, size_t b) { return rank(b) < rank(a); });
  Thumbnails t;
  t.failing = failing.size();
  t.failing_shown = std::min<size_t>(failing.size(), opt.max_failing_thumbnails);
  t.chosen.assign(failing.begin(), failing.begin() + static_cast<std::ptrdiff_t>(t.failing_shown));
  t.sample = std::min<size_t>(passing.size(), opt.sample_thumbnails);
  for (size_t k = 0; k < t.sample; ++k) t.chosen.push_back(passing[k * passing.size() / t.sample]);
  return t;
}

Status ReportStage::RunDataset(DatasetContext& ctx) {
  GP_ASSIGN_OR_RETURN(ReportOptions opt, ParseReportOptions(ctx.Option("report")));
  const size_t n = ctx.episodes.size();
  const size_t jobs = Jobs(ctx);
  std::vector<EpisodeResult> results(n);
  std::vector<Integrity> integrity(n);
  GP_RETURN_IF_ERROR(ParallelFor(n, jobs, [&](size_t i) {
    try {
      Examine(ctx.episodes[i], opt, results[i], integrity[i]);
    } catch (const std::exception& e) {
      // A measurements file of an unexpected shape: a finding about that episode, not a report
      // that fails for everyone.
      results[i].id = ctx.episodes[i].episode.id;
      results[i].Add("schema_conformance", std::string("report/episodes/") + results[i].id + "/" +
                                               kMeasurementsFile + ": unexpected content (" +
                                               e.what() + ")");
    }
  }));
  json cache_findings = json::array();
  json cache = CheckIndex(ctx, results, integrity, cache_findings);
  json totals = {{"files", 0}, {"bytes", 0}};
  size_t files = 0;
  uint64_t bytes = 0;
  for (const Integrity& in : integrity) files += in.files, bytes += in.bytes;
  totals = {{"files", files}, {"bytes", bytes}, {"digests_verified", opt.verify_artifact_digests}};

  const json checks = Aggregate(results, cache_findings, opt);
  json episodes = json::array();
  for (const EpisodeResult& r : results) episodes.push_back(EpisodeJson(r));
  const json metrics = Metrics(results, checks, cache, totals);

  const json summary = Summary(results, checks, metrics);

  json report = {{"schema", "giftprep.report"},
                 {"schema_version", 1},
                 {"code_version", kReportCodeVersion},
                 {"files", {{"json", "report/report.json"}, {"html", "report/report.html"}}},
                 {"thresholds", ThresholdsJson(opt)},
                 {"summary", summary},
                 {"checks", checks},
                 {"integrity", {{"artifacts", totals}, {"cache", cache}}},
                 {"histograms", Histograms(results)},
                 {"metrics", metrics}};
  report["drift"] = Drift(ctx, metrics, episodes);
  report["episodes"] = std::move(episodes);

  const Thumbnails thumbs = ChooseThumbnails(results, opt);
  const std::vector<size_t>& chosen = thumbs.chosen;
  std::vector<EpisodeCard> cards(chosen.size());
  GP_RETURN_IF_ERROR(ParallelFor(chosen.size(), jobs, [&](size_t k) {
    cards[k] = MakeCard(ctx.episodes[chosen[k]], results[chosen[k]], opt);
  }));
  json shown = json::array();
  for (const EpisodeCard& c : cards) {
    shown.push_back({{"episode_id", c.episode_id},
                     {"camera", c.camera},
                     {"frame", c.frame},
                     {"anchor", c.anchor},
                     {"anchor_pixel", c.anchor_drawn ? json({c.anchor_u, c.anchor_v}) : json()},
                     {"note", c.why}});
  }
  report["thumbnails"] = {{"failing_shown", thumbs.failing_shown},
                          {"failing", thumbs.failing},
                          {"sample_shown", thumbs.sample},
                          {"cards", shown}};

  const fs::path json_path = ctx.Output("report.json");
  GP_RETURN_IF_ERROR(WriteFileAtomic(json_path, report.dump(1) + "\n", json_path.parent_path()));
  const fs::path html_path = ctx.Output("report.html");
  return WriteFileAtomic(html_path, RenderReportHtml(report, cards), html_path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeReportEpisodeStage(const Registry& registry) {
  return std::make_unique<ReportEpisodeStage>(registry);
}
std::unique_ptr<Stage> MakeReportStage(const Registry& registry) {
  return std::make_unique<ReportStage>(registry);
}

}  // namespace giftprep::report

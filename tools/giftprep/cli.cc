#include "tools/giftprep/cli.h"

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>

#include "pipeline/engine.h"
#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/manifest.h"
#include "pipeline/workspace.h"
#include "stages/replay/bddl.h"
#include "stages/replay/hdf5_source.h"
#include "stages/replay/robocasa_source.h"
#include "tools/giftprep/explain.h"
#include "tools/giftprep/export.h"
#include "tools/giftprep/inspect.h"

#ifndef GIFTPREP_VERSION
#define GIFTPREP_VERSION "0.0.0"
#endif

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr char kConfigTemplate[] =
    R"(# giftprep workspace file. `giftprep schema` prints every key with its rules and defaults.
version: 1
output_dir: out          # stage outputs, relative to this folder
sources:
  - name: demos
    kind: {KIND}
    path: {SOURCE}
{PATTERN}make:
  jobs: 0                # episodes in parallel; 0 = one per CPU core
)";

int Report(const Status& s) {
  if (s.ok()) return 0;
  std::cerr << "giftprep: error: " << s.message() << "\n";
  return ExitCodeFor(s);
}

std::string Join(const std::vector<std::string>& v, const std::string& sep) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : sep) + s;
  return out;
}

struct Common {
  std::string workspace = ".";
};

struct MakeArgs {
  std::vector<std::string> targets;
  std::vector<std::string> episodes;
  int jobs = 0;
  bool dry_run = false;
  std::vector<std::string> force;
  bool keep_going = false;
  std::string shard;
  bool wait = false;
  std::string progress = "auto";
};

struct StatusArgs {
  std::vector<std::string> targets;
  std::vector<std::string> episodes;
  bool explain = false;
  bool json = false;
  std::string shard;
};

Status FillPlan(const std::vector<std::string>& targets, const std::vector<std::string>& episodes,
                const std::string& shard, PlanOptions& plan) {
  plan.targets = targets;
  plan.episode_patterns = episodes;
  if (!shard.empty()) {
    GP_ASSIGN_OR_RETURN(plan.shard, ParseShard(shard));
  }
  return Status::Ok();
}

int CmdMake(const Common& common, const MakeArgs& a, bool force_given, Registry& registry) {
  auto ws = OpenWorkspace(common.workspace, registry);
  if (!ws.ok()) return Report(ws.status());
  MakeOptions opt;
  if (int rc = Report(FillPlan(a.targets, a.episodes, a.shard, opt)); rc) return rc;
  opt.jobs = a.jobs;
  opt.dry_run = a.dry_run;
  opt.keep_going = a.keep_going;
  opt.wait_for_lock = a.wait;
  for (const auto& f : a.force) {
    if (!f.empty()) opt.force_stages.insert(f);  // a bare --force arrives as one empty value
  }
  opt.force_all = force_given && opt.force_stages.empty();
  opt.tty_progress = a.progress == "bar" || (a.progress == "auto" && ::isatty(2));
  Engine engine(*ws, registry);
  auto summary = engine.Make(opt);
  if (!summary.ok()) return Report(summary.status());
  const MakeSummary& s = *summary;
  char secs[32];
  std::snprintf(secs, sizeof(secs), "%.2f s", s.seconds);
  std::cout << "make: ";
  if (a.dry_run) {
    std::cout << s.would_run << " would run, " << s.up_to_date << " up to date, " << s.blocked
              << " blocked";
    if (s.waiting) std::cout << ", " << s.waiting << " waiting";
    std::cout << " (dry run, " << secs << ")\n";
    return 0;
  }
  std::cout << s.built << " built, " << s.up_to_date << " up to date, " << s.failed << " failed";
  if (s.blocked) std::cout << ", " << s.blocked << " blocked";
  if (s.waiting) std::cout << ", " << s.waiting << " waiting";
  std::cout << " (" << secs << ")";
  if (!s.run_log.empty()) std::cout << "; log " << fs::relative(s.run_log, ws->root).string();
  std::cout << "\n";
  if (s.failed_on_config > 0) {
    std::cerr << "make: " << s.failed_on_config
              << " of the failures come from giftprep.yaml (above: what it names is not in the "
                 "episode, or not where it says); fix the configuration and run make again\n";
    return 2;
  }
  return s.failed > 0 ? 1 : 0;
}

// Item lines `status --explain` prints before pointing at --json: enough to read a small change
// whole, few enough that a 10k-episode change stays a screenful.
constexpr size_t kExplainedItems = 40;

// The causes with their counts, then the first items one per line.
void PrintExplanation(const std::vector<ItemStatus>& items) {
  const std::vector<cli::CauseGroup> groups = cli::GroupByCause(items);
  if (groups.empty()) return;
  std::cout << "why, by cause (an item waiting on an upstream rebuild counts under its cause):\n";
  for (const cli::CauseGroup& g : groups) std::cout << "  " << cli::DescribeCauseGroup(g) << "\n";
  size_t shown = 0;
  size_t total = 0;
  std::string lines;
  for (const auto& it : items) {
    if (it.state == ItemState::kFresh) continue;
    if (++total > kExplainedItems) continue;
    ++shown;
    lines += ItemStateName(it.state) + std::string("  ") + it.stage;
    if (!it.episode.empty()) lines += " " + it.episode;
    lines += ": " + Join(it.reasons, "; ") + "\n";
  }
  std::cout << "items:\n" << lines;
  if (shown < total) {
    std::cout << "... " << shown << " of " << total
              << " items shown; `giftprep status --json` lists every one\n";
  }
}

int CmdStatus(const Common& common, const StatusArgs& a, Registry& registry) {
  auto ws = OpenWorkspace(common.workspace, registry);
  if (!ws.ok()) return Report(ws.status());
  PlanOptions opt;
  if (int rc = Report(FillPlan(a.targets, a.episodes, a.shard, opt)); rc) return rc;
  Engine engine(*ws, registry);
  if (a.json) {
    auto items = engine.Status(opt);
    if (!items.ok()) return Report(items.status());
    std::string buf;
    for (const auto& it : *items) {
      json j = {{"stage", it.stage}, {"state", ItemStateName(it.state)}, {"reasons", it.reasons}};
      j["episode"] = it.episode.empty() ? json() : json(it.episode);
      buf += j.dump() + "\n";
    }
    std::cout << buf;
    return 0;
  }
  // Per-stage counts, then (with --explain) one line per item that is not fresh.
  auto summary = engine.Summarize(opt);
  if (!summary.ok()) return Report(summary.status());
  std::cout << ws->episodes.size() << " episodes in " << ws->config_path.filename().string()
            << "\n";
  for (const auto& stage : summary->stages) {
    std::cout << "  " << stage << ":";
    bool first = true;
    for (const auto& [state, n] : summary->counts.at(stage)) {
      std::cout << (first ? " " : ", ") << n << " " << ItemStateName(state);
      first = false;
    }
    std::cout << "\n";
  }
  if (a.explain) PrintExplanation(summary->not_fresh);
  return 0;
}

// The source kind and pattern `init` writes, and a line saying why.
struct InitSource {
  std::string kind;
  std::string pattern;  // empty: the kind takes none
  std::string why;
};

// The comment beside each kind in the written file.
std::string KindComment(const std::string& kind) {
  if (kind == "sim_hdf5") return "# every demo inside the HDF5 files, id \"demos/<task>/<demo>\"";
  if (kind == "robocasa_lerobot")
    return "# every extras/episode_N of the RoboCasa365 folders, id \"demos/<dataset>/episode_N\"";
  if (kind == "rgbd_episode")
    return "# every folder holding an episode.json, id \"demos/<folder>\"";
  if (kind == "files") return "# one episode per file, id \"demos/<file name without extension>\"";
  return "";
}

// With a pattern: HDF5 demo files get the kind that lists the demos inside them (when this
// binary has it), anything else one episode per file. Without one: the registered kind that
// finds the most episodes in the folder; `files` over every file when none finds any.
InitSource ChooseInitSource(const fs::path& folder, const std::optional<std::string>& pattern,
                            const Registry& registry) {
  if (pattern) {
    const bool hdf5 = pattern->ends_with(".hdf5") || pattern->ends_with(".h5");
    if (hdf5 && registry.FindSourceAdapter("sim_hdf5") != nullptr) {
      return {"sim_hdf5", *pattern, ""};
    }
    return {"files", *pattern, ""};
  }
  InitSource best{"files", "*", ""};
  size_t most = 0;
  for (const SourceAdapter* adapter : registry.SourceAdapters()) {
    const std::optional<SourceAdapter::Detection> found = adapter->Detect(folder);
    if (!found || found->episodes <= most) continue;
    most = found->episodes;
    best = {adapter->Kind(), found->pattern,
            "found " + found->what + " under " + folder.string() + ": kind " + adapter->Kind()};
  }
  if (most == 0) {
    best.why =
        "note: found no HDF5 demo files, RoboCasa365 dataset folders or RGB-D episode folders "
        "under " +
        folder.string() +
        "; wrote kind files (one episode per file, pattern \"*\"): set sources[0].kind "
        "and pattern to match your data";
  }
  return best;
}

int CmdInit(const std::string& dir, const std::string& source,
            const std::optional<std::string>& pattern, bool force, Registry& registry) {
  const fs::path root = dir.empty() ? fs::current_path() : fs::path(dir);
  const fs::path cfg = root / kConfigFileName;
  std::error_code ec;
  if (fs::exists(cfg, ec) && !force) {
    return Report(InvalidInput(cfg.string() + ": already exists (pass --force to overwrite)"));
  }
  const bool source_exists = fs::exists(root / source, ec);
  // A folder not made yet holds nothing to detect: every file, as the note below says.
  const InitSource chosen = source_exists || pattern
                                ? ChooseInitSource(root / source, pattern, registry)
                                : InitSource{"files", "*", ""};
  std::string text = kConfigTemplate;
  std::string kind = chosen.kind + " " + KindComment(chosen.kind);
  text.replace(text.find("{KIND}"), 6, kind);
  text.replace(text.find("{SOURCE}"), 8, source);
  text.replace(text.find("{PATTERN}"), 9,
               chosen.pattern.empty() ? "" : "    pattern: \"" + chosen.pattern + "\"\n");
  // Validate before writing, so `init` never leaves a file that `make` would reject.
  auto valid = ValidateConfigText(text, cfg.string(), registry);
  if (!valid.ok()) return Report(valid.status());
  if (Status s = MakeDirs(root); !s.ok()) return Report(InvalidInput(s.message()));
  if (Status s = WriteFileAtomic(cfg, text); !s.ok()) return Report(InvalidInput(s.message()));
  if (!chosen.why.empty()) std::cout << chosen.why << "\n";
  std::cout << "wrote " << cfg.string() << "\n";
  if (!source_exists) {
    std::cout << "note: source folder " << (root / source).string()
              << " does not exist yet; put episodes there or edit sources[0].path\n";
  }
  return 0;
}

// A bare `clean` at a terminal asks first; elsewhere (scripts, Slurm) it needs --all.
bool ConfirmCleanEverything(const Workspace& ws) {
  if (!::isatty(0) || !::isatty(2)) return false;
  std::cerr << "clean: remove every output under " << ws.output_dir.string() << "? [y/N] ";
  std::string answer;
  std::getline(std::cin, answer);
  return answer == "y" || answer == "Y" || answer == "yes";
}

int CmdClean(const Common& common, const CleanOptions& options, bool all, Registry& registry) {
  auto ws = OpenWorkspace(common.workspace, registry);
  if (!ws.ok()) return Report(ws.status());
  const bool everything = options.stages.empty() && options.episodes.empty();
  if (everything && !all && !options.dry_run && !ConfirmCleanEverything(*ws)) {
    return Report(InvalidInput(
        "clean: with no stage and no -e it removes every output under " + ws->output_dir.string() +
        "; pass --all for that (it also removes the .giftprep state folder), or name the "
        "stages or -e episodes to clean; clean -n lists what it would remove"));
  }
  Engine engine(*ws, registry);
  auto result = engine.Clean(options);
  if (!result.ok()) return Report(result.status());
  const bool state_too = all && everything;
  if (options.dry_run) {
    for (const std::string& file : result->files) {
      std::cout << "would remove " << (ws->output_dir / file).string() << "\n";
    }
    std::cout << "clean -n: would remove " << result->files.size() << " output file(s)"
              << (state_too ? " and the state folder " + ws->state_dir.string() : "")
              << "; nothing was removed\n";
    return 0;
  }
  if (state_too) {
    std::error_code ec;
    fs::remove_all(ws->state_dir, ec);
    if (ec) return Report(IoError(ws->state_dir.string() + ": " + ec.message()));
  }
  std::cout << "clean: removed " << result->files.size() << " output file(s)\n";
  return 0;
}

struct ReportArgs {
  std::string fail_on;  // "", "warning" or "error"
  int jobs = 0;
  bool wait = false;
  std::string progress = "auto";
};

// Exit code when a check of at least --fail-on severity fails (the report itself was written).
constexpr int kReportFindingsExit = 4;

// `giftprep report`: builds what the report needs (like `make report`, with -k so one bad
// episode becomes a finding instead of stopping the run), always reruns the report itself (it
// re-hashes every committed file), then prints one screen from report.json.
int CmdReport(const Common& common, const ReportArgs& a, Registry& registry) {
  const Stage* stage = registry.FindStage("report");
  if (!stage) return Report(InvalidInput("report: this giftprep binary has no report stage"));
  auto ws = OpenWorkspace(common.workspace, registry);
  if (!ws.ok()) return Report(ws.status());
  Engine engine(*ws, registry);
  // Outputs whose size, mtime or inode changed and whose content differs are rebuilt by the make
  // below, before the report reads them; name them, since the report then finds them intact.
  PlanOptions plan;
  plan.targets = {"report"};
  std::vector<std::string> rebuilt;
  if (auto items = engine.Status(plan); items.ok()) {
    for (const auto& it : *items) {
      for (const auto& r : it.reasons) {
        if (r.starts_with("output modified") || r.starts_with("output missing"))
          rebuilt.push_back(it.stage + (it.episode.empty() ? "" : " " + it.episode) + ": " + r);
      }
    }
  }
  MakeOptions opt;
  opt.targets = {"report"};
  opt.force_stages = {"report"};
  opt.keep_going = true;
  opt.jobs = a.jobs;
  opt.wait_for_lock = a.wait;
  opt.tty_progress = a.progress == "bar" || (a.progress == "auto" && ::isatty(2));
  opt.out = &std::cerr;  // make's plan lines; stdout is the summary
  auto made = engine.Make(opt);
  if (!made.ok()) return Report(made.status());
  auto rec = LoadDatasetRecord(ws->DatasetRecordDir(), "report");
  if (made->waiting > 0 || !rec.ok() || !rec->has_value()) {
    return Report(
        Internal("report: not built (an upstream dataset stage failed or is waiting; "
                 "see `giftprep status --explain report`)"));
  }
  if (!(*rec)->ok) return Report(Internal("report: " + (*rec)->error));
  const fs::path dir = ws->output_dir / stage->Info().OutputFolder();
  auto text = ReadFile(dir / "report.json");
  if (!text.ok()) return Report(text.status());
  const json r = json::parse(*text, nullptr, false);
  if (r.is_discarded() || !r.contains("summary") || !r.contains("checks"))
    return Report(Internal((dir / "report.json").string() + ": not a report"));

  const json& s = r["summary"];
  std::cout << "report: " << s.value("episodes", 0) << " episodes (" << s.value("checked", 0)
            << " checked, " << s.value("failed", 0) << " failed to build, "
            << s.value("excluded", 0) << " excluded), " << s.value("frames", 0.0)
            << " frames: " << (s.value("passed", false) ? "PASS" : "FAIL") << "\n";
  for (size_t i = 0; i < rebuilt.size() && i < 5; ++i)
    std::cout << "  rebuilt first (changed on disk): " << rebuilt[i] << "\n";
  if (rebuilt.size() > 5) std::cout << "  ... and " << rebuilt.size() - 5 << " more rebuilt\n";
  bool fails = false;
  for (const json& c : r["checks"]) {
    const std::string status = c.value("status", ""), severity = c.value("severity", "");
    const bool failed = status == "fail";
    if (failed && (a.fail_on == "warning" || (a.fail_on == "error" && severity == "error")))
      fails = true;
    char line[160];
    std::snprintf(line, sizeof(line), "  %-4s  %-7s  %-25s %6lld / %lld",
                  failed             ? "FAIL"
                  : status == "pass" ? "ok"
                                     : "n/a",
                  severity.c_str(), c.value("name", "").c_str(),
                  static_cast<long long>(c.value("failing", 0)),
                  static_cast<long long>(c.value("checked", 0)));
    std::cout << line;
    if (status == "not_applicable") std::cout << "  " << c.value("reason", "").substr(0, 70);
    std::cout << "\n";
    if (failed) {
      // The first failing episode's first finding of this check, or a dataset-level one.
      std::string first;
      for (const json& e : r.value("episodes", json::array())) {
        for (const json& f : e.value("findings", json::array())) {
          if (first.empty() && f.value("check", "") == c.value("name", ""))
            first = e.value("episode_id", "") + ": " + f.value("message", "");
        }
        if (!first.empty()) break;
      }
      if (first.empty() && !c.value("dataset_findings", json::array()).empty())
        first = c["dataset_findings"][0].get<std::string>();
      if (first.size() > 150) first = first.substr(0, 147) + "...";
      std::cout << "          " << first << "\n";
    }
  }
  const json& d = r.value("drift", json::object());
  std::cout << "drift: ";
  if (!d.value("previous", json::object()).value("found", false)) {
    std::cout << d.value("previous", json::object()).value("reason", "no previous report") << "\n";
  } else {
    std::cout << d.value("newly_failing", json::array()).size() << " newly failing, "
              << d.value("no_longer_failing", json::array()).size() << " no longer failing, "
              << d.value("episodes_added", json::array()).size() << " added, "
              << d.value("episodes_removed", json::array()).size() << " removed\n";
  }
  std::cout << "html: " << (dir / "report.html").string() << "\n";
  return fails ? kReportFindingsExit : 0;
}

// A list of numbers or strings that reads on one line (a shape, a grid, camera names).
bool ShortScalarList(const json& j) {
  for (const json& v : j) {
    if (v.is_structured()) return false;
  }
  return j.dump().size() <= 100;
}

// "a.b[0].c: value" lines: greppable, and readable without a JSON viewer; short lists of
// scalars stay on one line ("shape: [81,5,20]").
std::string Flatten(const json& j, const std::string& prefix = "") {
  std::string out;
  if (j.is_object() && !j.empty()) {
    for (const auto& [k, v] : j.items()) out += Flatten(v, prefix.empty() ? k : prefix + "." + k);
  } else if (j.is_array() && !j.empty() && !ShortScalarList(j)) {
    for (size_t i = 0; i < j.size(); ++i)
      out += Flatten(j[i], prefix + "[" + std::to_string(i) + "]");
  } else {
    out += prefix + ": " + (j.is_string() ? j.get<std::string>() : j.dump()) + "\n";
  }
  return out;
}

int CmdInspect(const Common& common, const std::string& target, bool as_json, Registry& registry) {
  std::error_code ec;
  json j;
  const fs::path p(target);
  if (p.filename() == kConfigFileName ||
      (fs::is_directory(p, ec) && fs::exists(p / kConfigFileName))) {
    auto ws = OpenWorkspace(p, registry);
    if (!ws.ok()) return Report(ws.status());
    j = {{"kind", "workspace"},
         {"config", ws->config},
         {"episodes", ws->episodes.size()},
         {"state_dir", ws->state_dir.string()},
         {"output_dir", ws->output_dir.string()}};
  } else if (fs::is_regular_file(p, ec) && p.extension() == ".bddl") {
    auto text = ReadFile(p);
    if (!text.ok()) return Report(text.status());
    auto task = replay::ParseBddl(*text, p.string());
    if (!task.ok()) return Report(task.status());
    auto decls = [](const std::vector<replay::BddlDeclaration>& list) {
      json out = json::array();
      for (const auto& d : list) out.push_back({{"name", d.name}, {"type", d.type}});
      return out;
    };
    json interest = json::array();
    for (const auto& i : task->objects_of_interest) {
      interest.push_back({{"name", i.name}, {"kind", i.kind}, {"entity", i.entity}});
    }
    j = {{"kind", "bddl"},
         {"problem", task->problem},
         {"language", task->language},
         {"objects", decls(task->objects)},
         {"fixtures", decls(task->fixtures)},
         {"objects_of_interest", interest},
         {"goal", task->goal}};
  } else if (fs::is_regular_file(p, ec) && (p.extension() == ".hdf5" || p.extension() == ".h5")) {
    // With the workspace's asset roots when one of its sources lists the file.
    std::optional<Workspace> ws;
    if (fs::exists(fs::path(common.workspace) / kConfigFileName, ec)) {
      auto opened = OpenWorkspace(common.workspace, registry);
      if (opened.ok()) ws = std::move(*opened);
    }
    auto described = cli::InspectHdf5(p, ws);
    if (!described.ok()) return Report(described.status());
    j = std::move(*described);
  } else if (fs::is_directory(p, ec) && replay::IsRoboCasaDataset(p)) {
    auto described = replay::DescribeRoboCasaDataset(p);
    if (!described.ok()) return Report(described.status());
    j = std::move(*described);
    j["kind"] = "robocasa365 dataset";
  } else if (fs::is_regular_file(p, ec) && p.extension() == ".safetensors") {
    auto described = cli::InspectSafetensors(p);
    if (!described.ok()) return Report(described.status());
    j = std::move(*described);
  } else if (fs::is_regular_file(p, ec)) {
    auto digest = HashFile(p);
    if (!digest.ok()) return Report(digest.status());
    j = {{"kind", "file"},
         {"path", fs::absolute(p).string()},
         {"size", fs::file_size(p, ec)},
         {"digest", *digest}};
  } else {
    // An episode id of the workspace: what its artifacts and the report say of it.
    auto ws = OpenWorkspace(common.workspace, registry);
    if (!ws.ok()) return Report(ws.status());
    auto described = cli::InspectEpisode(*ws, registry, target);
    if (!described.ok()) return Report(described.status());
    j = std::move(*described);
  }
  if (as_json) {
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << Flatten(j);
  }
  return 0;
}

int RunCommand(int argc, char** argv, Registry& registry) {
  if (Status s = registry.Finalize(); !s.ok()) return Report(s);
  CLI::App app{"giftprep: training targets for GIFT from robot demonstrations (make-style)",
               "giftprep"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("giftprep ") + GIFTPREP_VERSION);
  Common common;
  app.add_option("-w,--workspace", common.workspace,
                 "workspace folder (holding giftprep.yaml) or the file itself")
      ->capture_default_str();
  app.fallthrough();
  app.footer(
      "Exit codes: 0 ok, 1 an item failed, 2 bad input or usage (also when an item failed because\n"
      "of giftprep.yaml: a camera the episode lacks, assets not under asset_roots),\n"
      "3 workspace locked, 4 a report check of --fail-on severity failed (report --fail-on).\n"
      "Run `giftprep COMMAND --help` for each command's options and examples.");

  std::string init_dir;
  std::string init_source = "data";
  std::string init_pattern;
  bool init_force = false;
  auto* init = app.add_subcommand("init", "create a workspace file (giftprep.yaml)");
  init->add_option("dir", init_dir, "folder to create it in (default: current)");
  init->add_option("--source", init_source, "folder of episodes, relative to the workspace")
      ->capture_default_str();
  init->add_option("--pattern", init_pattern,
                   "glob of episode file names (default: what is found in --source: HDF5 demo "
                   "files, RGB-D episode folders; else every file)");
  init->add_flag("--force", init_force, "overwrite an existing giftprep.yaml");
  init->footer(
      "Examples:\n  giftprep init ws --source demos\n  giftprep init ws --source demos --pattern "
      "'*.hdf5'\n  giftprep -w ws status");

  MakeArgs make_args;
  auto* make = app.add_subcommand("make", "build what is stale, episodes in parallel");
  make->add_option("targets", make_args.targets,
                   "stages to build (with their upstream); default all");
  // One value per -e (repeat it, or use a comma list): a stage name after it stays a target.
  make->add_option("-e,--episodes", make_args.episodes,
                   "episodes: ids, globs ('lift/*'), ranges ('lift/demo_{0..9}'), comma lists")
      ->allow_extra_args(false);
  make->add_option("-j,--jobs", make_args.jobs, "episodes in parallel (default: make.jobs)");
  make->add_flag("-n,--dry-run", make_args.dry_run, "print what would run and why; change nothing");
  auto* force_opt = make->add_option("--force", make_args.force,
                                     "rebuild even if fresh: all targets, or --force=STAGE[,STAGE]")
                        ->expected(0, 1)
                        ->delimiter(',');
  make->add_flag("-k,--keep-going", make_args.keep_going,
                 "record failed episodes and build the others (exit 1 at the end)");
  make->add_option(
      "--shard", make_args.shard,
      "I/N: build only this share of the episodes (Slurm arrays); dataset stages wait");
  make->add_flag("--wait", make_args.wait,
                 "wait for the workspace lock instead of exiting (code 3)");
  make->add_option("--progress", make_args.progress, "auto | bar | plain")
      ->check(CLI::IsMember({"auto", "bar", "plain"}))
      ->capture_default_str();
  make->footer(
      "Examples:\n"
      "  giftprep make                         # everything stale\n"
      "  giftprep make -n                      # what would run, and why\n"
      "  giftprep make -e 'lift/demo_{0..9}' -j 4\n"
      "  giftprep make -e lift/demo_3 --force=affordance   # re-annotate one episode\n"
      "  giftprep make -k --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT");

  StatusArgs status_args;
  auto* status = app.add_subcommand("status", "what is fresh and what is stale");
  status->add_option("targets", status_args.targets, "stages (with their upstream); default all");
  status->add_option("-e,--episodes", status_args.episodes, "episodes, as for make")
      ->allow_extra_args(false);
  status->add_flag(
      "--explain", status_args.explain,
      "what will run grouped by cause, with counts, then the items with their reasons");
  status->add_flag("--json", status_args.json, "one JSON record per (stage, episode)");
  status->add_option("--shard", status_args.shard, "I/N, as for make");
  status->footer(
      "Examples:\n  giftprep status --explain\n  giftprep status --json | jq "
      "'select(.state!=\"fresh\")'");

  CleanOptions clean_options;
  bool clean_all = false;
  auto* clean = app.add_subcommand("clean", "remove outputs and records (then they rebuild)");
  clean->add_option("stages", clean_options.stages, "stages to clean; default all");
  clean->add_option("-e,--episodes", clean_options.episodes, "episodes, as for make")
      ->allow_extra_args(false);
  clean->add_flag("--all", clean_all,
                  "every output and the .giftprep state folder (a bare clean needs it, or asks "
                  "at a terminal)");
  clean->add_flag("-n,--dry-run", clean_options.dry_run,
                  "list the files it would remove, remove nothing");
  clean->add_flag("--wait", clean_options.wait_for_lock, "wait for the workspace lock");
  clean->footer(
      "Examples:\n  giftprep clean -n affordance\n  giftprep clean affordance -e 'lift/*'\n"
      "  giftprep clean --all");

  std::string inspect_target;
  bool inspect_json = false;
  auto* inspect =
      app.add_subcommand("inspect", "describe a workspace, a file or an episode record");
  inspect->add_option("target", inspect_target, "giftprep.yaml, a file, or an episode id")
      ->required();
  inspect->add_flag("--json", inspect_json, "machine-readable output");
  inspect->footer("Examples:\n  giftprep inspect giftprep.yaml\n  giftprep inspect lift/demo_0");

  ReportArgs report_args;
  auto* report = app.add_subcommand("report", "build and print the dataset validation report");
  report
      ->add_option("--fail-on", report_args.fail_on,
                   "exit 4 when a check of this severity or worse fails (default: never)")
      ->check(CLI::IsMember({"warning", "error"}));
  report->add_option("-j,--jobs", report_args.jobs, "episodes in parallel (default: make.jobs)");
  report->add_flag("--wait", report_args.wait, "wait for the workspace lock");
  report->add_option("--progress", report_args.progress, "auto | bar | plain")
      ->check(CLI::IsMember({"auto", "bar", "plain"}))
      ->capture_default_str();
  report->footer(
      "Builds what the report needs (like `make -k report`), reruns the report (it re-hashes\n"
      "every committed file), prints a summary and the path of report.html.\n"
      "Exit codes: 0 the report was written (and no check at --fail-on fails), 1 it could not\n"
      "be built, 2 bad input, 3 workspace locked, 4 a check of at least --fail-on fails.\n"
      "Examples:\n  giftprep report\n  giftprep report --fail-on error   # in CI, before training");

  cli::ExportArgs export_args;
  std::string export_progress = "auto";
  auto* export_cmd =
      app.add_subcommand("export", "write the training targets as a dataset for other tools");
  export_cmd->add_option("format", export_args.format, "lerobot (LeRobot v3.0)")
      ->required()
      ->check(CLI::IsMember({"lerobot"}));
  auto* export_out = export_cmd->add_option("out", export_args.out, "the dataset folder to write");
  auto* export_into = export_cmd->add_option(
      "--into", export_args.into,
      "add the GIFT targets to this LeRobot v3.0 dataset, whose episodes are the selected ones");
  export_out->excludes(export_into);
  export_into->excludes(export_out);
  export_cmd->add_option("-e,--episodes", export_args.episodes, "episodes, as for make")
      ->allow_extra_args(false);
  // What shapes a new dataset; --into keeps the dataset's own files and limits.
  std::vector<CLI::Option*> new_dataset_only;
  new_dataset_only.push_back(export_cmd->add_flag(
      "--replace", export_args.replace,
      "replace the LeRobot dataset at OUT (any other existing OUT is refused)"));
  bool export_no_videos = false;
  new_dataset_only.push_back(
      export_cmd->add_flag("--no-videos", export_no_videos,
                           "leave the cameras' RGB out (no videos/ folder, no image features)"));
  new_dataset_only.push_back(
      export_cmd
          ->add_option("--data-file-size-mb", export_args.data_file_size_mb,
                       "start a new data file once one holds this many MB (0: one per episode)")
          ->check(CLI::Range(int64_t{0}, int64_t{1} << 20))
          ->capture_default_str());
  new_dataset_only.push_back(
      export_cmd
          ->add_option("--video-file-size-mb", export_args.video_file_size_mb,
                       "start a new video file once one holds this many MB (0: one per episode)")
          ->check(CLI::Range(int64_t{0}, int64_t{1} << 20))
          ->capture_default_str());
  for (CLI::Option* option : new_dataset_only) {
    option->excludes(export_into);
    export_into->excludes(option);
  }
  export_cmd->add_option("-j,--jobs", export_args.jobs,
                         "episodes in parallel (default: make.jobs)");
  export_cmd->add_flag("--wait", export_args.wait, "wait for the workspace lock");
  export_cmd->add_option("--progress", export_progress, "auto | bar | plain")
      ->check(CLI::IsMember({"auto", "bar", "plain"}))
      ->capture_default_str();
  export_cmd->footer(
      "Builds what the training cache needs (like `make -k cache_index`), then writes every\n"
      "cached episode's kept frames, instruction, end-effector state, actions, cameras (MP4,\n"
      "H.264) and GIFT targets (goal masks, affordance tokens, teacher features, with\n"
      "validity) as one LeRobot v3.0 dataset:\n"
      "load it with LeRobotDataset(repo_id, root=OUT). OUT is written whole or not at all.\n"
      "Exit codes: 0 written, 1 written without the episodes that failed to build (named),\n"
      "2 bad input, 3 workspace locked.\n"
      "One dataset has one shape per feature: export episodes of one robot and camera set.\n"
      "--into adds the GIFT targets (and observation.gift.valid: 0 on frames the pipeline\n"
      "dropped) to an existing LeRobot v3.0 dataset whose episodes are the selected ones, in\n"
      "order: lengths and actions are checked, and it is rewritten whole or not at all.\n"
      "Examples:\n  giftprep export lerobot /data/gift-lerobot\n"
      "  giftprep export lerobot --into /data/libero-lerobot -e 'libero/pick_place/*'\n"
      "  giftprep export lerobot /data/pick-place -e 'libero/pick_place/*'\n"
      "  giftprep export lerobot /data/gift-lerobot --replace   # after re-annotating");

  auto* schema = app.add_subcommand("schema", "print the JSON Schema of giftprep.yaml");
  schema->footer("Example:\n  giftprep schema > giftprep.schema.json   # for editor completion");

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "giftprep: error: " << e.what() << " (see --help)\n";
    return 2;
  }

  if (*init) {
    const std::optional<std::string> pattern =
        init->count("--pattern") > 0 ? std::optional<std::string>(init_pattern) : std::nullopt;
    return CmdInit(init_dir, init_source, pattern, init_force, registry);
  }
  if (*make) return CmdMake(common, make_args, force_opt->count() > 0, registry);
  if (*status) return CmdStatus(common, status_args, registry);
  if (*clean) return CmdClean(common, clean_options, clean_all, registry);
  if (*inspect) return CmdInspect(common, inspect_target, inspect_json, registry);
  if (*report) return CmdReport(common, report_args, registry);
  if (*export_cmd) {
    if (export_args.out.empty() == export_args.into.empty()) {
      std::cerr << "giftprep: error: export: give OUT or --into DATASET (see --help)\n";
      return 2;
    }
    export_args.tty_progress =
        export_progress == "bar" || (export_progress == "auto" && ::isatty(2));
    export_args.videos = !export_no_videos;
    return cli::ExportLeRobot(common.workspace, export_args, registry);
  }
  if (*schema) {
    std::cout << registry.ConfigSchema().dump(2) << "\n";
    return 0;
  }
  return 2;
}

}  // namespace

// Parsers return status values; an exception escaping a command is a bug. It still ends with a
// message and exit 1 rather than an abort, and the engine has committed what finished.
int RunCli(int argc, char** argv, Registry& registry) {
  try {
    return RunCommand(argc, argv, registry);
  } catch (const std::exception& e) {
    std::cerr << "giftprep: internal error (a bug; please report it with the command): " << e.what()
              << "\n";
  } catch (...) {
    std::cerr << "giftprep: internal error (a bug; please report it with the command)\n";
  }
  return 1;
}

}  // namespace giftprep

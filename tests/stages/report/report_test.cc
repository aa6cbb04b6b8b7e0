// The validation report end to end on the generated samples, through `giftprep report`:
// a clean run passes every error check; a silently corrupted cache file, a goal mask that is
// empty on a view (a source whose entity list names a distractor the robot never approaches) and
// a NaN teacher feature are each flagged by their check and make `--fail-on error` exit non-zero;
// broken documents of other stages are named by file and key, as those stages' readers name
// them; drift against the previous report; thresholds rejected naming the field; an instruction
// holding
// `<script>` renders as text, checked in the DOM headless Chromium builds and in its screenshot.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "stages/report/checks.h"
#include "stages/report/html.h"
#include "stages/report/measure.h"
#include "stages/report/report_html.h"
#include "tests/support/process.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kFindingsExit = 4;  // giftprep report --fail-on: a check of that severity fails

const std::vector<std::string> kEpisodes = {"libero/bimanual_insert/demo_0",
                                            "libero/bimanual_insert/demo_1",
                                            "libero/pick_place/demo_0", "libero/pick_place/demo_1"};

std::string Config(const std::string& extra, const std::string& sources = "") {
  return "version: 1\n"
         "sources:\n" +
         (sources.empty() ? "  - {name: libero, kind: sim_hdf5, path: libero}\n" : sources) +
         "replay: {cameras: [agentview, robot0_eye_in_hand]}\n"
         "affordance: {slots: 5}\n"
         "cache: {shards: 8}\n" +
         extra;
}

CommandResult Giftprep(const fs::path& ws, std::vector<std::string> args) {
  args.insert(args.begin(), {BinaryPath("giftprep").string(), "-w", ws.string()});
  return RunCommand(args);
}

json ReadJson(const fs::path& p) { return json::parse(ReadText(p)); }

const json& Check(const json& report, const std::string& name) {
  for (const json& c : report["checks"]) {
    if (c["name"] == name) return c;
  }
  static const json kNone;
  ADD_FAILURE() << "no check " << name;
  return kNone;
}

const json& EpisodeOf(const json& report, const std::string& id) {
  for (const json& e : report["episodes"]) {
    if (e["episode_id"] == id) return e;
  }
  static const json kNone;
  ADD_FAILURE() << "no episode " << id;
  return kNone;
}

std::vector<std::string> Failing(const json& check) {
  return check["failing_episodes"].get<std::vector<std::string>>();
}

// The messages of `check` for episode `id`.
std::string Findings(const json& report, const std::string& id, const std::string& check) {
  std::string out;
  for (const json& f : EpisodeOf(report, id)["findings"]) {
    if (f["check"] == check) out += f["message"].get<std::string>() + "\n";
  }
  return out;
}

// The parts of JSON Schema that schemas/report/report.schema.json uses: type, const, enum,
// required, properties, additionalProperties, items, minItems / maxItems, minimum / maximum,
// $ref to #/$defs. Appends "path: problem" lines.
void Validate(const json& schema, const json& v, const json& root, const std::string& path,
              std::vector<std::string>& errors) {
  if (schema.contains("$ref")) {
    const std::string ref = schema["$ref"];
    ASSERT_TRUE(ref.starts_with("#/$defs/")) << ref;
    return Validate(root["$defs"][ref.substr(8)], v, root, path, errors);
  }
  auto fail = [&](const std::string& what) { errors.push_back(path + ": " + what); };
  if (schema.contains("type")) {
    const json types = schema["type"].is_array() ? schema["type"] : json::array({schema["type"]});
    bool ok = false;
    for (const json& t : types) {
      const std::string name = t;
      ok = ok || (name == "object" && v.is_object()) || (name == "array" && v.is_array()) ||
           (name == "string" && v.is_string()) || (name == "boolean" && v.is_boolean()) ||
           (name == "null" && v.is_null()) || (name == "number" && v.is_number()) ||
           (name == "integer" && v.is_number_integer());
    }
    if (!ok) return fail("is " + std::string(v.type_name()) + ", expected " + types.dump());
  }
  if (schema.contains("const") && v != schema["const"]) fail("is not " + schema["const"].dump());
  if (schema.contains("enum") &&
      std::find(schema["enum"].begin(), schema["enum"].end(), v) == schema["enum"].end()) {
    fail(v.dump() + " is not one of " + schema["enum"].dump());
  }
  if (v.is_number() && schema.contains("minimum") && v.get<double>() < schema["minimum"])
    fail("below the minimum");
  if (v.is_number() && schema.contains("maximum") && v.get<double>() > schema["maximum"])
    fail("above the maximum");
  if (v.is_object()) {
    for (const json& key : schema.value("required", json::array())) {
      if (!v.contains(key.get<std::string>())) fail("required key " + key.dump() + " is missing");
    }
    const json props = schema.value("properties", json::object());
    for (const auto& [key, sub] : v.items()) {
      if (props.contains(key)) {
        Validate(props[key], sub, root, path + "." + key, errors);
      } else if (schema.value("additionalProperties", json(true)).is_object()) {
        Validate(schema["additionalProperties"], sub, root, path + "." + key, errors);
      }
    }
  }
  if (v.is_array()) {
    if (schema.contains("minItems") && v.size() < schema["minItems"]) fail("too few items");
    if (schema.contains("maxItems") && v.size() > schema["maxItems"]) fail("too many items");
    if (schema.contains("items")) {
      for (size_t i = 0; i < v.size(); ++i)
        Validate(schema["items"], v[i], root, path + "[" + std::to_string(i) + "]", errors);
    }
  }
}

void ExpectMatchesSchema(const json& report) {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  const json schema = json::parse(
      ReadText(fs::path(src ? src : ".") / "schemas" / "report" / "report.schema.json"));
  std::vector<std::string> errors;
  Validate(schema, report, schema, "report.json", errors);
  EXPECT_TRUE(errors.empty()) << errors.size() << " problem(s), first: " << errors.front();
}

class Report : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new TempDir();
    CommandResult gen =
        RunCommand({BinaryPath("giftprep-samples").string(), (world_->path() / "world").string(),
                    "--tasks", "pick_place,bimanual_insert", "--demos", "2", "--no-rgbd"});
    ASSERT_EQ(gen.exit_code, 0) << gen.err;
  }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  fs::path Workspace(const std::string& name, const std::string& config) {
    const fs::path ws = dir_.path() / name;
    fs::create_directories(ws);
    fs::create_directory_symlink(world_->path() / "world" / "libero", ws / "libero");
    WriteText(ws / "giftprep.yaml", config);
    return ws;
  }
  static TempDir* world_;
  TempDir dir_;
};
TempDir* Report::world_ = nullptr;

TEST(ReportHtml, EscapesEveryDataString) {
  using report::Html;
  EXPECT_EQ(report::Escape(R"(<script>alert("x") & 'y'</script>)"),
            "&lt;script&gt;alert(&quot;x&quot;) &amp; &#39;y&#39;&lt;/script&gt;");
  Html h;
  h.Open("td", {{"title", "\"><script>alert(1)</script>"}})
      .Text("<img src=x onerror=alert(1)>")
      .Close("td");
  EXPECT_EQ(h.str(),
            "<td title=\"&quot;&gt;&lt;script&gt;alert(1)&lt;/script&gt;\">&lt;img src=x "
            "onerror=alert(1)&gt;</td>");
}

TEST(ReportHtml, FailingEpisodesAreListedMostSevereFirst) {
  const std::map<std::string, std::string> severity = {
      {"goal_mask_empty", "error"}, {"anchor_missing", "error"}, {"pose_jumps", "warning"}};
  auto episode = [](const std::string& id, const std::vector<std::string>& checks) {
    json findings = json::array();
    for (const std::string& c : checks) findings.push_back({{"check", c}, {"message", "m"}});
    return json{{"episode_id", id}, {"failing_checks", checks}, {"findings", findings}};
  };
  // In id order, as report.json lists them.
  const json episodes = {episode("a/1", {"pose_jumps"}), episode("a/2", {"goal_mask_empty"}),
                         episode("a/3", {}), episode("a/4", {"anchor_missing", "goal_mask_empty"}),
                         episode("a/5", {"goal_mask_empty", "pose_jumps"})};
  std::vector<std::string> order;
  for (const json* e : report::BySeverity(episodes, severity)) order.push_back((*e)["episode_id"]);
  EXPECT_EQ(order, (std::vector<std::string>{"a/4", "a/5", "a/2", "a/1"}));
}

TEST(ReportChecks, ThresholdsTurnMeasurementsIntoFindings) {
  report::ReportOptions o;
  report::EpisodeResult r;
  r.id = "a/b";
  r.measurements = {
      {"goal_masks",
       {{"views",
         {{"agentview", {{"frames", 10}, {"empty_frames", 6}, {"first_empty_frame", 2}}},
          {"wrist", {{"frames", 10}, {"empty_frames", 4}}}}}}},
      {"anchor", {{"entity", "cube"}, {"frame", 9}, {"frames", 10}, {"from", "first_contact"}}},
      {"rot6d", {{"max_error", 0.5}, {"rotations_checked", 4}, {"frame", 3}, {"slot", 1}}},
      {"grasp", {{"distance_m", 0.3}, {"frame", 9}}},
      {"closure", {{"slots", {{{"slot", 2}, {"frames", 10}, {"mismatches", 5}}}}}},
      {"poses", {{"entities", {{{"name", "cube"}, {"max_translation_step_m", 0.5}}}}}},
      // What object_poses will record: the worst frame's fit per entity.
      {"pose_quality",
       {{"entities", {{{"name", "cube"}, {"min_inlier_ratio", 0.2}, {"max_rmse_m", 0.05}}}}}},
      {"features", {{"nan", 1}, {"inf", 0}, {"values", 100}, {"saturated", 0}}}};
  report::EvaluateMeasurements(o, r);
  const auto failing = r.FailingChecks();
  for (const char* c : {"goal_mask_empty", "anchor_late", "rot6d_decode", "grasp_distance",
                        "closure_consistency", "pose_jumps", "pose_quality", "features_finite"}) {
    EXPECT_TRUE(failing.contains(c)) << c;
  }
  EXPECT_FALSE(failing.contains("anchor_missing"));
  size_t mask_findings = 0;
  for (const auto& f : r.findings) mask_findings += f.check == "goal_mask_empty";
  EXPECT_EQ(mask_findings, 1u);  // the wrist view is empty on 40%, under the 50% default
  // Restricting the check to the wrist view clears it; a measurement that says why it could not
  // be taken makes its checks not applicable, with the reason, instead of passing them.
  o.mask_views = {"wrist"};
  report::EpisodeResult q;
  q.measurements = r.measurements;
  q.measurements["pose_quality"] = {{"not_applicable", "no object_poses artifact"}};
  report::EvaluateMeasurements(o, q);
  EXPECT_FALSE(q.FailingChecks().contains("goal_mask_empty"));
  EXPECT_FALSE(q.ran.contains("pose_quality"));
  EXPECT_EQ(q.not_applicable["pose_quality"], "no object_poses artifact");

  // Frames without a confident pose: a finding for a relevant entity beyond the threshold, with
  // the reasons; a distractor hidden as long is no finding.
  report::EpisodeResult c;
  const json good_fit = {{"min_inlier_ratio", 0.9}, {"max_rmse_m", 0.001}};
  json cube = good_fit, mug = good_fit;
  cube.update({{"name", "cube"},
               {"relevant", true},
               {"unconfident_frames", 7},
               {"unconfident_fraction", 0.7},
               {"unconfident_reasons", {{"occluded", 5}, {"inconsistent", 2}}}});
  mug.update({{"name", "mug"}, {"relevant", false}, {"unconfident_fraction", 0.9}});
  c.measurements = {{"pose_quality", {{"entities", {cube, mug}}}}};
  report::EvaluateMeasurements(report::ReportOptions{}, c);
  std::vector<std::string> messages;
  for (const auto& f : c.findings) {
    if (f.check == "pose_quality") messages.push_back(f.message);
  }
  ASSERT_EQ(messages.size(), 1u);
  EXPECT_NE(messages[0].find("entity cube: no confident pose in 7 frames, 0.7 of the episode"),
            std::string::npos)
      << messages[0];
  EXPECT_NE(messages[0].find("\"occluded\":5"), std::string::npos) << messages[0];
  report::ReportOptions lenient;
  lenient.max_unconfident_fraction = 0.8;
  report::EpisodeResult d;
  d.measurements = c.measurements;
  report::EvaluateMeasurements(lenient, d);
  EXPECT_FALSE(d.FailingChecks().contains("pose_quality"));
}

TEST_F(Report, CleanSamplesPassEveryErrorCheckAndTheReportIsComplete) {
  const fs::path ws = Workspace("ws", Config(""));
  CommandResult r = Giftprep(ws, {"report", "--fail-on", "error"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("report: 4 episodes (4 checked, 0 failed to build"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("html: " + (ws / "out" / "report" / "report.html").string()),
            std::string::npos)
      << r.out;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  EXPECT_EQ(report["schema"], "giftprep.report");
  ExpectMatchesSchema(report);
  // Chart titles in words, the symbols beside them.
  EXPECT_EQ(report["histograms"]["token_channels"][7]["label"],
            "rotation of slot k in the anchor frame, entry 4 of 6");
  EXPECT_NE(ReadText(ws / "out" / "report" / "report.html")
                .find("rotation of slot k in the anchor frame, entry 4 of 6 (u[7] r6(k|a)[3]"),
            std::string::npos);
  EXPECT_EQ(report["summary"]["episodes"], 4);
  EXPECT_EQ(report["summary"]["checked"], 4);
  EXPECT_TRUE(report["summary"]["passed"]) << report["summary"].dump();
  ASSERT_EQ(report["checks"].size(), report::Checks().size());
  for (const json& c : report["checks"]) {
    SCOPED_TRACE(c["name"].get<std::string>());
    if (c["severity"] == "error") {
      EXPECT_NE(c["status"], "fail") << c.dump();
    }
    EXPECT_TRUE(c["status"] == "pass" || c["status"] == "fail" || c["status"] == "not_applicable");
  }
  for (const char* name :
       {"frames_checked", "build_failures", "schema_conformance", "frame_counts",
        "artifact_integrity", "cache_integrity", "goal_mask_empty", "anchor_missing", "anchor_late",
        "rot6d_decode", "grasp_distance", "closure_consistency", "pose_jumps", "features_finite",
        "features_fp16_saturation"}) {
    EXPECT_EQ(Check(report, name)["status"], "pass") << name;
    EXPECT_EQ(Check(report, name)["checked"], 4) << name;
  }
  // The simulator's poses are privileged: ICP quality is not applicable, and says why.
  const json& quality = Check(report, "pose_quality");
  EXPECT_EQ(quality["status"], "not_applicable");
  EXPECT_NE(quality["reason"].get<std::string>().find("object_poses"), std::string::npos);
  // Every committed artifact of every episode was re-hashed; the cache index was checked.
  EXPECT_GE(report["integrity"]["artifacts"]["files"], 4 * 9);
  EXPECT_EQ(report["integrity"]["cache"]["entries_matched"], 4);
  EXPECT_TRUE(report["integrity"]["cache"]["digest_matches_record"]);
  // Per-episode records with the measured figures.
  ASSERT_EQ(report["episodes"].size(), 4u);
  for (size_t i = 0; i < kEpisodes.size(); ++i) {
    const json& e = report["episodes"][i];
    EXPECT_EQ(e["episode_id"], kEpisodes[i]);
    EXPECT_EQ(e["status"], "checked");
    EXPECT_GT(e["frames"].get<int>(), 40);
    EXPECT_LT(e["metrics"]["rot6d_max_error"].get<double>(), 1e-5);
    EXPECT_LT(e["metrics"]["grasp_distance_m"].get<double>(), 0.05);
  }
  // Histograms: 20 token channels over every valid slot; mask areas per view.
  const json& channels = report["histograms"]["token_channels"];
  ASSERT_EQ(channels.size(), 20u);
  double roles = 0;
  for (const json& b : channels[0]["counts"]) roles += b.get<double>();
  EXPECT_GT(roles, 4 * 40 * 3);  // at least 3 valid slots per frame
  EXPECT_TRUE(report["histograms"]["mask_area"]["views"].contains("robot0_eye_in_hand"));
  // Thumbnails: every episode (a sample, as none fails), the anchor projected inside the image
  // onto its own goal-mask pixels (the anchor is instruction-relevant) at the anchor frame.
  const json& cards = report["thumbnails"]["cards"];
  ASSERT_EQ(cards.size(), 4u);
  for (const json& c : cards) {
    SCOPED_TRACE(c.dump());
    ASSERT_TRUE(c["anchor_pixel"].is_array());
    const std::string id = c["episode_id"];
    auto goal = SafetensorsFile::Open(ws / "out" / "goal_masks" / id / "goal_masks.safetensors");
    ASSERT_TRUE(goal.ok());
    auto full = goal->Read<uint8_t>(c["camera"].get<std::string>() + "/full");
    const auto& shape = goal->entries().at(c["camera"].get<std::string>() + "/full").shape;
    const int64_t H = shape[1], W = shape[2], t = c["frame"];
    const auto u = std::lround(c["anchor_pixel"][0].get<double>());
    const auto v = std::lround(c["anchor_pixel"][1].get<double>());
    bool near_mask = false;  // the entity's pose body may sit just off its visible pixels
    for (int64_t y = std::max<int64_t>(0, v - 3); y <= std::min(H - 1, v + 3); ++y)
      for (int64_t x = std::max<int64_t>(0, u - 3); x <= std::min(W - 1, u + 3); ++x)
        near_mask = near_mask || (*full)[static_cast<size_t>((t * H + y) * W + x)] != 0;
    EXPECT_TRUE(near_mask);
  }
  // The first report has nothing to drift from; the second compares and finds no change.
  EXPECT_FALSE(report["drift"]["previous"]["found"]);
  CommandResult again = Giftprep(ws, {"report"});
  ASSERT_EQ(again.exit_code, 0) << again.out << again.err;
  const json second = ReadJson(ws / "out" / "report" / "report.json");
  EXPECT_TRUE(second["drift"]["previous"]["found"]);
  EXPECT_FALSE(second["drift"]["previous"]["modified_since_written"]);
  EXPECT_TRUE(second["drift"]["newly_failing"].empty());
  EXPECT_TRUE(second["drift"]["episodes_added"].empty());
  for (const json& m : second["drift"]["metrics"]) EXPECT_EQ(m["delta"], 0.0) << m.dump();
  // The HTML is self-contained: inline SVG and data: images, nothing fetched, no script.
  const std::string html = ReadText(ws / "out" / "report" / "report.html");
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_NE(html.find("src=\"data:image/png;base64,"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://"), html.find("http://www.w3.org/2000/svg"));  // SVG's namespace
  EXPECT_EQ(html.find("https://"), std::string::npos);
}

// Flips bytes inside a file and gives it back its size, mtime and inode: what bit rot looks like
// to the engine's stat cache.
void CorruptInPlaceKeepingMtime(const fs::path& file) {
  struct stat before {};
  ASSERT_EQ(::stat(file.c_str(), &before), 0);
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(fs::file_size(file) - 64));
    const char junk[8] = {'\x7f', '\x7f', '\x7f', '\x7f', '\x7f', '\x7f', '\x7f', '\x7f'};
    f.write(junk, sizeof(junk));
  }
  const struct timespec times[2] = {before.st_atim, before.st_mtim};
  ASSERT_EQ(::utimensat(AT_FDCWD, file.c_str(), times, 0), 0);
  struct stat after {};
  ASSERT_EQ(::stat(file.c_str(), &after), 0);
  ASSERT_EQ(after.st_ino, before.st_ino);
  ASSERT_EQ(after.st_mtim.tv_nsec, before.st_mtim.tv_nsec);
}

TEST_F(Report, CorruptedCacheFileIsFlaggedAndTheFixIsNamed) {
  const fs::path ws = Workspace("ws", Config(""));
  ASSERT_EQ(Giftprep(ws, {"report"}).exit_code, 0);
  const json index = ReadJson(ws / "out" / "cache" / "index.json");
  const std::string id = index["episodes"][2]["episode_id"];
  const fs::path file = ws / "out" / "cache" / index["episodes"][2]["path"].get<std::string>();
  const std::string original = ReadText(file);

  // Silent corruption: `make` trusts the unchanged stat, so only the report's re-hash sees it.
  CorruptInPlaceKeepingMtime(file);
  CommandResult r = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(r.exit_code, kFindingsExit) << r.out << r.err;
  EXPECT_NE(r.out.find("FAIL  error    cache_integrity"), std::string::npos) << r.out;
  json report = ReadJson(ws / "out" / "report" / "report.json");
  ExpectMatchesSchema(report);
  EXPECT_FALSE(report["summary"]["passed"]);
  EXPECT_EQ(Failing(Check(report, "cache_integrity")), std::vector<std::string>{id});
  EXPECT_EQ(Check(report, "artifact_integrity")["status"], "pass");
  const std::string why = Findings(report, id, "cache_integrity");
  EXPECT_NE(why.find("differs from the"), std::string::npos) << why;
  EXPECT_NE(why.find("giftprep make --force=cache -e " + id), std::string::npos) << why;
  // Drift: the episode is newly failing that check.
  ASSERT_EQ(report["drift"]["newly_failing"].size(), 1u) << report["drift"].dump();
  EXPECT_EQ(report["drift"]["newly_failing"][0]["episode_id"], id);
  EXPECT_EQ(report["drift"]["newly_failing"][0]["checks"], json({"cache_integrity"}));
  const std::string html = ReadText(ws / "out" / "report" / "report.html");
  EXPECT_NE(html.find("id=\"integrity-findings\""), std::string::npos);
  // Without --fail-on a finding is not an error of the command.
  EXPECT_EQ(Giftprep(ws, {"report"}).exit_code, 0);

  // The named fix rebuilds the same bytes, and the report passes again.
  CommandResult fix = Giftprep(ws, {"make", "--force=cache", "-e", id});
  ASSERT_EQ(fix.exit_code, 0) << fix.out << fix.err;
  EXPECT_EQ(ReadText(file), original);
  CommandResult clean = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(clean.exit_code, 0) << clean.out << clean.err;
  report = ReadJson(ws / "out" / "report" / "report.json");
  EXPECT_EQ(report["drift"]["no_longer_failing"].size(), 1u);

  // A corruption that changes the mtime is seen by make, which rebuilds the file before the
  // report runs; the report says so, and finds the rebuilt file intact.
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(fs::file_size(file) - 64));
    f.write("garbage!", 8);
  }
  CommandResult visible = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(visible.exit_code, 0) << visible.out << visible.err;
  EXPECT_NE(visible.out.find("rebuilt first (changed on disk): cache " + id + ": output modified"),
            std::string::npos)
      << visible.out;
  EXPECT_EQ(ReadText(file), original);
}

// The committed outputs of one episode, copied so that a test may break them, keyed by stage as
// MeasureEpisode takes them.
std::map<std::string, UpstreamOutputs> CopyOutputs(const fs::path& out, const std::string& id,
                                                   const fs::path& to) {
  std::map<std::string, UpstreamOutputs> up;
  for (const char* stage : {"replay", "goal_masks", "affordance", "teacher_features"}) {
    UpstreamOutputs& u = up[stage];
    u.episode_artifact = std::string(stage) == "replay";
    for (const auto& f : fs::directory_iterator(out / stage / id)) {
      const fs::path copy = to / stage / f.path().filename();
      fs::create_directories(copy.parent_path());
      fs::copy_file(f.path(), copy);
      u.files.push_back(copy);
    }
  }
  return up;
}

void EditJson(const fs::path& file, const std::function<void(json&)>& edit) {
  json j = json::parse(ReadText(file));
  edit(j);
  WriteText(file, j.dump(1));
}

TEST_F(Report, BrokenStageDocumentsAreNamedByFileAndKey) {
  const fs::path ws = Workspace("ws", Config(""));
  ASSERT_EQ(Giftprep(ws, {"make", "goal_masks", "teacher_features", "affordance"}).exit_code, 0);
  const std::string id = kEpisodes[2];
  const fs::path copy = dir_.path() / "copy";
  const auto up = CopyOutputs(ws / "out", id, copy);
  const json clean = report::MeasureEpisode(id, up, {});
  ASSERT_TRUE(clean.is_object());
  EXPECT_FALSE(clean["problems"].contains("schema_conformance")) << clean["problems"].dump();
  EXPECT_TRUE(clean["anchor"].contains("entity")) << clean["anchor"].dump();

  EditJson(copy / "affordance" / "affordance.json", [](json& j) { j["anchor"]["frame"] = "late"; });
  EditJson(copy / "goal_masks" / "goal_masks.json", [](json& j) { j["grid"] = {16}; });
  EditJson(copy / "teacher_features" / "features.json", [](json& j) { j["dtype"] = "F32"; });
  const json broken = report::MeasureEpisode(id, up, {});
  const std::string problems = broken["problems"]["schema_conformance"].dump();
  for (const char* expected :
       {"affordance/affordance.json: anchor.frame: expected an integer, got string",
        "goal_masks/goal_masks.json: grid: [16] is not [h, w]",
        "teacher_features/features.json: dtype: 'F32' is neither F16 nor BF16"}) {
    EXPECT_NE(problems.find(expected), std::string::npos) << expected << "\n" << problems;
  }
  // What could not be read is not measured, and says why; the goal masks' own tensors still are.
  EXPECT_TRUE(broken["anchor"].contains("not_applicable")) << broken["anchor"].dump();
  EXPECT_TRUE(broken["features"].contains("not_applicable")) << broken["features"].dump();
  EXPECT_TRUE(broken["goal_masks"].contains("views")) << broken["goal_masks"].dump();
}

TEST_F(Report, AReportOnNoFramesFails) {
  // A source of another kind than its files (init over a folder of text files): every episode
  // lists, none has an episode artifact, and no check has anything to look at.
  const fs::path ws =
      Workspace("ws", Config("", "  - {name: notes, kind: files, path: notes, pattern: '*'}\n"));
  fs::create_directories(ws / "notes");
  WriteText(ws / "notes" / "a.txt", "not an episode");
  CommandResult r = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(r.exit_code, kFindingsExit) << r.out << r.err;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  ExpectMatchesSchema(report);
  EXPECT_FALSE(report["summary"]["passed"]);
  const json& check = Check(report, "frames_checked");
  EXPECT_EQ(check["status"], "fail");
  EXPECT_NE(check["dataset_findings"].dump().find("no frame was checked: 1 episode(s) listed"),
            std::string::npos)
      << check.dump();
}

TEST_F(Report, InspectShowsContent) {
  // `inspect` of an episode, a cache file and a source file shows what they hold.
  const fs::path ws = Workspace("ws", Config(""));
  ASSERT_EQ(Giftprep(ws, {"report"}).exit_code, 0);
  const std::string id = "libero/pick_place/demo_0";
  CommandResult episode = Giftprep(ws, {"inspect", id, "--json"});
  ASSERT_EQ(episode.exit_code, 0) << episode.err;
  const json e = json::parse(episode.out);
  EXPECT_EQ(e["kind"], "episode");
  EXPECT_EQ(e["episode"]["instruction"], "put the red cube in the basket") << e.dump();
  EXPECT_EQ(e["episode"]["cameras"], json({"agentview 128x128", "robot0_eye_in_hand 128x128"}));
  EXPECT_GT(e["episode"]["frames_kept"].get<int64_t>(), 0);
  EXPECT_TRUE(e["anchor"]["entity"].is_string()) << e.dump();
  EXPECT_EQ(e["report"]["status"], "checked") << e.dump();
  EXPECT_EQ(e["stages"]["replay"]["state"], "built");
  EXPECT_EQ(e.dump().find("inode"), std::string::npos) << e.dump();

  const json index = ReadJson(ws / "out" / "cache" / "index.json");
  const fs::path file = ws / "out" / "cache" / index["episodes"][0]["path"].get<std::string>();
  CommandResult cache = Giftprep(ws, {"inspect", file.string(), "--json"});
  ASSERT_EQ(cache.exit_code, 0) << cache.err;
  const json c = json::parse(cache.out);
  EXPECT_EQ(c["kind"], "safetensors");
  bool tokens = false;
  for (const json& t : c["tensors"]) {
    if (t["name"] != "affordance/tokens") continue;
    tokens = true;
    EXPECT_EQ(t["dtype"], "F32");
    EXPECT_EQ(t["shape"][1], 5);
    EXPECT_EQ(t["shape"][2], 20);
  }
  EXPECT_TRUE(tokens) << c.dump();
  EXPECT_TRUE(c["metadata"]["metadata"].is_object()) << c.dump();

  CommandResult source =
      Giftprep(ws, {"inspect", (ws / "libero" / "pick_place_demo.hdf5").string(), "--json"});
  ASSERT_EQ(source.exit_code, 0) << source.err;
  const json h = json::parse(source.out);
  EXPECT_EQ(h["model"]["assets"], "resolve") << h.dump();
  EXPECT_EQ(h["model"]["source"], "libero");
  const std::vector<std::string> cameras = h["model"]["cameras"];
  EXPECT_NE(std::find(cameras.begin(), cameras.end(), "agentview"), cameras.end()) << h.dump();

  // A file that is not safetensors is refused, naming it.
  WriteText(ws / "bad.safetensors", "not a tensor file");
  CommandResult bad = Giftprep(ws, {"inspect", (ws / "bad.safetensors").string()});
  EXPECT_EQ(bad.exit_code, 2) << bad.out << bad.err;
  EXPECT_NE(bad.err.find("bad.safetensors"), std::string::npos) << bad.err;
}

TEST_F(Report, EmptyGoalMaskIsFlagged) {
  // A source without a BDDL lists its entities by hand (robomimic / robosuite files): here the
  // list names a distractor the robot never approaches, so the wrist camera never sees it.
  const fs::path ws = Workspace(
      "ws", Config("",
                   "  - {name: libero, kind: sim_hdf5, path: libero, pattern: 'bimanual*'}\n"
                   "  - {name: mislabeled, kind: sim_hdf5, path: libero/pick_place_demo.hdf5,"
                   " entities: [green_cylinder_1]}\n"));
  CommandResult r = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(r.exit_code, kFindingsExit) << r.out << r.err;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  const std::vector<std::string> bad = {"mislabeled/pick_place/demo_0",
                                        "mislabeled/pick_place/demo_1"};
  EXPECT_EQ(Failing(Check(report, "goal_mask_empty")), bad);
  const std::string why = Findings(report, bad[0], "goal_mask_empty");
  EXPECT_NE(why.find("view robot0_eye_in_hand: the goal mask is empty on"), std::string::npos)
      << why;
  EXPECT_EQ(why.find("view agentview"), std::string::npos) << why;  // visible there
  // Its thumbnail shows the failing view at the first empty frame, not the primary view.
  bool carded = false;
  for (const json& card : report["thumbnails"]["cards"]) {
    if (card["episode_id"] != bad[0]) continue;
    carded = true;
    EXPECT_EQ(card["camera"], "robot0_eye_in_hand") << card.dump();
    const auto at = why.find("first at frame ");
    ASSERT_NE(at, std::string::npos) << why;
    EXPECT_EQ(card["frame"], std::stoll(why.substr(at + 15))) << card.dump() << why;
  }
  EXPECT_TRUE(carded) << report["thumbnails"].dump();
  // The same mistake leaves no relevant entity touched: the anchor is missing too.
  EXPECT_EQ(Failing(Check(report, "anchor_missing")), bad);
  EXPECT_EQ(Check(report, "anchor_late")["not_applicable"], 2);
  // Only the wrist view fails: limiting the check to agentview clears it.
  WriteText(ws / "giftprep.yaml",
            ReadText(ws / "giftprep.yaml") + "report: {goal_masks: {views: [agentview]}}\n");
  ASSERT_EQ(Giftprep(ws, {"report"}).exit_code, 0);
  const json narrowed = ReadJson(ws / "out" / "report" / "report.json");
  EXPECT_EQ(Check(narrowed, "goal_mask_empty")["status"], "pass");
  EXPECT_EQ(Check(narrowed, "anchor_missing")["status"], "fail");
}

void WritePrecomputed(const fs::path& file, int64_t frames, bool nan_at_frame_3) {
  // features [N, 2, 4, 4, 3] = 0.25 + row: finite and far from fp16's limit.
  const int64_t N = frames;
  std::vector<float> f(static_cast<size_t>(N * 2 * 16 * 3));
  for (size_t i = 0; i < f.size(); ++i) f[i] = 0.25f + static_cast<float>(i / (2 * 16 * 3));
  if (nan_at_frame_3) f[static_cast<size_t>(3 * 2 * 16 * 3 + 5)] = std::nanf("");
  std::vector<int64_t> rows(static_cast<size_t>(N));
  for (int64_t n = 0; n < N; ++n) rows[static_cast<size_t>(n)] = n;
  fs::create_directories(file.parent_path());
  ASSERT_TRUE(WriteSafetensors(file,
                               {MakeTensorView("features", f, {N, 2, 4, 4, 3}),
                                MakeTensorView("frame_index", rows, {N})},
                               {{"teacher_id", "test-pattern"},
                                {"views", R"(["agentview","robot0_eye_in_hand"])"}})
                  .ok());
}

TEST_F(Report, NanFeatureIsFlaggedByTheFeaturesCheck) {
  // Precomputed teacher features (the user's own files), one of which holds a NaN at frame 3.
  // teacher_features refuses that episode, so no cache file carries the NaN; the report shows
  // the episode as failed, under the features check, with the teacher's reason.
  const fs::path ws = Workspace("ws", Config("teacher_features: {teacher: precomputed}\n"));
  ASSERT_EQ(Giftprep(ws, {"make", "replay"}).exit_code, 0);
  const std::string bad = "libero/pick_place/demo_1";
  for (const std::string& id : kEpisodes) {
    const json episode = ReadJson(ws / "out" / "replay" / id / "episode.json");
    WritePrecomputed(ws / "features" / (id + ".safetensors"), episode["filters"]["source_frames"],
                     id == bad);
  }
  CommandResult r = Giftprep(ws, {"report", "--fail-on", "error"});
  EXPECT_EQ(r.exit_code, kFindingsExit) << r.out << r.err;
  EXPECT_NE(r.out.find("FAIL  error    features_finite"), std::string::npos) << r.out;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  ExpectMatchesSchema(report);
  EXPECT_EQ(Failing(Check(report, "features_finite")), std::vector<std::string>{bad});
  EXPECT_EQ(Check(report, "build_failures")["status"], "pass");  // the failure is attributed
  const json& e = EpisodeOf(report, bad);
  EXPECT_EQ(e["status"], "failed");
  const std::string why = Findings(report, bad, "features_finite");
  EXPECT_NE(why.find("NaN"), std::string::npos) << why;
  EXPECT_NE(why.find("frame 3"), std::string::npos) << why;
  EXPECT_EQ(report["summary"]["failed"], 1);
  EXPECT_EQ(report["summary"]["checked"], 3);
  // The other episodes were built and checked (make -k), their features measured.
  EXPECT_EQ(Check(report, "features_fp16_saturation")["checked"], 3);
  EXPECT_EQ(report["integrity"]["cache"]["entries_matched"], 3);
}

TEST_F(Report, BadThresholdsAreRejectedNamingTheField) {
  const fs::path ws = Workspace("ws", Config("report: {goal_masks: {max_empty_fraction: 1.5}}\n"));
  CommandResult range = Giftprep(ws, {"report"});
  EXPECT_EQ(range.exit_code, 2);
  EXPECT_NE(range.err.find("report.goal_masks.max_empty_fraction: 1.5 is not in [0, 1]"),
            std::string::npos)
      << range.err;
  WriteText(ws / "giftprep.yaml", Config("report: {grasp: {max_distance: 0.2}}\n"));
  CommandResult typo = Giftprep(ws, {"report"});
  EXPECT_EQ(typo.exit_code, 2);
  EXPECT_NE(typo.err.find("report.grasp.max_distance: unknown key (did you mean "
                          "'max_distance_m'?)"),
            std::string::npos)
      << typo.err;
  WriteText(ws / "giftprep.yaml",
            Config("report: {grasp: {min_distance_m: 0.2, max_distance_m: 0.1}}\n"));
  CommandResult crossed = Giftprep(ws, {"report"});
  EXPECT_EQ(crossed.exit_code, 2);
  EXPECT_NE(crossed.err.find("report.grasp.min_distance_m: 0.2 must be < "
                             "report.grasp.max_distance_m (0.1)"),
            std::string::npos)
      << crossed.err;
  EXPECT_FALSE(fs::exists(ws / "out"));  // refused before anything was built
  WriteText(ws / "giftprep.yaml", Config(""));
  EXPECT_EQ(RunCommand({BinaryPath("giftprep").string(), "-w", ws.string(), "report", "--fail-on",
                        "sometimes"})
                .exit_code,
            2);
}

// The DOM and a screenshot from headless Chromium (Debian `chromium`, installed by
// tools/bootstrap).
constexpr char kChromium[] = "/usr/bin/chromium";

CommandResult Chromium(const fs::path& profile, std::vector<std::string> args) {
  std::vector<std::string> argv = {"/usr/bin/timeout",
                                   "120",
                                   kChromium,
                                   "--headless",
                                   "--no-sandbox",
                                   "--disable-gpu",
                                   "--disable-dev-shm-usage",
                                   "--user-data-dir=" + profile.string()};
  argv.insert(argv.end(), args.begin(), args.end());
  return RunCommand(argv);
}

TEST_F(Report, ScriptInAnInstructionRendersAsTextInChromium) {
  ASSERT_TRUE(fs::exists(kChromium)) << kChromium << " is missing: run tools/bootstrap";
  const std::string instruction = "<script>alert(1)</script> put \"both\" & 'all' away";
  const fs::path ws = Workspace(
      "ws", Config("", "  - {name: libero, kind: sim_hdf5, path: libero, instruction: \"" +
                           std::string("<script>alert(1)</script> put \\\"both\\\" & 'all' away") +
                           "\"}\n"));
  CommandResult r = Giftprep(ws, {"report"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  EXPECT_EQ(report["episodes"][0]["instruction"], instruction);
  const fs::path html = ws / "out" / "report" / "report.html";
  const std::string text = ReadText(html);
  EXPECT_EQ(text.find("<script"), std::string::npos);
  EXPECT_NE(text.find("&lt;script&gt;alert(1)&lt;/script&gt; put &quot;both&quot; &amp; "
                      "&#39;all&#39; away"),
            std::string::npos);

  const std::string url = "file://" + html.string();
  CommandResult dom = Chromium(dir_.path() / "profile", {"--dump-dom", url});
  ASSERT_EQ(dom.exit_code, 0) << dom.err;
  // Chromium serialises the parsed DOM: the instruction is a text node (its < and > escaped
  // again on output), and the page holds no script element that could have run.
  EXPECT_NE(dom.out.find("&lt;script&gt;alert(1)&lt;/script&gt; put \"both\" &amp; 'all' away"),
            std::string::npos)
      << dom.out.substr(0, 2000);
  EXPECT_EQ(dom.out.find("<script"), std::string::npos);
  EXPECT_NE(dom.out.find("<title>giftprep report: 4 episodes, PASS</title>"), std::string::npos);
  EXPECT_NE(dom.out.find("<h1>giftprep validation report</h1>"), std::string::npos);
  EXPECT_NE(dom.out.find("4 episodes: 4 checked, 0 failed to build"), std::string::npos);
  for (const char* section : {"id=\"checks\"", "id=\"failing\"", "id=\"episodes\"",
                              "id=\"token-histograms\"", "id=\"mask-histograms\"",
                              "id=\"integrity\"", "id=\"drift\"", "id=\"check-cache_integrity\""}) {
    EXPECT_NE(dom.out.find(section), std::string::npos) << section;
  }
  size_t images = 0;
  for (size_t p = dom.out.find("data:image/png;base64,"); p != std::string::npos;
       p = dom.out.find("data:image/png;base64,", p + 1)) {
    ++images;
  }
  EXPECT_EQ(images, 4u);

  const fs::path shot = dir_.path() / "report.png";
  CommandResult png = Chromium(dir_.path() / "profile",
                               {"--screenshot=" + shot.string(), "--window-size=1280,2000", url});
  ASSERT_EQ(png.exit_code, 0) << png.err;
  ASSERT_TRUE(fs::exists(shot));
  EXPECT_GT(fs::file_size(shot), 20000u);
  const cv::Mat image = cv::imread(shot.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.cols, 1280);
  EXPECT_EQ(image.rows, 2000);
  // A rendered page, not a blank one: many colours, and the page's red / green badges.
  cv::Scalar mean, stddev;
  cv::meanStdDev(image, mean, stddev);
  EXPECT_GT(stddev[0] + stddev[1] + stddev[2], 30.0);
  int green_badge = 0;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);  // BGR; .pass is #2e7d32
      green_badge +=
          std::abs(p[0] - 0x32) < 12 && std::abs(p[1] - 0x7d) < 12 && std::abs(p[2] - 0x2e) < 12;
    }
  }
  EXPECT_GT(green_badge, 500);
}

// The failing-episodes table as a browser renders it: episodes with error findings first, then
// those with warnings only, although report.json lists them by id (libero/... before
// mislabeled/...). The mislabeled source names a distractor the robot never touches (errors:
// anchor missing, goal mask empty); a tiny pose-step limit gives every episode a warning.
TEST_F(Report, FailingEpisodesAreShownMostSevereFirstInChromium) {
  ASSERT_TRUE(fs::exists(kChromium)) << kChromium << " is missing: run tools/bootstrap";
  const fs::path ws = Workspace(
      "ws", Config("report: {poses: {max_translation_step_m: 0.000001}}\n",
                   "  - {name: libero, kind: sim_hdf5, path: libero, pattern: 'bimanual*'}\n"
                   "  - {name: mislabeled, kind: sim_hdf5, path: libero/pick_place_demo.hdf5,"
                   " entities: [green_cylinder_1]}\n"));
  CommandResult r = Giftprep(ws, {"report"});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const json report = ReadJson(ws / "out" / "report" / "report.json");
  std::vector<std::string> listed;  // report.json's order
  for (const json& e : report["episodes"]) listed.push_back(e["episode_id"]);
  const std::vector<std::string> warned = {"libero/bimanual_insert/demo_0",
                                           "libero/bimanual_insert/demo_1"};
  const std::vector<std::string> erred = {"mislabeled/pick_place/demo_0",
                                          "mislabeled/pick_place/demo_1"};
  std::vector<std::string> by_id = warned;
  by_id.insert(by_id.end(), erred.begin(), erred.end());
  ASSERT_EQ(listed, by_id);
  EXPECT_EQ(Failing(Check(report, "pose_jumps")), by_id);
  EXPECT_EQ(Failing(Check(report, "anchor_missing")), erred);

  const std::string url = "file://" + (ws / "out" / "report" / "report.html").string();
  CommandResult dom = Chromium(dir_.path() / "profile", {"--dump-dom", url});
  ASSERT_EQ(dom.exit_code, 0) << dom.err;
  std::vector<std::string> shown;
  const std::string row = "<tr class=\"failing-episode\"><td class=\"id\">";
  for (size_t p = dom.out.find(row); p != std::string::npos; p = dom.out.find(row, p + 1)) {
    const size_t start = p + row.size();
    shown.push_back(dom.out.substr(start, dom.out.find('<', start) - start));
  }
  std::vector<std::string> most_severe_first = erred;
  most_severe_first.insert(most_severe_first.end(), warned.begin(), warned.end());
  EXPECT_EQ(shown, most_severe_first) << dom.out.substr(0, 4000);

  // On screen: in the failing table, the first row carries a red (error) badge and the last row
  // only orange (warning) ones. The page is cut down to that table so that rows map to bands.
  const fs::path only_table = dir_.path() / "failing.html";
  const std::string html = ReadText(ws / "out" / "report" / "report.html");
  const size_t table = html.find("<tr class=\"failing-episode\">");
  ASSERT_NE(table, std::string::npos);
  const size_t head_end = html.find("</head>");
  ASSERT_NE(head_end, std::string::npos);
  WriteText(only_table, html.substr(0, head_end) + "</head><body><table>" +
                            html.substr(table, html.find("</table>", table) - table) +
                            "</table></body></html>");
  const fs::path shot = dir_.path() / "failing.png";
  CommandResult png = Chromium(
      dir_.path() / "profile",
      {"--screenshot=" + shot.string(), "--window-size=1280,900", "file://" + only_table.string()});
  ASSERT_EQ(png.exit_code, 0) << png.err;
  const cv::Mat image = cv::imread(shot.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty());
  auto rows_with = [&](int r, int g, int b) {  // image rows holding that badge colour
    std::vector<int> ys;
    for (int y = 0; y < image.rows; ++y) {
      int n = 0;
      for (int x = 0; x < image.cols; ++x) {
        const cv::Vec3b p = image.at<cv::Vec3b>(y, x);  // BGR
        n += std::abs(p[2] - r) < 12 && std::abs(p[1] - g) < 12 && std::abs(p[0] - b) < 12;
      }
      if (n > 3) ys.push_back(y);
    }
    return ys;
  };
  const std::vector<int> red = rows_with(0xc6, 0x28, 0x28);     // .fail-error
  const std::vector<int> orange = rows_with(0xef, 0x8f, 0x00);  // .fail-warning
  ASSERT_FALSE(red.empty());
  ASSERT_FALSE(orange.empty());
  EXPECT_LT(red.back(), orange.back()) << "the lowest row holds an error badge";
  EXPECT_LE(red.front(), orange.front()) << "a warning-only row is above every error row";
}

}  // namespace
}  // namespace giftprep::testing

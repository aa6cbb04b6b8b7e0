#include "stages/report/report_html.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <tuple>

#include "stages/report/html.h"
#include "stages/report/measure.h"

namespace giftprep::report {

std::vector<const nlohmann::json*> BySeverity(const nlohmann::json& episodes,
                                              const std::map<std::string, std::string>& severity) {
  struct Ranked {
    const nlohmann::json* episode;
    size_t errors = 0;
    size_t warnings = 0;
  };
  std::vector<Ranked> ranked;
  for (const nlohmann::json& e : episodes) {
    if (e["findings"].empty()) continue;
    Ranked r{&e};
    for (const nlohmann::json& c : e["failing_checks"]) {
      auto it = severity.find(c.get<std::string>());
      (it != severity.end() && it->second == "warning" ? r.warnings : r.errors) += 1;
    }
    ranked.push_back(r);
  }
  std::stable_sort(ranked.begin(), ranked.end(), [](const Ranked& a, const Ranked& b) {
    return std::tie(b.errors, b.warnings) < std::tie(a.errors, a.warnings);
  });
  std::vector<const nlohmann::json*> out;
  for (const Ranked& r : ranked) out.push_back(r.episode);
  return out;
}

namespace {

using nlohmann::json;

constexpr Literal kStyle = R"(
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",sans-serif;margin:24px;color:#1d1d1f;background:#fafafa}
h1{font-size:22px;margin:0 0 4px}h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #ddd;padding-bottom:4px}
table{border-collapse:collapse;background:#fff;width:100%}td,th{border:1px solid #e0e0e0;padding:4px 6px;text-align:left;vertical-align:top}
th{background:#f0f0f0}code{font-size:12px}.small{font-size:12px;color:#555}
.badge{display:inline-block;padding:1px 7px;border-radius:9px;font-size:12px;font-weight:600;color:#fff}
.pass{background:#2e7d32}.fail-error{background:#c62828}.fail-warning{background:#ef8f00}.na{background:#8a8a8a}
.verdict{font-size:16px;padding:3px 12px}
.cards{display:flex;flex-wrap:wrap;gap:12px}.card{background:#fff;border:1px solid #ddd;border-radius:6px;padding:8px;width:340px}
.card.failing{border-color:#c62828}.card img{width:160px;height:auto;image-rendering:pixelated;float:left;margin:0 8px 4px 0}
.card .id{font-weight:600;word-break:break-all}.card .instr{font-style:italic}
.hists{display:flex;flex-wrap:wrap;gap:10px}figure{margin:0;background:#fff;border:1px solid #eee;padding:4px}
figcaption{font-size:12px;color:#333}.bar{fill:#4a78b5}.axis{stroke:#999}.frame{fill:none;stroke:#ccc}
.tick{font-size:10px;fill:#555}.legend span{font-size:11px;margin-right:8px}.plot{clear:both;border:0;padding:4px 0 0}
ul.findings{margin:4px 0 0;padding-left:18px}pre{background:#fff;border:1px solid #e0e0e0;padding:8px;overflow:auto}
)";

std::string Str(const json& j) {
  if (j.is_string()) return j.get<std::string>();
  if (j.is_null()) return "";
  if (j.is_number_float()) return Fmt(j.get<double>(), 6);
  return j.dump();
}

const char* BadgeClass(const std::string& status, const std::string& severity) {
  if (status == "pass") return "badge pass";
  if (status == "not_applicable") return "badge na";
  return severity == "warning" ? "badge fail-warning" : "badge fail-error";
}
std::string BadgeText(const std::string& status) {
  return status == "pass" ? "PASS" : status == "fail" ? "FAIL" : "N/A";
}

void Badge(Html& h, const std::string& status, const std::string& severity) {
  h.Element("span", BadgeText(status), {{"class", BadgeClass(status, severity)}});
}

void Header(Html& h, const json& report) {
  const json& s = report["summary"];
  const bool passed = s.value("passed", false);
  h.Open("header");
  h.Element("h1", "giftprep validation report");
  h.Element(
      "span", passed ? "PASS: no error check fails" : "FAIL: an error check fails",
      {{"class", passed ? "badge pass verdict" : "badge fail-error verdict"}, {"id", "verdict"}});
  h.Open("p", {{"id", "summary"}});
  h.Text(Str(s["episodes"]) + " episodes: " + Str(s["checked"]) + " checked, " + Str(s["failed"]) +
         " failed to build, " + Str(s["excluded"]) + " excluded, " + Str(s["no_artifact"]) +
         " without an episode artifact; " + Str(s["frames"]) + " frames checked. " +
         Str(s["failing_error_checks"]) + " error check(s) and " +
         Str(s["failing_warning_checks"]) + " warning check(s) fail; " +
         Str(s["episodes_with_errors"]) + " episode(s) with errors, " +
         Str(s["episodes_with_only_warnings"]) + " with warnings only.");
  h.Close("p");
  h.Close("header");
}

void ChecksTable(Html& h, const json& report) {
  h.Element("h2", "Checks", {{"id", "checks"}});
  h.Open("table", {{"class", "checks"}});
  h.Raw(
      "<tr><th>Status</th><th>Check</th><th>Severity</th><th>Failing / checked</th>"
      "<th>Threshold</th><th>What it tests / why not run</th></tr>");
  for (const json& c : report["checks"]) {
    const std::string status = c["status"], severity = c["severity"];
    h.Open("tr", {{"id", "check-" + c["name"].get<std::string>()}, {"class", "check-row"}});
    h.Open("td");
    Badge(h, status, severity);
    h.Close("td");
    h.Open("td");
    h.Text(Str(c["title"]));
    h.Raw("<br>");
    h.Element("code", Str(c["name"]));
    h.Close("td");
    h.Element("td", severity);
    h.Element(
        "td",
        Str(c["failing"]) + " / " + Str(c["checked"]) +
            (c.value("not_applicable", 0) > 0 ? " (" + Str(c["not_applicable"]) + " n/a)" : ""),
        {{"class", "counts"}});
    h.Element("td", Str(c["threshold"]));
    h.Open("td");
    if (status == "not_applicable") {
      h.Text("Not applicable: " + Str(c["reason"]));
    } else {
      h.Text(Str(c["tests"]));
      for (const json& r : c.value("not_applicable_reasons", json::array())) {
        h.Open("div", {{"class", "small"}});
        h.Text("n/a on " + Str(r["episodes"]) + ": " + Str(r["reason"]));
        h.Close("div");
      }
    }
    if (!c.value("dataset_findings", json::array()).empty()) {
      h.Open("ul", {{"class", "findings"}});
      for (const json& f : c["dataset_findings"]) h.Element("li", Str(f));
      h.Close("ul");
    }
    h.Close("td");
    h.Close("tr");
  }
  h.Close("table");
}

void FailingTable(Html& h, const json& report) {
  const int64_t cap = report["thresholds"]["html"].value("max_table_rows", int64_t{500});
  std::map<std::string, std::string> severity;
  for (const json& c : report["checks"]) severity[c["name"]] = c["severity"];
  h.Element("h2", "Failing episodes", {{"id", "failing"}});
  int64_t total = 0;
  for (const json& e : report["episodes"]) total += !e["findings"].empty();
  if (total == 0) {
    h.Element("p", "No episode has a finding.");
    return;
  }
  h.Open("table", {{"class", "failing"}});
  h.Raw(
      "<tr><th>Episode</th><th>Status</th><th>Instruction</th><th>Checks</th>"
      "<th>Findings</th></tr>");
  int64_t shown = 0;
  for (const json* episode : BySeverity(report["episodes"], severity)) {
    const json& e = *episode;
    if (shown++ >= cap) break;
    h.Open("tr", {{"class", "failing-episode"}});
    h.Element("td", Str(e["episode_id"]), {{"class", "id"}});
    h.Element("td", Str(e["status"]));
    h.Element("td", Str(e["instruction"]), {{"class", "instr"}});
    h.Open("td");
    for (const json& c : e["failing_checks"]) {
      const std::string name = c;
      h.Element(
          "span", name,
          {{"class", severity[name] == "warning" ? "badge fail-warning" : "badge fail-error"}});
      h.Text(" ");
    }
    h.Close("td");
    h.Open("td");
    h.Open("ul", {{"class", "findings"}});
    size_t k = 0;
    for (const json& f : e["findings"]) {
      if (k++ == 5) {
        h.Element("li", std::to_string(e["findings"].size() - 5) + " more in report.json");
        break;
      }
      h.Open("li");
      h.Element("code", Str(f["check"]));
      h.Text(": " + Str(f["message"]));
      h.Close("li");
    }
    h.Close("ul");
    h.Close("td");
    h.Close("tr");
  }
  h.Close("table");
  if (total > cap) {
    h.Element("p",
              std::to_string(total - cap) + " more failing episode(s) are listed in report.json.",
              {{"class", "small"}});
  }
}

void PosePlots(Html& h, const EpisodeCard& c) {
  const json& tracks = c.tracks;
  if (!tracks.is_object() || tracks.value("entities", json::array()).empty()) {
    h.Element("div", "pose track: none", {{"class", "small"}});
    return;
  }
  std::vector<double> x;
  for (const json& t : tracks["frames"]) x.push_back(t.get<double>());
  size_t shown = 0;
  for (const json& e : tracks["entities"]) {
    if (shown++ == 2) {
      h.Element("div", std::to_string(tracks["entities"].size() - 2) + " more tracked entities",
                {{"class", "small"}});
      break;
    }
    LinePlotSvg plot;
    plot.title =
        "translation of " + e.value("name", "") + " (m, " + tracks.value("source", "") + ")";
    plot.x_label = "frame";
    plot.width = 320;
    plot.height = 110;
    static constexpr Literal kColours[] = {"#d62728", "#2ca02c", "#1f77b4"};
    static constexpr const char* kAxes[] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
      LineSeries s;
      s.name = kAxes[a];
      s.colour = kColours[a];
      s.x = x;
      for (const json& p : e["xyz"]) s.y.push_back(p[a].is_number() ? p[a].get<double>() : NAN);
      plot.series.push_back(std::move(s));
    }
    LinePlot(h, plot);
    // Fit quality (object_poses), one plot per measure: they have different units.
    struct Quality {
      const char* key;
      const char* title;
      double scale;
      Literal colour;
    };
    static constexpr Quality kQuality[] = {{"inlier_ratio", "inlier ratio", 1.0, "#9467bd"},
                                           {"rmse_m", "RMSE (mm)", 1000.0, "#8c564b"}};
    for (const Quality& k : kQuality) {
      if (!e.value(k.key, json()).is_array()) continue;
      LinePlotSvg q;
      q.title = std::string(k.title) + " of " + e.value("name", "") + " per frame";
      q.x_label = "frame";
      q.width = 320;
      q.height = 80;
      LineSeries s;
      s.name = k.title;
      s.colour = k.colour;
      s.x = x;
      for (const json& v : e[k.key]) s.y.push_back(v.is_number() ? v.get<double>() * k.scale : NAN);
      q.series.push_back(std::move(s));
      LinePlot(h, q);
    }
  }
  if (c.pose_quality.is_object() && c.pose_quality.contains("not_applicable")) {
    h.Element("div", "per-frame quality: n/a (" + Str(c.pose_quality["not_applicable"]) + ")",
              {{"class", "small"}});
  }
}

void Cards(Html& h, const json& report, const std::vector<EpisodeCard>& cards) {
  const json& t = report.value("thumbnails", json::object());
  std::map<std::string, std::string> severity;
  for (const json& c : report["checks"]) severity[c["name"]] = c["severity"];
  h.Element("h2", "Episodes", {{"id", "episodes"}});
  h.Element("p",
            "Thumbnails of " + Str(t.value("failing_shown", json(0))) + " of " +
                Str(t.value("failing", json(0))) + " failing episode(s) and a sample of " +
                Str(t.value("sample_shown", json(0))) +
                " other(s): the primary view at the anchor frame (else the first), the goal mask "
                "tinted green and outlined, the anchor entity's projected position circled in "
                "magenta. Below: pose tracks of the instruction-relevant entities.",
            {{"class", "small"}});
  h.Open("div", {{"class", "cards"}});
  for (const EpisodeCard& c : cards) {
    h.Open("div", {{"class", c.failing ? "card failing" : "card"}});
    if (!c.png_base64.empty()) {
      h.Empty("img",
              {{"src", "data:image/png;base64," + c.png_base64},
               {"width", std::to_string(c.width)},
               {"height", std::to_string(c.height)},
               {"alt", c.episode_id + " " + c.camera + " frame " + std::to_string(c.frame)}});
    }
    h.Element("div", c.episode_id, {{"class", "id"}});
    h.Element("div", c.instruction, {{"class", "instr"}});
    h.Open("div", {{"class", "small"}});
    if (!c.png_base64.empty()) {
      h.Text(c.camera + ", " + c.frame_kind + " " + std::to_string(c.frame));
      if (!c.anchor.empty()) h.Text("; anchor " + c.anchor);
    }
    if (!c.why.empty()) h.Text((c.png_base64.empty() ? "" : "; ") + c.why);
    h.Close("div");
    if (c.failing) {
      h.Open("div");
      for (const std::string& f : c.failing_checks) {
        h.Element(
            "span", f,
            {{"class", severity[f] == "warning" ? "badge fail-warning" : "badge fail-error"}});
        h.Text(" ");
      }
      h.Close("div");
    }
    PosePlots(h, c);
    h.Close("div");
  }
  h.Close("div");
}

void Histograms(Html& h, const json& report) {
  const json& hist = report["histograms"];
  h.Element("h2", "Token channels", {{"id", "token-histograms"}});
  h.Element("p",
            "Valid slots of every checked episode. Bars: equal bins over the range under each "
            "plot; values outside it are counted as under / overflow in the title.",
            {{"class", "small"}});
  h.Open("div", {{"class", "hists"}});
  for (const json& c : hist["token_channels"]) {
    HistogramSvg s;
    const double lo = c["lo"], hi = c["hi"];
    const auto bins = c["counts"].size();
    s.title = Str(c.value("label", c["name"])) + " (u[" + Str(c["channel"]) + "] " +
              Str(c["name"]) + "; under " + Str(c["underflow"]) + ", over " + Str(c["overflow"]) +
              ")";
    for (size_t b = 0; b < bins; ++b) {
      const double b0 = lo + (hi - lo) * b / bins, b1 = lo + (hi - lo) * (b + 1) / bins;
      s.counts.push_back(c["counts"][b]);
      s.labels.push_back("[" + Fmt(b0) + ", " + Fmt(b1) + "): " + Str(c["counts"][b]));
    }
    s.left = Fmt(lo);
    s.right = Fmt(hi);
    Histogram(h, s);
  }
  h.Close("div");
  h.Element("h2", "Goal-mask areas", {{"id", "mask-histograms"}});
  h.Element("p",
            "Fraction of each view covered by the goal mask, per frame: the first bar counts "
            "empty frames, the others are log10-spaced from 1e-4 to 1.",
            {{"class", "small"}});
  h.Open("div", {{"class", "hists"}});
  const json& edges = hist["mask_area"]["lower_edges"];
  for (const auto& [view, counts] : hist["mask_area"]["views"].items()) {
    HistogramSvg s;
    s.title = "goal-mask area, " + view;
    s.width = 320;
    for (size_t b = 0; b < counts.size(); ++b) {
      s.counts.push_back(counts[b]);
      if (b == 0) {
        s.labels.push_back("empty: " + Str(counts[b]));
      } else {
        const double lo = edges[b - 1];
        const double hi = b < edges.size() ? edges[b].get<double>() : 1.0;
        s.labels.push_back("[" + Fmt(lo, 3) + ", " + Fmt(hi, 3) + "): " + Str(counts[b]));
      }
    }
    s.left = "empty";
    s.right = "1";
    Histogram(h, s);
  }
  h.Close("div");
}

void Integrity(Html& h, const json& report) {
  const json& a = report["integrity"]["artifacts"];
  const json& c = report["integrity"]["cache"];
  h.Element("h2", "Cache and artifact integrity", {{"id", "integrity"}});
  h.Open("table", {{"class", "integrity"}});
  auto row = [&](const std::string& k, const std::string& v) {
    h.Open("tr");
    h.Element("th", k);
    h.Element("td", v);
    h.Close("tr");
  };
  row("Files re-verified",
      Str(a["files"]) + " (" + Str(a["bytes"]) + " bytes)" +
          (a.value("digests_verified", true)
               ? ""
               : "; only cache files re-hashed (report.verify_digests false)"));
  row("cache/index.json",
      c.contains("entries")
          ? Str(c["entries"]) + " entries, " + Str(c["entries_matched"]) +
                " matched to committed cache files; " + Str(c["frames"]) + " frames, " +
                Str(c["bytes"]) + " bytes; digest " +
                (c.value("digest_matches_record", false) ? "matches its record"
                                                         : "DIFFERS from its record")
          : std::string("unreadable or missing"));
  if (c.contains("teacher_id"))
    row("Teacher, views", Str(c["teacher_id"]) + ", " + Str(c["views"]));
  for (const json& check : report["checks"]) {
    const std::string name = check["name"];
    if (name != "cache_integrity" && name != "artifact_integrity") continue;
    row(name, BadgeText(check["status"]) + ": " + Str(check["failing"]) + " of " +
                  Str(check["checked"]) + " episode(s) failing");
  }
  h.Close("table");
  std::vector<std::pair<std::string, std::string>> problems;
  for (const json& e : report["episodes"]) {
    for (const json& f : e["findings"]) {
      if (f["check"] == "cache_integrity" || f["check"] == "artifact_integrity")
        problems.push_back({Str(e["episode_id"]), Str(f["message"])});
    }
  }
  if (!problems.empty()) {
    h.Open("ul", {{"class", "findings"}, {"id", "integrity-findings"}});
    for (size_t i = 0; i < problems.size() && i < 200; ++i) {
      h.Open("li");
      h.Element("b", problems[i].first);
      h.Text(": " + problems[i].second);
      h.Close("li");
    }
    h.Close("ul");
  }
}

void Drift(Html& h, const json& report) {
  const json& d = report["drift"];
  h.Element("h2", "Drift since the previous report", {{"id", "drift"}});
  if (!d["previous"].value("found", false)) {
    h.Element("p", Str(d["previous"].value("reason", json("no previous report"))));
    return;
  }
  if (d["previous"].value("modified_since_written", false)) {
    h.Element("p", "Note: the previous report.json was modified after it was written.",
              {{"class", "small"}});
  }
  auto list = [&](const std::string& title, const json& items) {
    h.Open("p");
    h.Element("b", title + ": " + std::to_string(items.size()));
    size_t k = 0;
    for (const json& i : items) {
      if (k++ == 50) {
        h.Text(" …");
        break;
      }
      h.Text(k == 1 ? " " : ", ");
      if (i.is_object()) {
        std::string checks;
        for (const json& c : i["checks"]) checks += (checks.empty() ? "" : ", ") + Str(c);
        h.Text(Str(i["episode_id"]) + " (" + checks + ")");
      } else {
        h.Text(Str(i));
      }
    }
    h.Close("p");
  };
  list("Episodes added", d["episodes_added"]);
  list("Episodes removed", d["episodes_removed"]);
  list("Newly failing", d["newly_failing"]);
  list("No longer failing", d["no_longer_failing"]);
  h.Open("table", {{"class", "drift"}});
  h.Raw("<tr><th>Metric</th><th>Previous</th><th>Current</th><th>Change</th></tr>");
  size_t changed = 0;
  for (const json& m : d["metrics"]) {
    const bool same = m["delta"].is_number() && m["delta"].get<double>() == 0;
    if (same) continue;
    ++changed;
    h.Open("tr");
    h.Element("td", Str(m["name"]));
    h.Element("td", Str(m["previous"]));
    h.Element("td", Str(m["current"]));
    h.Element("td", m["delta"].is_number() ? Fmt(m["delta"].get<double>(), 4) : "n/a");
    h.Close("tr");
  }
  h.Close("table");
  if (changed == 0) h.Element("p", "No metric changed.", {{"class", "small"}});
}

void Instructions(Html& h, const json& report) {
  std::map<std::string, int64_t> counts;
  for (const json& e : report["episodes"]) ++counts[Str(e["instruction"])];
  h.Element("h2", "Instructions", {{"id", "instructions"}});
  h.Open("table", {{"class", "instructions"}});
  h.Raw("<tr><th>Instruction</th><th>Episodes</th></tr>");
  size_t k = 0;
  for (const auto& [text, n] : counts) {
    if (k++ == 200) break;
    h.Open("tr");
    h.Element("td", text.empty() ? "(none)" : text, {{"class", "instr"}});
    h.Element("td", std::to_string(n));
    h.Close("tr");
  }
  h.Close("table");
  if (counts.size() > 200)
    h.Element("p", std::to_string(counts.size() - 200) + " more distinct instructions.",
              {{"class", "small"}});
}

}  // namespace

std::string RenderReportHtml(const json& report, const std::vector<EpisodeCard>& cards) {
  Html h;
  const json& s = report["summary"];
  h.Raw("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
  h.Raw("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">");
  h.Element("title", "giftprep report: " + Str(s["episodes"]) + " episodes, " +
                         (s.value("passed", false) ? "PASS" : "FAIL"));
  h.Raw("<style>").Raw(kStyle).Raw("</style></head><body>");
  Header(h, report);
  ChecksTable(h, report);
  FailingTable(h, report);
  Cards(h, report, cards);
  Histograms(h, report);
  Integrity(h, report);
  Drift(h, report);
  Instructions(h, report);
  h.Element("h2", "Thresholds", {{"id", "thresholds"}});
  h.Element("pre", report["thresholds"].dump(2));
  h.Element("p",
            "giftprep report " + Str(report["code_version"]) +
                "; the full record is report.json (schemas/report).",
            {{"class", "small"}});
  h.Raw("</body></html>\n");
  return h.str();
}

}  // namespace giftprep::report

#include "stages/report/checks.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "pipeline/format.h"

namespace giftprep::report {
namespace {

using nlohmann::json;

std::string Pct(double fraction) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.1f%%", 100.0 * fraction);
  return buf;
}

// Four significant digits: what a reader of the report compares.
std::string Num(double v) { return FormatNumber(v, 4); }

// A measurement that records why it could not be taken.
bool IsNotApplicable(const json& j) { return j.is_object() && j.contains("not_applicable"); }
std::string Reason(const json& j) { return j.value("not_applicable", std::string("not measured")); }

// A number that measure.cc may store as "inf" / "nan" (JSON has no such values).
double Number(const json& j) {
  if (j.is_number()) return j.get<double>();
  if (j == "inf") return std::numeric_limits<double>::infinity();
  return std::numeric_limits<double>::quiet_NaN();
}

void GoalMasks(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& gm = m.value("goal_masks", json());
  if (gm.is_null() || IsNotApplicable(gm)) {
    r.NotApplicable("goal_mask_empty", gm.is_null() ? "not measured" : Reason(gm));
    return;
  }
  bool any = false;
  const json views = gm.value("views", json::object());  // named: items() refers to it
  for (const auto& [view, v] : views.items()) {
    if (!o.mask_views.empty() &&
        std::find(o.mask_views.begin(), o.mask_views.end(), view) == o.mask_views.end()) {
      continue;
    }
    any = true;
    const double frames = v.value("frames", 0.0), empty = v.value("empty_frames", 0.0);
    if (frames <= 0) continue;
    if (empty / frames > o.max_empty_fraction) {
      r.Add("goal_mask_empty", "view " + view + ": the goal mask is empty on " + Num(empty) +
                                   " of " + Num(frames) + " frames (" + Pct(empty / frames) +
                                   " > " + Pct(o.max_empty_fraction) + "; first at frame " +
                                   v.value("first_empty_frame", json()).dump() + ", longest run " +
                                   v.value("longest_empty_run", json()).dump() +
                                   "): the instruction-relevant entities are not visible there");
    }
  }
  if (any) {
    r.Ran("goal_mask_empty");
  } else {
    r.NotApplicable("goal_mask_empty", "none of report.goal_masks.views is a view of the episode");
  }
}

void Anchor(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& an = m.value("anchor", json());
  if (an.is_null() || IsNotApplicable(an)) {
    const std::string why = an.is_null() ? "not measured" : Reason(an);
    r.NotApplicable("anchor_missing", why);
    r.NotApplicable("anchor_late", why);
    return;
  }
  const std::string entity = an.value("entity", "");
  const std::string from = an.value("from", "");
  const int64_t frame = an.value("frame", int64_t{-1});
  const int64_t T = an.value("frames", int64_t{0});
  r.Ran("anchor_missing");
  if (from.starts_with("none")) {
    r.Add("anchor_missing",
          "no anchor was found (no instruction-relevant entity was touched or "
          "grasped); the tokens fall back to '" +
              entity + "' (" + from + ")");
  }
  if (frame < 0 || T <= 0) {
    r.NotApplicable("anchor_late", from.starts_with("override")
                                       ? "the anchor is set by affordance.anchor_overrides (" +
                                             from + "), without a frame"
                                       : "the anchor has no frame (from: " + from + ")");
    return;
  }
  r.Ran("anchor_late");
  const double fraction = static_cast<double>(frame) / static_cast<double>(T);
  if (fraction > o.max_anchor_frame_fraction) {
    r.Add("anchor_late", "anchor '" + entity + "' (" + from + ") at frame " +
                             std::to_string(frame) + " of " + std::to_string(T) + " (" +
                             Pct(fraction) + " > " + Pct(o.max_anchor_frame_fraction) +
                             "): most frames precede the interaction");
  }
}

void Rot6d(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& x = m.value("rot6d", json());
  if (x.is_null() || IsNotApplicable(x)) {
    r.NotApplicable("rot6d_decode", x.is_null() ? "not measured" : Reason(x));
    return;
  }
  if (x.value("rotations_checked", 0) == 0 && x.value("non_finite_tokens", 0) == 0) {
    r.NotApplicable("rot6d_decode", "no valid slot");
    return;
  }
  r.Ran("rot6d_decode");
  const double err = Number(x.value("max_error", json()));
  if (!(err <= o.max_decode_error)) {
    const int64_t bad = x.value("non_finite_tokens", int64_t{0});
    r.Add("rot6d_decode",
          bad > 0
              ? std::to_string(bad) + " valid token(s) hold NaN or Inf, first at frame " +
                    x.value("frame", json()).dump() + " slot " + x.value("slot", json()).dump()
              : "6-D rotation " + x.value("block", "") + " at frame " +
                    x.value("frame", json()).dump() + " slot " + x.value("slot", json()).dump() +
                    " decodes with error " + Num(err) + " > " + Num(o.max_decode_error) + " (" +
                    x.value("layout", "") + " layout: not an orthonormal pair)");
  }
}

void Grasp(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& g = m.value("grasp", json());
  if (g.is_null() || IsNotApplicable(g)) {
    r.NotApplicable("grasp_distance", g.is_null() ? "not measured" : Reason(g));
    return;
  }
  r.Ran("grasp_distance");
  const double d = Number(g.value("distance_m", json()));
  if (!(d >= o.min_grasp_distance && d <= o.max_grasp_distance)) {
    r.Add("grasp_distance",
          "end effector " + g.value("end_effector", json()).dump() + " is " + Num(d) +
              " m from the anchor's origin at the anchor frame " + g.value("frame", json()).dump() +
              ", outside [" + Num(o.min_grasp_distance) + ", " + Num(o.max_grasp_distance) +
              "] m (wrong anchor, wrong frame, or a pose body far from the grasped part)");
  }
}

void Closure(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& c = m.value("closure", json());
  if (c.is_null() || IsNotApplicable(c)) {
    r.NotApplicable("closure_consistency", c.is_null() ? "not measured" : Reason(c));
    return;
  }
  bool any = false;
  for (const json& s : c.value("slots", json::array())) {
    if (IsNotApplicable(s) || s.value("frames", 0) == 0) continue;
    any = true;
    const double frames = s.value("frames", 0.0), bad = s.value("mismatches", 0.0);
    if (bad / frames > o.max_closure_mismatch_fraction) {
      r.Add("closure_consistency", "slot " + s.value("slot", json()).dump() + " (" +
                                       s.value("end_effector", "") + "): f disagrees with " +
                                       s.value("state_from", "") + " on " + Num(bad) + " of " +
                                       Num(frames) + " frames (" + Pct(bad / frames) + " > " +
                                       Pct(o.max_closure_mismatch_fraction) + "; first at frame " +
                                       s.value("first_mismatch_frame", json()).dump() + ")");
    }
  }
  if (any) {
    r.Ran("closure_consistency");
  } else {
    r.NotApplicable("closure_consistency", "no end-effector slot with a gripper state");
  }
}

void Poses(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& p = m.value("poses", json());
  if (p.is_null() || IsNotApplicable(p)) {
    r.NotApplicable("pose_jumps", p.is_null() ? "not measured" : Reason(p));
  } else {
    r.Ran("pose_jumps");
    for (const json& e : p.value("entities", json::array())) {
      const double t = e.value("max_translation_step_m", 0.0);
      const double a = e.value("max_rotation_step_rad", 0.0);
      std::string what;
      if (t > o.max_translation_step) {
        what = "moves " + Num(t) + " m in one step at frame " +
               e.value("translation_frame", json()).dump() + " (> " + Num(o.max_translation_step) +
               " m)";
      }
      if (a > o.max_rotation_step) {
        what += (what.empty() ? "" : " and ") + std::string("turns ") + Num(a) +
                " rad in one step at frame " + e.value("rotation_frame", json()).dump() + " (> " +
                Num(o.max_rotation_step) + " rad)";
      }
      if (!what.empty()) {
        r.Add("pose_jumps",
              "entity " + e.value("name", "") + " " + what + "; poses: " + p.value("source", ""));
      }
    }
  }
  const json& q = m.value("pose_quality", json());
  if (q.is_null() || IsNotApplicable(q)) {
    r.NotApplicable("pose_quality", q.is_null() ? "not measured" : Reason(q));
    return;
  }
  r.Ran("pose_quality");
  for (const json& e : q.value("entities", json::array())) {
    const json& lo = e.value("min_inlier_ratio", json());
    const json& hi = e.value("max_rmse_m", json());
    if (lo.is_number() && lo.get<double>() < o.min_inlier_ratio) {
      r.Add("pose_quality", "entity " + e.value("name", "") + ": inlier ratio " +
                                Num(lo.get<double>()) + " at frame " +
                                e.value("min_inlier_frame", json()).dump() + " < " +
                                Num(o.min_inlier_ratio));
    }
    const json& unconfident = e.value("unconfident_fraction", json());
    if (e.value("relevant", false) && unconfident.is_number() &&
        unconfident.get<double>() > o.max_unconfident_fraction) {
      r.Add("pose_quality", "entity " + e.value("name", "") + ": no confident pose in " +
                                e.value("unconfident_frames", json()).dump() + " frames, " +
                                Num(unconfident.get<double>()) + " of the episode > " +
                                Num(o.max_unconfident_fraction) + " (" +
                                e.value("unconfident_reasons", json::object()).dump() + ")");
    }
    if (hi.is_number() && hi.get<double>() > o.max_rmse) {
      r.Add("pose_quality", "entity " + e.value("name", "") + ": fit RMSE " +
                                Num(hi.get<double>()) + " m at frame " +
                                e.value("max_rmse_frame", json()).dump() + " > " + Num(o.max_rmse) +
                                " m");
    }
  }
}

void Features(const ReportOptions& o, const json& m, EpisodeResult& r) {
  const json& f = m.value("features", json());
  if (f.is_null() || IsNotApplicable(f)) {
    const std::string why = f.is_null() ? "not measured" : Reason(f);
    r.NotApplicable("features_finite", why);
    r.NotApplicable("features_fp16_saturation", why);
    return;
  }
  r.Ran("features_finite");
  r.Ran("features_fp16_saturation");
  const int64_t nan = f.value("nan", int64_t{0}), inf = f.value("inf", int64_t{0});
  if (nan + inf > 0) {
    const json& at = f.value("first_non_finite", json());
    r.Add("features_finite", std::to_string(nan) + " NaN and " + std::to_string(inf) +
                                 " Inf feature value(s); first: " + at.dump());
  }
  const double values = f.value("values", 0.0);
  const double saturated = f.value("saturated", 0.0);
  if (values > 0 && saturated / values > o.max_saturated_fraction) {
    r.Add("features_fp16_saturation",
          Num(saturated) + " of " + Num(values) + " fp16 values are at or above " +
              Num(f.value("saturation_level", 0.0)) + " x 65504 (" + Pct(saturated / values) +
              " > " + Pct(o.max_saturated_fraction) + "; max |v| " + Num(f.value("max_abs", 0.0)) +
              "): the teacher's scale nearly overflows fp16");
  }
  const json& overflow = f.value("fp16_overflow", json());
  if (overflow.is_object()) {
    r.Add("features_fp16_saturation", "stored as BF16: a value overflowed fp16 (" +
                                          overflow.dump() +
                                          "); bf16 keeps the range but only 8 bits of mantissa");
  }
}

// The leading integer of a version string ("2.3.7" -> 2), or -1.
int MajorVersion(const std::string& version) {
  int major = -1;
  if (std::sscanf(version.c_str(), "%d", &major) != 1) return -1;
  return major;
}

void SimulatorVersion(const json& m, EpisodeResult& r) {
  const json sim = m.value("simulator", json());
  if (!sim.is_object()) {
    r.NotApplicable("simulator_version", "not a replayed simulation episode");
    return;
  }
  const json recorded = sim.value("mujoco_recorded", json());
  const json replayed = sim.value("mujoco_replayed", json());
  if (!recorded.is_string() || !replayed.is_string()) {
    r.NotApplicable("simulator_version", "the source does not say which MuJoCo recorded it");
    return;
  }
  r.Ran("simulator_version");
  const int a = MajorVersion(recorded.get<std::string>());
  const int b = MajorVersion(replayed.get<std::string>());
  if (a != b) {
    r.Add("simulator_version", "recorded with MuJoCo " + recorded.get<std::string>() + " (" +
                                   sim.value("mujoco_recorded_from", "") +
                                   "), replayed with MuJoCo " + replayed.get<std::string>());
  }
}

}  // namespace

const char* SeverityName(Severity s) { return s == Severity::kError ? "error" : "warning"; }

const std::vector<CheckDef>& Checks() {
  static const std::vector<CheckDef> kChecks = {
      {"frames_checked", "Frames were checked", Severity::kError,
       "at least one frame of one episode was measured: a report on no data is no pass (a "
       "source that lists no episode, or files of another kind than the source says)"},
      {"build_failures", "Episodes that failed to build", Severity::kError,
       "an upstream stage failed for the episode: it has no training data"},
      {"schema_conformance", "Schema conformance", Severity::kError,
       "required keys, tensors, dtypes and shapes of every artifact (schemas/*)"},
      {"frame_counts", "Frame counts consistent", Severity::kError,
       "every artifact and the cache file have the episode's frame count and frame_index"},
      {"artifact_integrity", "Artifact headers and digests", Severity::kError,
       "every committed file still has the content digest recorded when it was built, and "
       "every safetensors header is valid"},
      {"cache_integrity", "Cache files and index", Severity::kError,
       "every cache file re-hashed against index.json and its build record; index entries, "
       "sizes, frames and totals"},
      {"goal_mask_empty", "Goal mask empty on a view", Severity::kError,
       "a view whose goal mask is empty on too many frames"},
      {"anchor_missing", "Anchor missing", Severity::kError,
       "no instruction-relevant entity was touched or grasped"},
      {"anchor_late", "Anchor late", Severity::kWarning,
       "the first interaction comes late in the episode"},
      {"rot6d_decode", "6-D rotation decode error", Severity::kError,
       "a stored 6-D rotation is not an orthonormal pair (Gram-Schmidt re-encode error)"},
      {"grasp_distance", "End effector in object at grasp", Severity::kWarning,
       "implausible |p(e(k)|k)| of the anchor slot at the anchor frame"},
      {"closure_consistency", "Closure vs gripper state", Severity::kWarning,
       "token f disagrees with the recorded gripper command (or finger closure)"},
      {"pose_jumps", "Pose jumps", Severity::kWarning,
       "an entity's pose jumps further in one step than it can move"},
      {"pose_quality", "Pose estimate quality (ICP)", Severity::kWarning,
       "object_poses fit quality (inlier ratio, RMSE) below threshold"},
      {"features_finite", "Features NaN / Inf", Severity::kError,
       "a teacher feature is NaN or Inf (the teacher_features stage rejects such episodes)"},
      {"features_fp16_saturation", "Features fp16 saturation", Severity::kWarning,
       "feature values at the edge of fp16's range, or stored as BF16 after an overflow"},
      {"simulator_version", "Replayed by another MuJoCo major version", Severity::kWarning,
       "the MuJoCo that replayed a simulation episode has another major version than the one "
       "that recorded it: contacts and rendering may differ from the recording"},
  };
  return kChecks;
}

const CheckDef* FindCheck(const std::string& name) {
  for (const CheckDef& c : Checks()) {
    if (name == c.name) return &c;
  }
  return nullptr;
}

std::set<std::string> EpisodeResult::FailingChecks() const {
  std::set<std::string> out;
  for (const Finding& f : findings) out.insert(f.check);
  return out;
}

void EvaluateMeasurements(const ReportOptions& o, EpisodeResult& r) {
  const json& m = r.measurements;
  // Problems found while measuring: the file and the key are already named.
  for (const char* check :
       {"schema_conformance", "frame_counts", "artifact_integrity", "cache_integrity"}) {
    r.Ran(check);
    for (const json& msg : m.value("problems", json::object()).value(check, json::array())) {
      r.Add(check, msg.get<std::string>());
    }
  }
  GoalMasks(o, m, r);
  Anchor(o, m, r);
  Rot6d(o, m, r);
  Grasp(o, m, r);
  Closure(o, m, r);
  Poses(o, m, r);
  Features(o, m, r);
  SimulatorVersion(m, r);
}

void EvaluateFailure(EpisodeResult& r) {
  r.Ran("build_failures");
  const std::string& e = r.error;
  const bool non_finite =
      e.starts_with("teacher_features") &&
      (e.find("NaN") != std::string::npos || e.find("Inf") != std::string::npos ||
       e.find("non-finite") != std::string::npos);
  if (non_finite) {
    r.Add("features_finite", "teacher_features rejected the episode: " + e);
  } else {
    r.Add("build_failures", e);
  }
}

}  // namespace giftprep::report

#include "stages/affordance/affordance_stage.h"

#include <fnmatch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/affordance_options.h"
#include "stages/affordance/tokens.h"

namespace giftprep::affordance {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Channels whose dataset statistics are kept: p(k|a) and p(e(k)|k).
constexpr int kStatChannels[] = {1, 2, 3, 10, 11, 12};

struct Slot {
  int role = kPadding;
  int entity = -1;  // scene entity index (object slots)
  int ee = -1;      // end effector index: e(k) of an object slot, or the slot's own
  std::string name;
};

class AffordanceStage : public Stage {
 public:
  AffordanceStage() {
    info_.name = "affordance";
    info_.code_version = kAffordanceCodeVersion;
    info_.schema_version = "affordance/1";
    info_.config_keys = {"affordance"};
    info_.upstream = {"replay", "ingest", "object_poses"};
    info_.options_schema = AffordanceOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseAffordanceOptions(LookupDotted(config, "affordance")).status();
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  StageInfo info_;
};

// Binary closure with hysteresis: closes above `close_above`, opens below `open_below`, else
// keeps the previous state (open before the first frame).
std::vector<uint8_t> Hysteresis(const std::vector<float>& signal, double close_above,
                                double open_below) {
  std::vector<uint8_t> out(signal.size());
  uint8_t state = 0;
  for (size_t i = 0; i < signal.size(); ++i) {
    if (signal[i] > close_above) state = 1;
    if (signal[i] < open_below) state = 0;
    out[i] = state;
  }
  return out;
}

Status AffordanceStage::RunEpisode(EpisodeContext& ctx) {
  const UpstreamOutputs& replay = RootArtifact(ctx.upstream);
  const fs::path doc_path = replay.Find("episode.json");
  if (doc_path.empty()) return Status::Ok();  // no episode artifact
  GP_ASSIGN_OR_RETURN(const AffordanceOptions opt,
                      ParseAffordanceOptions(ctx.Option("affordance")));
  const auto K = static_cast<size_t>(opt.slots);
  const Rot6dLayout layout = opt.rotation_layout;
  const double grasp_distance = opt.grasp_distance_m;
  const AffordanceOptions::Closure& hyst = opt.closure;

  GP_ASSIGN_OR_RETURN(std::string text, ReadFile(doc_path));
  const json doc = json::parse(text, nullptr, false);
  if (doc.is_discarded()) return InvalidInput(doc_path.string() + ": not JSON");
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames,
                      SafetensorsFile::Open(replay.Find("frames.safetensors")));
  const std::string fpath = frames.path().string();
  const size_t A = doc.at("end_effectors").size();
  const size_t E = doc.at("entities").size() - A;
  const auto T = static_cast<size_t>(doc.at("filters").at("kept_frames").get<int64_t>());
  const auto Ti = static_cast<int64_t>(T);
  // A recording knows no object poses: they come from the object_poses stage's estimate.
  std::optional<SafetensorsFile> estimated;
  if (doc.value("poses_from", "") == "object_poses") {
    auto up = ctx.upstream.find("object_poses");
    const fs::path poses =
        up == ctx.upstream.end() ? fs::path() : up->second.Find("poses.safetensors");
    if (poses.empty()) {
      return NotFound("affordance: episode " + ctx.episode.id +
                      " takes its object poses from object_poses, which wrote none");
    }
    GP_ASSIGN_OR_RETURN(SafetensorsFile opened, SafetensorsFile::Open(poses));
    estimated.emplace(std::move(opened));
  }
  GP_ASSIGN_OR_RETURN(auto wfe,
                      (estimated ? *estimated : frames)
                          .Read<double>("world_from_entity", {Ti, static_cast<int64_t>(E), 7}));
  GP_ASSIGN_OR_RETURN(auto wee,
                      frames.Read<double>("world_from_ee", {Ti, static_cast<int64_t>(A), 7}));
  // Estimated poses come with each end effector's distance to the object's surface: grasp
  // proximity uses it (a drawer handle is far from its cabinet's origin), else the origins.
  std::vector<float> surface_distance;
  if (estimated && estimated->Has("ee_surface_distance_m")) {
    GP_ASSIGN_OR_RETURN(surface_distance, estimated->Read<float>("ee_surface_distance_m",
                                                                 {Ti, static_cast<int64_t>(E),
                                                                  static_cast<int64_t>(A)}));
  }
  GP_ASSIGN_OR_RETURN(auto travel, frames.Read<float>("closure", {Ti, static_cast<int64_t>(A)}));
  GP_ASSIGN_OR_RETURN(auto command,
                      frames.Read<float>("gripper_command", {Ti, static_cast<int64_t>(A)}));
  std::vector<float> fingertips(T * A, std::nanf(""));
  if (frames.Has("fingertip_distance")) {
    GP_ASSIGN_OR_RETURN(fingertips,
                        frames.Read<float>("fingertip_distance", {Ti, static_cast<int64_t>(A)}));
  }
  for (double v : wee) {
    if (!std::isfinite(v)) return InvalidInput(fpath + ": world_from_ee has a non-finite value");
  }

  // ---- binary closure per end effector. A dexterous hand: the thumb-index fingertip distance
  // (closed below hand_closed_below, open above hand_open_above). A parallel gripper: the
  // recorded command where there is one (finger travel cannot tell a half-open Panda from one
  // closed on a cube), else the finger travel.
  std::vector<std::vector<uint8_t>> closed(A);
  std::vector<std::string> closure_from(A);
  for (size_t a = 0; a < A; ++a) {
    std::vector<float> cmd(T);
    std::vector<float> trav(T);
    std::vector<float> neg_tip(T);
    bool has_command = T > 0;
    bool has_tips = T > 0;
    for (size_t t = 0; t < T; ++t) {
      cmd[t] = command[t * A + a];
      trav[t] = travel[t * A + a];
      neg_tip[t] = -fingertips[t * A + a];
      has_command = has_command && std::isfinite(cmd[t]);
      has_tips = has_tips && std::isfinite(neg_tip[t]);
    }
    if (has_tips) {
      closed[a] = Hysteresis(neg_tip, -hyst.hand_closed_below_m, -hyst.hand_open_above_m);
      closure_from[a] = "fingertip_distance";
    } else if (has_command) {
      closed[a] = Hysteresis(cmd, hyst.command_close_above, hyst.command_open_below);
      closure_from[a] = "gripper_command";
    } else {
      closed[a] = Hysteresis(trav, hyst.travel_close_above, hyst.travel_open_below);
      closure_from[a] = "finger_travel";
    }
  }

  // ---- entities
  const json& ents = doc.at("entities");
  std::vector<int> relevant;
  for (size_t e = 0; e < E; ++e) {
    if (ents[e].value("relevant", false)) relevant.push_back(static_cast<int>(e));
  }
  auto entity_index = [&](const std::string& name) {
    for (size_t e = 0; e < E; ++e) {
      if (ents[e].at("name") == name) return static_cast<int>(e);
    }
    return -1;
  };
  auto ee_index = [&](const std::string& name) {
    for (size_t a = 0; a < A; ++a) {
      if (doc["end_effectors"][a].at("name") == name) return static_cast<int>(a);
    }
    return -1;
  };

  // ---- anchor
  int anchor = -1;
  int anchor_frame = -1;
  std::string anchor_from;
  for (const auto& [pattern, name] : opt.anchor_overrides) {
    if (::fnmatch(pattern.c_str(), ctx.episode.id.c_str(), 0) != 0) continue;
    anchor = entity_index(name);
    if (anchor < 0) {
      return InvalidInput("affordance.anchor_overrides." + pattern + ": '" + name +
                          "' is not an entity of " + ctx.episode.id);
    }
    anchor_from = "override " + pattern;
    break;
  }
  // The first frame a gripper closes within grasp_distance of one of `candidates` (its surface
  // where object_poses measured it, else its origin): {entity, frame}, or {-1, -1}.
  const auto first_grasp = [&](const std::vector<int>& candidates) {
    for (size_t t = 0; t < T; ++t) {
      double best = grasp_distance;
      int found = -1;
      for (size_t a = 0; a < A; ++a) {
        if (!closed[a][t] || (t > 0 && closed[a][t - 1])) continue;
        const Eigen::Vector3d p(&wee[(t * A + a) * 7]);
        for (int e : candidates) {
          const double origin = (Eigen::Vector3d(&wfe[(t * E + e) * 7]) - p).norm();
          const float surface = surface_distance.empty()
                                    ? std::nanf("")
                                    : surface_distance[(t * E + static_cast<size_t>(e)) * A + a];
          // The nearer of the two: a gripper inside a thick object is near its origin.
          const double dist =
              std::isfinite(surface) && !(origin < surface) ? static_cast<double>(surface) : origin;
          if (dist <= best) best = dist, found = e;
        }
      }
      if (found >= 0) return std::make_pair(found, static_cast<int>(t));
    }
    return std::make_pair(-1, -1);
  };
  if (anchor < 0) {
    // A recording may name its anchor (role hint "anchor", schemas/rgbd_episode); its frame is
    // its first grasp, if any.
    for (size_t e = 0; e < E && anchor < 0; ++e) {
      for (const json& hint : ents[e].value("role_hints", json::array())) {
        if (hint == "anchor") anchor = static_cast<int>(e);
      }
    }
    if (anchor >= 0) {
      anchor_from = "role_hint";
      anchor_frame = first_grasp({anchor}).second;
    }
  }
  if (anchor < 0 && doc.contains("first_contact") && doc["first_contact"].is_object()) {
    anchor = entity_index(doc["first_contact"].at("entity").get<std::string>());
    anchor_frame = doc["first_contact"].at("frame").get<int>();
    anchor_from = "first_contact";
  }
  if (anchor < 0) {
    // No contacts recorded: the nearest relevant entity at the first grasp.
    std::tie(anchor, anchor_frame) = first_grasp(relevant);
    if (anchor >= 0) anchor_from = "grasp_proximity";
  }
  if (anchor < 0 && !relevant.empty()) {
    anchor = relevant.front();
    anchor_from = "none: first relevant entity";
  }
  if (anchor < 0) return InvalidInput(doc_path.string() + ": no instruction-relevant entity");
  // The tokens use the anchor's and the relevant entities' poses: those must be known in every
  // frame (an estimated pose of an object never seen is NaN; one that is not used may stay so).
  std::vector<int> used = relevant;
  used.push_back(anchor);
  for (int e : used) {
    for (size_t t = 0; t < T; ++t) {
      for (int k = 0; k < 7; ++k) {
        if (!std::isfinite(wfe[(t * E + static_cast<size_t>(e)) * 7 + static_cast<size_t>(k)])) {
          return InvalidInput((estimated ? estimated->path().string() : fpath) +
                              ": world_from_entity of '" + ents[e].value("name", "?") +
                              "' is not finite at frame " + std::to_string(t));
        }
      }
    }
  }

  // ---- slots: anchor, other relevant entities in instruction order, end effectors (left, right)
  std::vector<size_t> ee_order(A);
  for (size_t a = 0; a < A; ++a) ee_order[a] = a;
  auto ee_role = [&](size_t a) {
    return doc["end_effectors"][a].value("arm", "right") == "left" ? kLeftEndEffector
                                                                   : kRightEndEffector;
  };
  std::stable_sort(ee_order.begin(), ee_order.end(),
                   [&](size_t x, size_t y) { return ee_role(x) < ee_role(y); });
  // e(k): the designated arm's end effector, else the one that touched it first, else the only
  // one, else the nearest at the first frame.
  auto associated_ee = [&](int e) {
    // No designated arm: absent, null (recordings) or empty.
    const std::string arm = ents[e].contains("arm") && ents[e]["arm"].is_string()
                                ? ents[e]["arm"].get<std::string>()
                                : "";
    for (size_t a = 0; a < A && !arm.empty(); ++a) {
      if (doc["end_effectors"][a].value("arm", "") == arm) return static_cast<int>(a);
    }
    if (ents[e].contains("first_contact") && ents[e]["first_contact"].is_object()) {
      const int a = ee_index(ents[e]["first_contact"].at("end_effector").get<std::string>());
      if (a >= 0) return a;
    }
    if (A == 1 || T == 0) return 0;
    int best = 0;
    double best_d = 1e300;
    for (size_t a = 0; a < A; ++a) {
      const double dist =
          (Eigen::Vector3d(&wfe[static_cast<size_t>(e) * 7]) - Eigen::Vector3d(&wee[a * 7])).norm();
      if (dist < best_d) best_d = dist, best = static_cast<int>(a);
    }
    return best;
  };
  if (A == 0) return InvalidInput(doc_path.string() + ": the episode has no end effector");
  std::vector<Slot> slots;
  const size_t object_capacity = K > A ? K - A : 1;
  slots.push_back({kAnchor, anchor, associated_ee(anchor), ents[anchor].at("name")});
  for (int e : relevant) {
    if (e == anchor || slots.size() >= object_capacity) continue;
    slots.push_back({kObject, e, associated_ee(e), ents[e].at("name")});
  }
  for (size_t a : ee_order) {
    if (slots.size() >= K) break;
    slots.push_back({ee_role(a), -1, static_cast<int>(a), doc["end_effectors"][a].at("name")});
  }

  // ---- tokens
  std::vector<float> tokens(T * K * 20, 0.0f);
  std::vector<uint8_t> valid(T * K, 0);
  std::vector<uint8_t> closure_binary(T * A);
  double sums[6] = {};
  double sumsq[6] = {};
  size_t count = 0;
  for (size_t t = 0; t < T; ++t) {
    const Eigen::Isometry3d world_from_anchor = PoseFromWxyz(&wfe[(t * E + anchor) * 7]);
    for (size_t a = 0; a < A; ++a) closure_binary[t * A + a] = closed[a][t];
    for (size_t k = 0; k < slots.size(); ++k) {
      const Slot& s = slots[k];
      const Eigen::Isometry3d world_from_ee = PoseFromWxyz(&wee[(t * A + s.ee) * 7]);
      const Token tok =
          s.entity >= 0
              ? ObjectToken(s.role, world_from_anchor, PoseFromWxyz(&wfe[(t * E + s.entity) * 7]),
                            world_from_ee, layout)
              : EndEffectorToken(s.role, world_from_anchor, world_from_ee, closed[s.ee][t], layout);
      std::copy(tok.begin(), tok.end(),
                tokens.begin() + static_cast<std::ptrdiff_t>((t * K + k) * 20));
      valid[t * K + k] = 1;
      for (int c = 0; c < 6; ++c) {
        sums[c] += tok[kStatChannels[c]];
        sumsq[c] += static_cast<double>(tok[kStatChannels[c]]) * tok[kStatChannels[c]];
      }
      ++count;
    }
  }
  const auto Ki = static_cast<int64_t>(K);
  const auto Ai = static_cast<int64_t>(A);
  GP_RETURN_IF_ERROR(WriteSafetensors(
      ctx.Output("affordance.safetensors"),
      {MakeTensorView("tokens", tokens, {Ti, Ki, 20}), MakeTensorView("valid", valid, {Ti, Ki}),
       MakeTensorView("closure_binary", closure_binary, {Ti, Ai})},
      {{"schema", "giftprep.affordance"},
       {"schema_version", "1"},
       {"episode_id", ctx.episode.id},
       {"rotation_layout", Rot6dLayoutName(layout)}}));
  json slot_doc = json::array();
  for (size_t k = 0; k < slots.size(); ++k) {
    const Slot& s = slots[k];
    slot_doc.push_back({{"index", k},
                        {"role", s.role},
                        {"name", s.name},
                        {"end_effector", doc["end_effectors"][s.ee].at("name")}});
  }
  json out = {
      {"schema", "giftprep.affordance"},
      {"schema_version", 1},
      {"episode_id", ctx.episode.id},
      {"frames", T},
      {"slots", K},
      {"rotation_layout", Rot6dLayoutName(layout)},
      {"anchor",
       {{"entity", ents[anchor].at("name")}, {"frame", anchor_frame}, {"from", anchor_from}}},
      {"slot_assignment", slot_doc},
      {"closure_from", closure_from},
      {"translation_sums",
       {{"channels", kStatChannels}, {"sum", sums}, {"sum_sq", sumsq}, {"count", count}}},
      {"conventions",
       {{"token",
         "[role, p(k|a) 3, r6(k|a) 6, p(e(k)|k) 3, r6(e(k)|k) 6, f]; object slot: pose in the "
         "anchor frame, its end effector in the object frame, f = -1; end-effector slot: pose in "
         "the anchor frame, identity, f = binary closure"},
        {"roles", "0 padding, 1 left end effector, 2 right end effector, 3 anchor, 4 other object"},
        {"slot_order",
         "anchor, other relevant entities in instruction order, end effectors (left, "
         "right); unused slots are zero with valid 0"},
        {"units", "metres"}}}};
  const fs::path path = ctx.Output("affordance.json");
  return WriteFileAtomic(path, out.dump(1) + "\n", path.parent_path());
}

// Dataset statistics of the translation channels over every episode's valid slots.
class AffordanceStatsStage : public Stage {
 public:
  AffordanceStatsStage() {
    info_.name = "affordance_stats";
    info_.code_version = 1;
    info_.schema_version = "affordance_stats/1";
    info_.upstream = {"affordance"};
    info_.scope = StageScope::kDataset;
  }
  const StageInfo& Info() const override { return info_; }
  Status RunDataset(DatasetContext& ctx) override {
    double sums[6] = {};
    double sumsq[6] = {};
    double count = 0;
    size_t episodes = 0;
    for (const DatasetEpisode& ep : ctx.episodes) {
      if (!ep.ok || !ep.upstream.contains("affordance")) continue;
      const fs::path p = ep.upstream.at("affordance").Find("affordance.json");
      if (p.empty()) continue;
      GP_ASSIGN_OR_RETURN(std::string text, ReadFile(p));
      const json j = json::parse(text, nullptr, false);
      if (j.is_discarded()) return InvalidInput(p.string() + ": not JSON");
      const json& s = j.at("translation_sums");
      for (int c = 0; c < 6; ++c) {
        sums[c] += s.at("sum")[c].get<double>();
        sumsq[c] += s.at("sum_sq")[c].get<double>();
      }
      count += s.at("count").get<double>();
      ++episodes;
    }
    json mean = json::array();
    json stdev = json::array();
    for (int c = 0; c < 6; ++c) {
      const double m = count > 0 ? sums[c] / count : 0;
      mean.push_back(m);
      stdev.push_back(count > 0 ? std::sqrt(std::max(0.0, sumsq[c] / count - m * m)) : 0);
    }
    const json out = {
        {"schema", "giftprep.affordance_stats"},
        {"schema_version", 1},
        {"episodes", episodes},
        {"tokens", static_cast<int64_t>(count)},
        {"channels", kStatChannels},
        {"names", {"p(k|a).x", "p(k|a).y", "p(k|a).z", "p(e|k).x", "p(e|k).y", "p(e|k).z"}},
        {"mean", mean},
        {"std", stdev}};
    const fs::path path = ctx.Output("affordance_stats.json");
    return WriteFileAtomic(path, out.dump(1) + "\n", path.parent_path());
  }

 private:
  StageInfo info_;
};

}  // namespace

std::unique_ptr<Stage> MakeAffordanceStage() { return std::make_unique<AffordanceStage>(); }
std::unique_ptr<Stage> MakeAffordanceStatsStage() {
  return std::make_unique<AffordanceStatsStage>();
}

}  // namespace giftprep::affordance

#include "stages/affordance/affordance_stage.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/json_file.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/affordance_doc.h"
#include "stages/affordance/affordance_options.h"
#include "stages/affordance/annotate.h"
#include "stages/affordance/tokens.h"
#include "stages/episode/episode_doc.h"

namespace giftprep::affordance {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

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

// The per-frame signals affordance reads: the artifact's frames, with the object poses of a
// recording taken from the object_poses stage's estimate (with each end effector's distance to
// the object's surface).
StatusOr<EpisodeMotion> ReadMotion(const episode::EpisodeArtifact& artifact,
                                   const std::map<std::string, UpstreamOutputs>& upstream,
                                   const std::string& episode_id,
                                   std::filesystem::path& poses_path) {
  const episode::EpisodeDoc& doc = artifact.doc;
  EpisodeMotion m;
  m.T = static_cast<size_t>(doc.NumFrames());
  m.E = doc.NumSceneEntities();
  m.A = doc.NumEndEffectors();
  const auto Ti = static_cast<int64_t>(m.T);
  const auto Ei = static_cast<int64_t>(m.E);
  const auto Ai = static_cast<int64_t>(m.A);
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(artifact.frames_path));
  poses_path = artifact.frames_path;
  std::optional<SafetensorsFile> estimated;
  if (doc.poses_from == episode::PosesFrom::kObjectPoses) {
    auto up = upstream.find("object_poses");
    poses_path = up == upstream.end() ? fs::path() : up->second.Find("poses.safetensors");
    if (poses_path.empty()) {
      return NotFound("affordance: episode " + episode_id +
                      " takes its object poses from object_poses, which wrote none");
    }
    GP_ASSIGN_OR_RETURN(SafetensorsFile opened, SafetensorsFile::Open(poses_path));
    estimated.emplace(std::move(opened));
  }
  GP_ASSIGN_OR_RETURN(
      m.world_from_entity,
      (estimated ? *estimated : frames).Read<double>("world_from_entity", {Ti, Ei, 7}));
  GP_ASSIGN_OR_RETURN(m.world_from_ee, frames.Read<double>("world_from_ee", {Ti, Ai, 7}));
  if (estimated && estimated->Has("ee_surface_distance_m")) {
    GP_ASSIGN_OR_RETURN(m.ee_surface_distance_m,
                        estimated->Read<float>("ee_surface_distance_m", {Ti, Ei, Ai}));
  }
  GP_ASSIGN_OR_RETURN(m.finger_travel, frames.Read<float>("closure", {Ti, Ai}));
  GP_ASSIGN_OR_RETURN(m.gripper_command, frames.Read<float>("gripper_command", {Ti, Ai}));
  m.fingertip_distance_m.assign(m.T * m.A, std::nanf(""));
  if (frames.Has("fingertip_distance")) {
    GP_ASSIGN_OR_RETURN(m.fingertip_distance_m, frames.Read<float>("fingertip_distance", {Ti, Ai}));
  }
  for (double v : m.world_from_ee) {
    if (!std::isfinite(v)) {
      return InvalidInput(artifact.frames_path.string() + ": world_from_ee has a non-finite value");
    }
  }
  return m;
}

// The tokens use the anchor's and the relevant entities' poses: those must be known in every
// frame (an estimated pose of an object never seen is NaN; one that is not used may stay so).
Status CheckUsedPosesFinite(const episode::EpisodeDoc& doc, const EpisodeMotion& m, int anchor,
                            const fs::path& poses_path) {
  std::vector<int> used;
  if (anchor >= 0) used.push_back(anchor);
  for (size_t e = 0; e < m.E; ++e) {
    if (doc.entities[e].relevant) used.push_back(static_cast<int>(e));
  }
  for (int e : used) {
    for (size_t t = 0; t < m.T; ++t) {
      for (size_t k = 0; k < 7; ++k) {
        if (!std::isfinite(m.world_from_entity[(t * m.E + static_cast<size_t>(e)) * 7 + k])) {
          return InvalidInput(poses_path.string() + ": world_from_entity of '" +
                              doc.entities[static_cast<size_t>(e)].name +
                              "' is not finite at frame " + std::to_string(t));
        }
      }
    }
  }
  return Status::Ok();
}

AffordanceDoc DocOf(const episode::EpisodeDoc& doc, const std::string& episode_id, size_t K,
                    Rot6dLayout layout, const Anchor& anchor, const std::vector<Slot>& slots,
                    const BinaryClosure& closure, const EpisodeTokens& tokens) {
  AffordanceDoc out;
  out.episode_id = episode_id;
  out.frames = doc.NumFrames();
  out.slots = static_cast<int64_t>(K);
  out.rotation_layout = layout;
  // The world as the anchor has no entity name.
  const std::string anchor_name =
      anchor.entity < 0 ? "" : doc.entities[static_cast<size_t>(anchor.entity)].name;
  out.anchor = {anchor_name, anchor.frame, anchor.from};
  for (size_t k = 0; k < slots.size(); ++k) {
    const Slot& s = slots[k];
    if (s.role == kPadding) continue;  // only assigned slots are listed
    const std::string ee_name = s.ee < 0 ? "" : doc.end_effectors[static_cast<size_t>(s.ee)].name;
    out.slot_assignment.push_back({static_cast<int64_t>(k), s.role, s.name, ee_name});
  }
  out.closure_from = closure.from;
  out.translation_sums = {
      std::vector<int>(std::begin(kStatChannels), std::end(kStatChannels)),
      std::vector<double>(std::begin(tokens.sums), std::end(tokens.sums)),
      std::vector<double>(std::begin(tokens.sum_squares), std::end(tokens.sum_squares)),
      static_cast<int64_t>(tokens.count)};
  return out;
}

Status AffordanceStage::RunEpisode(EpisodeContext& ctx) {
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact
  GP_ASSIGN_OR_RETURN(const AffordanceOptions opt,
                      ParseAffordanceOptions(ctx.Option("affordance")));
  const auto K = static_cast<size_t>(opt.slots);
  const std::vector<std::pair<std::string, std::string>> anchor_overrides(
      opt.anchor_overrides.begin(), opt.anchor_overrides.end());

  const episode::EpisodeDoc& doc = artifact->doc;
  const std::string& id = ctx.episode.id;
  fs::path poses_path;
  GP_ASSIGN_OR_RETURN(EpisodeMotion motion, ReadMotion(*artifact, ctx.upstream, id, poses_path));
  const BinaryClosure closure = BinarizeClosure(motion, opt.closure);
  StatusOr<Anchor> anchor =
      SelectAnchor(doc, id, anchor_overrides, motion, closure, opt.grasp_distance_m);
  if (!anchor.ok()) return anchor.status().WithContext(artifact->doc_path.string());
  GP_RETURN_IF_ERROR(CheckUsedPosesFinite(doc, motion, anchor->entity, poses_path));
  if (motion.A == 0) {
    return InvalidInput(artifact->doc_path.string() + ": the episode has no end effector");
  }
  const std::vector<Slot> slots = AssignSlots(doc, motion, anchor->entity, K);
  const EpisodeTokens tokens =
      ComputeTokens(motion, closure, slots, anchor->entity, K, opt.rotation_layout);

  const auto Ti = static_cast<int64_t>(motion.T);
  const auto Ki = static_cast<int64_t>(K);
  const auto Ai = static_cast<int64_t>(motion.A);
  GP_RETURN_IF_ERROR(WriteSafetensors(
      ctx.Output("affordance.safetensors"),
      {MakeTensorView("tokens", tokens.tokens, {Ti, Ki, static_cast<int64_t>(kTokenWidth)}),
       MakeTensorView("valid", tokens.valid, {Ti, Ki}),
       MakeTensorView("closure_binary", tokens.closure_binary, {Ti, Ai})},
      {{"schema", "giftprep.affordance"},
       {"schema_version", "1"},
       {"episode_id", id},
       {"rotation_layout", Rot6dLayoutName(opt.rotation_layout)}}));
  const AffordanceDoc out = DocOf(doc, id, K, opt.rotation_layout, *anchor, slots, closure, tokens);
  const fs::path path = ctx.Output(kAffordanceDocFile);
  return WriteFileAtomic(path, ToJson(out).dump(1) + "\n", path.parent_path());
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
      const fs::path p = ep.upstream.at("affordance").Find(kAffordanceDocFile);
      if (p.empty()) continue;
      GP_ASSIGN_OR_RETURN(const AffordanceDoc doc, ReadAffordanceDoc(p));
      const TranslationSums& t = doc.translation_sums;
      for (int c = 0; c < 6; ++c) {
        sums[c] += t.sum[static_cast<size_t>(c)];
        sumsq[c] += t.sum_sq[static_cast<size_t>(c)];
      }
      count += static_cast<double>(t.count);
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

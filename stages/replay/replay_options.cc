#include "stages/replay/replay_options.h"

#include <set>

#include "pipeline/options.h"

namespace giftprep::replay {
namespace {

using nlohmann::json;
using options::FieldTable;
using EndEffector = ReplayOptions::EndEffector;

FieldTable<EndEffector> MakeEndEffectorTable() {
  FieldTable<EndEffector> t("");
  t.Field("name", &EndEffector::name, {.doc = "entity name, e.g. gripper0", .required = true});
  t.Field("site", &EndEffector::site, {.doc = "grip site: world_from_ee", .required = true});
  t.Field("arm", &EndEffector::arm, {.one_of = {"right", "left"}});
  t.Field("finger_joints", &EndEffector::finger_joints);
  t.Field("thumb_site", &EndEffector::thumb_site, {.doc = "dexterous hand: thumb tip site"});
  t.Field("index_site", &EndEffector::index_site, {.doc = "dexterous hand: index tip site"});
  return t;
}

void AddRender(FieldTable<ReplayOptions>& t) {
  const auto named = [](RenderBackend b) {
    return std::pair{std::string(RenderBackendName(b)), b};
  };
  t.Choice("render.backend", &ReplayOptions::render_backend,
           {named(RenderBackend::kAuto), named(RenderBackend::kEgl), named(RenderBackend::kOsmesa)},
           {.doc = "Headless OpenGL: egl (a GPU through EGL devices, else Mesa's surfaceless "
                   "llvmpipe), osmesa (Mesa's software rasteriser), auto (egl when the machine "
                   "has a GPU, else osmesa). One backend per process."});
  t.Field("render.geom_groups", &ReplayOptions::geom_groups,
          {.doc = "Geom groups drawn. Empty: groups 1-2 when the model has visual-only geoms in "
                  "group 1 (robosuite hides its group-0 collision geoms), else 0-2.",
           .min = 0,
           .max = 5});
  t.Field("render.sites", &ReplayOptions::draw_sites);
  t.Field("render.rgb_multisamples", &ReplayOptions::rgb_multisamples,
          {.doc = "Samples per pixel of the RGB images (anti-aliasing). -1: the model's "
                  "<visual><quality offsamples> (MuJoCo's default 4), as robosuite and LIBERO "
                  "render their stored observations; 0: none (one GL pass fewer per view). Depth "
                  "and instance ids are always sampled at pixel centres.",
           .min = -1,
           .max = 64});
}

FieldTable<ReplayOptions> MakeTable() {
  FieldTable<ReplayOptions> t(
      "replay", "Replay of simulation demos into episode artifacts (schemas/episode).");
  t.Field("cameras", &ReplayOptions::cameras,
          {.doc = "Cameras to render. Empty: the cameras whose images the source stores, else "
                  "agentview."});
  t.Field("width", &ReplayOptions::width, {.min = 8, .max = 4096});
  t.Field("height", &ReplayOptions::height, {.min = 8, .max = 4096});
  t.Field("depth", &ReplayOptions::depth, {.doc = "render depth"});
  t.Field("segmentation", &ReplayOptions::segmentation, {.doc = "render instance ids"});
  t.Field("success_from", &ReplayOptions::success_from,
          {.doc = "Where a demo's success comes from: rewards (last reward > 0), dones (any set), "
                  "auto (rewards, else dones), none.",
           .one_of = {"auto", "rewards", "dones", "none"}});
  t.Field("drop_unsuccessful", &ReplayOptions::drop_unsuccessful,
          {.doc = "Keep no frame of an unsuccessful demo (its artifact says excluded)."});
  t.Field("drop_noops", &ReplayOptions::drop_noops,
          {.doc = "OpenVLA no-op filter: drop frames whose action does not move."});
  t.Field("noop_threshold", &ReplayOptions::noop_threshold, {.above = 0});
  t.Field("compare_stored_images", &ReplayOptions::compare_stored_images,
          {.doc = "PSNR of the re-rendered RGB against stored observation images."});
  t.Records("end_effectors", &ReplayOptions::end_effectors, MakeEndEffectorTable(),
            {.doc = "Empty: gripperK_grip_site with gripperK_finger_joint1/2 per K."});
  AddRender(t);
  return t;
}

const FieldTable<ReplayOptions>& Table() {
  static const FieldTable<ReplayOptions> kTable = MakeTable();
  return kTable;
}

}  // namespace

Status ReplayOptions::Validate() const {
  std::set<std::string> seen;
  for (const auto& c : cameras) {
    if (c.empty()) return InvalidInput("replay.cameras: an empty camera name");
    if (!seen.insert(c).second) return InvalidInput("replay.cameras: '" + c + "' is listed twice");
  }
  std::set<std::string> arms;
  std::set<std::string> names;
  for (const auto& e : end_effectors) {
    if (!names.insert(e.name).second) {
      return InvalidInput("replay.end_effectors: '" + e.name + "' is listed twice");
    }
    if (!arms.insert(e.arm).second) {
      return InvalidInput("replay.end_effectors: two end effectors on arm '" + e.arm + "'");
    }
  }
  return Status::Ok();
}

json ReplayOptionsSchema() { return Table().Schema(); }

StatusOr<ReplayOptions> ParseReplayOptions(const json& section) {
  GP_ASSIGN_OR_RETURN(ReplayOptions o, Table().Parse(section));
  GP_RETURN_IF_ERROR(o.Validate());
  return o;
}

json ReplayOptionsJson(const ReplayOptions& options) { return Table().ToJson(options); }

}  // namespace giftprep::replay

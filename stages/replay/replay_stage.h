// The replay stage: each simulation demo becomes an episode artifact.
// For every kept frame the recorded state [time, qpos, qvel] is set and mj_forward runs (no
// re-simulation); every configured camera is rendered headless (RGB, linear depth in metres,
// instance ids); privileged entity and end-effector poses, gripper closure and contacts are read.
// The artifact format is documented in schemas/episode/README.md.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"
#include "stages/replay/gl_context.h"

namespace giftprep::replay {

// 2: source.path relative to the workspace; 3: MuJoCo 3, the replaying and recording MuJoCo
// versions and the GL renderer recorded; 4: episode.json version 2 (the typed EpisodeDoc).
inline constexpr int kReplayCodeVersion = 4;

// The `replay:` config section, as a plain struct (the schema fills the defaults; Validate checks
// what the schema cannot express).
struct ReplayOptions {
  std::vector<std::string> cameras;  // empty: cameras with stored images, else agentview
  int width = 128;
  int height = 128;
  bool depth = true;
  bool segmentation = true;
  std::string success_from = "auto";  // auto | rewards | dones | none
  bool drop_unsuccessful = false;
  bool drop_noops = false;
  double noop_threshold = 1e-4;
  bool compare_stored_images = true;
  struct EndEffector {
    std::string name, site, arm;
    std::vector<std::string> finger_joints;
    std::string thumb_site, index_site;  // dexterous hands: fingertip sites ("" = none)
  };
  std::vector<EndEffector> end_effectors;  // empty: gripperK_grip_site for each K in the model
  std::vector<int> geom_groups;            // empty: auto (see replay_stage.cc)
  bool draw_sites = false;
  RenderBackend render_backend = RenderBackend::kAuto;

  [[nodiscard]] static StatusOr<ReplayOptions> FromJson(const nlohmann::json& j);
  [[nodiscard]] Status Validate() const;
};

nlohmann::json ReplayOptionsSchema();

std::unique_ptr<Stage> MakeReplayStage();

}  // namespace giftprep::replay

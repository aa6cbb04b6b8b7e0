// The `replay:` section of giftprep.yaml: cameras and image size, success and no-op filtering,
// end effectors and rendering. Each field is declared once in replay_options.cc
// (pipeline/options.h): schema, defaults and parse come from there.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/gl_context.h"

namespace giftprep::replay {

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
    std::string name, site;
    std::string arm = "right";  // right | left
    std::vector<std::string> finger_joints;
    std::string thumb_site, index_site;  // dexterous hands: fingertip sites ("" = none)
  };
  std::vector<EndEffector> end_effectors;  // empty: gripperK_grip_site for each K in the model
  std::vector<int> geom_groups;            // empty: auto (see replay_stage.cc)
  bool draw_sites = false;
  int rgb_multisamples = -1;  // < 0: the model's offsamples (render.h)
  RenderBackend render_backend = RenderBackend::kAuto;

  // What the schema cannot express: camera names non-empty and unique, one end effector per name
  // and per arm.
  [[nodiscard]] Status Validate() const;
};

// JSON Schema of the section (the engine fills in the defaults from it).
nlohmann::json ReplayOptionsSchema();

// Reads the resolved section: types and ranges as the schema checks them, then Validate().
[[nodiscard]] StatusOr<ReplayOptions> ParseReplayOptions(const nlohmann::json& section);

// The options in the shape of the resolved section.
nlohmann::json ReplayOptionsJson(const ReplayOptions& options);

}  // namespace giftprep::replay

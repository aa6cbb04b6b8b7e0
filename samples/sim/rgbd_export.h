// "Real-robot" RGB-D episodes rendered from the sample world's scenes: replays a
// recorded demo's states in MuJoCo, renders colour, clean z-depth and per-pixel geom ids from one
// fixed camera and hands them to the RGB-D episode writer (samples/rgbd/episode_writer.h), which
// adds the D435-like depth noise. Layout: schemas/rgbd_episode/README.md.
#pragma once

#include <cstdint>
#include <string>

#include "pipeline/status.h"
#include "samples/sim/demo.h"
#include "samples/sim/scene.h"

namespace giftprep::samples {

struct RgbdExportOptions {
  std::string camera = "agentview";  // a fixed camera of the scene (static extrinsics)
  int width = 320;                   // render size; the model's offscreen buffer is resized
  int height = 240;
  bool noise = true;  // D435-like noise; false = only quantisation
  // Harder observations, off by default (the existing tasks' episodes do not change); the
  // generator turns them on per task and demo (generator.h). Masks eroded by this many pixels
  // per object, as a SAM2-style tool under-segments (EpisodeSpec::mask_erosion_px):
  int mask_erosion_px = 0;
  // Depth holes on the far side of occluding edges: band width (px, 0 = off) and probability
  // (DepthNoiseOptions::occluder_band_px / occluder_band_probability; with noise or without).
  int occluder_band_px = 0;
  double occluder_band_probability = 0.5;
};

// Seed of the depth noise of demo `index` of `task`.
uint64_t RgbdEpisodeSeed(uint64_t seed, const std::string& task, int index);

// Writes one episode folder `episode_dir` (replaced if it exists) for `demo` of `scene` (the
// scene the demo ran in). Objects are the scene's entities except the table, with mask ids
// 1..N in entity order; the robot, the table and the floor are background (0). Meshes are built
// from the entities' box, cylinder and mesh geoms (a mesh geom: the triangles MuJoCo renders, not
// its collision hull) in the root-body (object) frame; ground-truth object poses are the root
// bodies' world poses.
[[nodiscard]] Status WriteRgbdDemoEpisode(const std::string& episode_dir, const Scene& scene,
                                          const DemoRecord& demo, uint64_t noise_seed,
                                          const RgbdExportOptions& options);

}  // namespace giftprep::samples

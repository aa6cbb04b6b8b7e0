// Headless MuJoCo renderer (EGL or OSMesa, gl_context.h): RGB, linear depth in metres and
// per-pixel geom ids for a named camera. Reusable by the sample generator, the RGB-D sample writer
// and the replay stage. MuJoCo's headers stay in render.cc; the model and data are passed as
// MuJoCo's own struct types, forward-declared here.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/gl_context.h"

struct mjModel_;
struct mjData_;

namespace giftprep::replay {

// All images are UPRIGHT (row 0 = top); MuJoCo's bottom-up buffer is flipped here.
struct RenderedView {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;      // [H, W, 3], empty unless requested
  std::vector<float> depth;      // [H, W] metres along the camera axis, empty unless requested
  std::vector<int32_t> geom_id;  // [H, W] model geom id, -1 = background, empty unless requested
};

struct RenderRequest {
  std::string camera;  // camera name in the model
  bool rgb = true;
  bool depth = false;
  bool segmentation = false;
};

// Pinhole intrinsics and cam_from_world (OpenCV axes: +z forward, y down) of a camera in the
// current state of `data` (mj_forward must have run).
struct CameraModel {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
  double cam_from_world_rotation[9] = {};  // row-major 3x3
  double cam_from_world_translation[3] = {};
  // Projects a world point to pixel coordinates (u right, v down). Returns false behind the camera.
  bool Project(const double world[3], double* u, double* v) const;
};

struct RenderSettings {
  // Samples per pixel of the depth and segmentation passes (and of RGB when rgb_multisamples is
  // the same). < 0 keeps the model's `<visual><quality offsamples>` (MuJoCo default 4); the
  // default 0 renders without multisampling, so depth and segmentation are sampled at pixel
  // centres (a multisampled depth buffer is resolved from one off-centre sample) and depth and
  // ids of a pixel describe the same point.
  int multisamples = 0;
  // Samples per pixel of the RGB image alone, same convention. The default 0 keeps RGB pixel for
  // pixel with depth and ids; replay asks for the model's count (< 0), which is what robosuite and
  // LIBERO render their stored observations with, so its PSNR check compares like with like.
  // When the counts differ, RGB is drawn in a second offscreen context of its own (one more pass
  // per view).
  int rgb_multisamples = 0;
  // Geom groups drawn (mjvOption.geomgroup). MuJoCo's default draws groups 0-2; robosuite hides
  // group 0, its collision geoms.
  std::array<bool, 6> geom_groups = {true, true, true, false, false, false};
  bool draw_sites = true;  // MuJoCo draws sites of groups 0-2 by default; robosuite hides them
  // The process's GL backend is fixed by its first renderer (gl_context.h).
  RenderBackend backend = RenderBackend::kAuto;
};

class Renderer {
 public:
  // Creates an offscreen context of the model's `<visual><global offwidth offheight>` size.
  [[nodiscard]] static StatusOr<std::unique_ptr<Renderer>> Create(
      const mjModel_* model, const RenderSettings& settings = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Renders the state in `data` (mj_forward must have run) from the requested camera.
  [[nodiscard]] StatusOr<RenderedView> Render(const mjModel_* model, mjData_* data,
                                              const RenderRequest& request);
  // The same into `view`, reusing its buffers (a replay loop allocates nothing per frame).
  [[nodiscard]] Status RenderInto(const mjModel_* model, mjData_* data,
                                  const RenderRequest& request, RenderedView* view);

  // The benchmark's bare loop (the limit on a machine): the same passes as Render, only
  // mjv_updateScene + mjr_render + mjr_readPixels into internal buffers, with no conversion,
  // flip or copy.
  [[nodiscard]] Status RenderRaw(const mjModel_* model, mjData_* data,
                                 const RenderRequest& request);

  int width() const;
  int height() const;
  // The GL context it renders on (backend, GL renderer string).
  const GlContextInfo& gl_context() const;

  // What the GPU-side context depends on: the model's meshes, textures, height fields, skins and
  // visual settings, the offscreen size, and `settings`. Models with the same signature can share
  // a renderer (robosuite demos of one task differ only in primitive sizes and placements).
  static std::string Signature(const mjModel_* model, const RenderSettings& settings);
  const std::string& signature() const;

 private:
  struct Impl;
  explicit Renderer(std::unique_ptr<Impl> impl);
  [[nodiscard]] Status Passes(const mjModel_* model, mjData_* data, const RenderRequest& request);
  std::unique_ptr<Impl> impl_;
};

// Renderers kept for reuse across episodes: making a MuJoCo GL context (mjr_makeContext uploads
// every mesh and texture) costs about a second on the robosuite Panda under llvmpipe.
class RendererPool {
 public:
  explicit RendererPool(size_t max_idle = 2) : max_idle_(max_idle) {}
  // An idle renderer of the same signature, or a new one.
  [[nodiscard]] StatusOr<std::unique_ptr<Renderer>> Acquire(const mjModel_* model,
                                                            const RenderSettings& settings);
  // Keeps `renderer` for a later Acquire (the least recently returned beyond max_idle are freed).
  void Release(std::unique_ptr<Renderer> renderer);

 private:
  size_t max_idle_;
  std::mutex mu_;
  std::vector<std::unique_ptr<Renderer>> idle_;
};

[[nodiscard]] StatusOr<CameraModel> GetCameraModel(const mjModel_* model, const mjData_* data,
                                                   const std::string& camera);

}  // namespace giftprep::replay

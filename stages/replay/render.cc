#include "stages/replay/render.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <mutex>
#include <string>

#include "pipeline/hash.h"
#include "stages/replay/gl_context.h"

namespace giftprep::replay {

struct Renderer::Impl {
  mjvScene scene;
  mjvCamera camera;
  mjvOption option;
  mjrContext context;
  // RGB's own context when its sample count differs from the depth / segmentation context's.
  mjrContext rgb_context;
  bool separate_rgb = false;
  int width = 0, height = 0;
  std::vector<unsigned char> rgb_buffer;  // reused across frames
  std::vector<float> depth_buffer;
  std::vector<unsigned char> seg_buffer;
  std::string signature;
  std::vector<int32_t> scene_geom_id;
  GlContextInfo gl;

  // Frees what Create made; on the GL thread.
  void FreeGl() {
    mjr_freeContext(&context);
    if (separate_rgb) mjr_freeContext(&rgb_context);
    mjv_freeScene(&scene);
  }
};

Renderer::Renderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

Renderer::~Renderer() {
  // The GL objects belong to the GL thread's context; a failure here has nobody to report to.
  (void)RunOnGlThread(0, 0, [this] {
    impl_->FreeGl();
    return Status::Ok();
  });
}

int Renderer::width() const { return impl_->width; }
const GlContextInfo& Renderer::gl_context() const { return impl_->gl; }
const std::string& Renderer::signature() const { return impl_->signature; }

std::string Renderer::Signature(const mjModel_* model, const RenderSettings& settings) {
  const mjModel* m = model;
  Hasher h;
  auto add = [&](const void* p, size_t n) { h.AddRaw(p, n); };
  const int counts[] = {
      m->nmesh,     m->nmeshvert, m->nmeshnormal,   m->nmeshtexcoord, m->nmeshface, m->ntex,
      m->ntexdata,  m->nhfield,   m->nhfielddata,   m->nskin,         m->nskinvert, m->nskintexvert,
      m->nskinface, m->nskinbone, m->nskinbonevert, m->nmat,          m->nflex,     m->nflexvert};
  add(counts, sizeof counts);
  add(m->mesh_vertadr, sizeof(int) * m->nmesh);
  add(m->mesh_vertnum, sizeof(int) * m->nmesh);
  add(m->mesh_normaladr, sizeof(int) * m->nmesh);
  add(m->mesh_texcoordadr, sizeof(int) * m->nmesh);
  add(m->mesh_faceadr, sizeof(int) * m->nmesh);
  add(m->mesh_facenum, sizeof(int) * m->nmesh);
  add(m->mesh_vert, sizeof(float) * 3 * m->nmeshvert);
  add(m->mesh_normal, sizeof(float) * 3 * m->nmeshnormal);
  add(m->mesh_texcoord, sizeof(float) * 2 * m->nmeshtexcoord);
  add(m->mesh_face, sizeof(int) * 3 * m->nmeshface);
  add(m->mesh_facenormal, sizeof(int) * 3 * m->nmeshface);
  add(m->mesh_facetexcoord, sizeof(int) * 3 * m->nmeshface);
  add(m->tex_type, sizeof(int) * m->ntex);
  add(m->tex_height, sizeof(int) * m->ntex);
  add(m->tex_width, sizeof(int) * m->ntex);
  add(m->tex_nchannel, sizeof(int) * m->ntex);
  add(m->tex_adr, sizeof(int) * m->ntex);
  add(m->tex_data, m->ntexdata);
  add(m->hfield_size, sizeof(mjtNum) * 4 * m->nhfield);
  add(m->hfield_nrow, sizeof(int) * m->nhfield);
  add(m->hfield_ncol, sizeof(int) * m->nhfield);
  add(m->hfield_data, sizeof(float) * m->nhfielddata);
  add(m->skin_vert, sizeof(float) * 3 * m->nskinvert);
  add(m->skin_face, sizeof(int) * 3 * m->nskinface);
  add(m->mat_texid, sizeof(int) * mjNTEXROLE * m->nmat);
  add(m->mat_texuniform, m->nmat);
  add(m->mat_texrepeat, sizeof(float) * 2 * m->nmat);
  add(&m->vis, sizeof(m->vis));
  add(&settings.multisamples, sizeof settings.multisamples);
  add(&settings.rgb_multisamples, sizeof settings.rgb_multisamples);
  add(settings.geom_groups.data(), settings.geom_groups.size());
  add(&settings.draw_sites, sizeof settings.draw_sites);
  return h.HexDigest();
}

StatusOr<std::unique_ptr<Renderer>> RendererPool::Acquire(const mjModel_* model,
                                                          const RenderSettings& settings) {
  const std::string signature = Renderer::Signature(model, settings);
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = idle_.begin(); it != idle_.end(); ++it) {
      if ((*it)->signature() == signature) {
        std::unique_ptr<Renderer> r = std::move(*it);
        idle_.erase(it);
        return r;
      }
    }
  }
  return Renderer::Create(model, settings);
}

void RendererPool::Release(std::unique_ptr<Renderer> renderer) {
  if (!renderer) return;
  std::unique_ptr<Renderer> evicted;
  std::lock_guard<std::mutex> lock(mu_);
  idle_.push_back(std::move(renderer));
  if (idle_.size() > max_idle_) {
    evicted = std::move(idle_.front());
    idle_.erase(idle_.begin());
  }
}
int Renderer::height() const { return impl_->height; }

StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const mjModel_* model,
                                                     const RenderSettings& settings) {
  // mjr_makeContext only reads the model: shallow copies carry the sample-count overrides.
  mjModel shallow = *model;
  if (settings.multisamples >= 0) shallow.vis.quality.offsamples = settings.multisamples;
  mjModel rgb_shallow = *model;
  if (settings.rgb_multisamples >= 0)
    rgb_shallow.vis.quality.offsamples = settings.rgb_multisamples;
  const mjModel* m = &shallow;
  auto impl = std::make_unique<Impl>();
  impl->width = m->vis.global.offwidth;
  impl->height = m->vis.global.offheight;
  if (impl->width <= 0 || impl->height <= 0) {
    return InvalidInput("model <visual><global offwidth/offheight> must be positive");
  }
  impl->signature = Signature(model, settings);
  GP_ASSIGN_OR_RETURN(impl->gl, EnsureGlContext(settings.backend));
  Impl* r = impl.get();
  GP_RETURN_IF_ERROR(RunOnGlThread(r->width, r->height, [&] {
    mjv_defaultScene(&r->scene);
    mjv_defaultCamera(&r->camera);
    mjv_defaultOption(&r->option);
    for (int g = 0; g < mjNGROUP; ++g) {
      r->option.geomgroup[g] = settings.geom_groups[g] ? 1 : 0;
      if (!settings.draw_sites) r->option.sitegroup[g] = 0;
    }
    mjr_defaultContext(&r->context);
    mjv_makeScene(m, &r->scene, 2000);
    mjr_makeContext(m, &r->context, mjFONTSCALE_100);
    mjr_setBuffer(mjFB_OFFSCREEN, &r->context);
    bool offscreen = r->context.currentBuffer == mjFB_OFFSCREEN;
    r->separate_rgb = rgb_shallow.vis.quality.offsamples != m->vis.quality.offsamples;
    if (r->separate_rgb) {
      mjr_defaultContext(&r->rgb_context);
      mjr_makeContext(&rgb_shallow, &r->rgb_context, mjFONTSCALE_100);
      mjr_setBuffer(mjFB_OFFSCREEN, &r->rgb_context);
      offscreen = offscreen && r->rgb_context.currentBuffer == mjFB_OFFSCREEN;
      // MuJoCo clamps both counts to what the GL allows: where they end up equal, one context
      // draws both.
      if (offscreen && r->rgb_context.offSamples == r->context.offSamples) {
        mjr_freeContext(&r->rgb_context);
        r->separate_rgb = false;
        mjr_setBuffer(mjFB_OFFSCREEN, &r->context);
      }
    }
    if (!offscreen) {
      r->FreeGl();
      return Internal("MuJoCo offscreen buffer unavailable");
    }
    return Status::Ok();
  }));
  return std::unique_ptr<Renderer>(new Renderer(std::move(impl)));
}

StatusOr<RenderedView> Renderer::Render(const mjModel_* model, mjData_* data,
                                        const RenderRequest& request) {
  RenderedView out;
  GP_RETURN_IF_ERROR(RenderInto(model, data, request, &out));
  return out;
}

// The GL passes every render makes (under the GL lock): RGB + depth into rgb_buffer /
// depth_buffer, segmentation into seg_buffer, all bottom-up as mjr_readPixels leaves them.
Status Renderer::Passes(const mjModel_* model, mjData_* data, const RenderRequest& request) {
  const mjModel* m = model;
  const int cam_id = mj_name2id(m, mjOBJ_CAMERA, request.camera.c_str());
  if (cam_id < 0) return NotFound("camera '" + request.camera + "' not in the model");
  Impl& r = *impl_;
  r.camera.type = mjCAMERA_FIXED;
  r.camera.fixedcamid = cam_id;
  const mjrRect viewport = {0, 0, r.width, r.height};
  const size_t n = static_cast<size_t>(r.width) * static_cast<size_t>(r.height);
  r.rgb_buffer.resize(n * 3);
  r.depth_buffer.resize(n);
  r.seg_buffer.resize(n * 3);
  if (request.rgb || request.depth) {
    mjv_updateScene(m, data, &r.option, nullptr, &r.camera, mjCAT_ALL, &r.scene);
  }
  if (r.separate_rgb && request.rgb) {
    mjr_setBuffer(mjFB_OFFSCREEN, &r.rgb_context);
    mjr_render(viewport, &r.scene, &r.rgb_context);
    mjr_readPixels(r.rgb_buffer.data(), nullptr, viewport, &r.rgb_context);
  }
  mjr_setBuffer(mjFB_OFFSCREEN, &r.context);
  const bool rgb_here = request.rgb && !r.separate_rgb;
  if (rgb_here || request.depth) {
    mjr_render(viewport, &r.scene, &r.context);
    mjr_readPixels(rgb_here ? r.rgb_buffer.data() : nullptr,
                   request.depth ? r.depth_buffer.data() : nullptr, viewport, &r.context);
  }
  if (request.segmentation) {
    r.scene.flags[mjRND_SEGMENT] = 1;
    r.scene.flags[mjRND_IDCOLOR] = 1;
    mjv_updateScene(m, data, &r.option, nullptr, &r.camera, mjCAT_ALL, &r.scene);
    mjr_render(viewport, &r.scene, &r.context);
    mjr_readPixels(r.seg_buffer.data(), nullptr, viewport, &r.context);
    r.scene.flags[mjRND_SEGMENT] = 0;
    r.scene.flags[mjRND_IDCOLOR] = 0;
  }
  return Status::Ok();
}

Status Renderer::RenderRaw(const mjModel_* model, mjData_* data, const RenderRequest& request) {
  return RunOnGlThread(impl_->width, impl_->height, [&] { return Passes(model, data, request); });
}

Status Renderer::RenderInto(const mjModel_* model, mjData_* data, const RenderRequest& request,
                            RenderedView* view) {
  const mjModel* m = model;
  GP_RETURN_IF_ERROR(
      RunOnGlThread(impl_->width, impl_->height, [&] { return Passes(model, data, request); }));
  Impl& r = *impl_;
  RenderedView& out = *view;
  out.width = r.width;
  out.height = r.height;
  const auto w = static_cast<size_t>(r.width);
  const auto h = static_cast<size_t>(r.height);
  const size_t n = w * h;
  // mjr_readPixels is bottom-up: output row y is buffer row h-1-y, flipped while converting.
  if (request.rgb) {
    out.rgb.resize(n * 3);
    for (size_t y = 0; y < h; ++y) {
      std::copy_n(r.rgb_buffer.data() + (h - 1 - y) * w * 3, w * 3, out.rgb.data() + y * w * 3);
    }
  } else {
    out.rgb.clear();
  }
  if (request.depth) {
    // OpenGL z-buffer -> metres (the near/far planes MuJoCo used for this render).
    const double extent = m->stat.extent;
    const double znear = m->vis.map.znear * extent;
    const double zfar = m->vis.map.zfar * extent;
    const double k = 1.0 - znear / zfar;
    out.depth.resize(n);
    for (size_t y = 0; y < h; ++y) {
      const float* src = r.depth_buffer.data() + (h - 1 - y) * w;
      float* dst = out.depth.data() + y * w;
      for (size_t x = 0; x < w; ++x) {
        dst[x] = static_cast<float>(znear / (1.0 - static_cast<double>(src[x]) * k));
      }
    }
  } else {
    out.depth.clear();
  }
  if (request.segmentation) {
    // The id colour is the scene geom's segid + 1 (0: background) -> model geom id (-1:
    // background or a scene element that is not a model geom).
    r.scene_geom_id.assign(static_cast<size_t>(r.scene.ngeom) + 1, -1);
    for (int i = 0; i < r.scene.ngeom; ++i) {
      const mjvGeom& g = r.scene.geoms[i];
      if (g.objtype == mjOBJ_GEOM && g.segid >= 0 && g.segid < r.scene.ngeom) {
        r.scene_geom_id[static_cast<size_t>(g.segid) + 1] = g.objid;
      }
    }
    const int max_seg = r.scene.ngeom;
    out.geom_id.resize(n);
    for (size_t y = 0; y < h; ++y) {
      const unsigned char* src = r.seg_buffer.data() + (h - 1 - y) * w * 3;
      int32_t* dst = out.geom_id.data() + y * w;
      for (size_t x = 0; x < w; ++x) {
        const int seg = static_cast<int>(src[3 * x]) | (static_cast<int>(src[3 * x + 1]) << 8) |
                        (static_cast<int>(src[3 * x + 2]) << 16);
        dst[x] = seg <= max_seg ? r.scene_geom_id[seg] : -1;
      }
    }
  } else {
    out.geom_id.clear();
  }
  return Status::Ok();
}

bool CameraModel::Project(const double world[3], double* u, double* v) const {
  double c[3];
  for (int i = 0; i < 3; ++i) {
    c[i] = cam_from_world_translation[i];
    for (int j = 0; j < 3; ++j) c[i] += cam_from_world_rotation[3 * i + j] * world[j];
  }
  if (c[2] <= 0) return false;
  *u = fx * c[0] / c[2] + cx;
  *v = fy * c[1] / c[2] + cy;
  return true;
}

StatusOr<CameraModel> GetCameraModel(const mjModel_* model, const mjData_* data,
                                     const std::string& camera) {
  const mjModel* m = model;
  const mjData* d = data;
  const int id = mj_name2id(m, mjOBJ_CAMERA, camera.c_str());
  if (id < 0) return NotFound("camera '" + camera + "' not in the model");
  CameraModel cam;
  cam.width = m->vis.global.offwidth;
  cam.height = m->vis.global.offheight;
  if (m->cam_sensorsize[2 * id + 1] > 0) {
    // MuJoCo 3 camera intrinsics (focal + sensorsize, or focalpixel + resolution): the frustum
    // spans the sensor (x: sensorsize[0] / focal[0], whatever the image's aspect), shifted by the
    // principal point (mjv_updateCamera, mjr_render's glFrustum).
    const float* sensor = m->cam_sensorsize + 2 * static_cast<ptrdiff_t>(id);
    // Focal x, y, then principal x, y, in length units.
    const float* k = m->cam_intrinsic + 4 * static_cast<ptrdiff_t>(id);
    const double w = cam.width;
    const double h = cam.height;
    cam.fx = k[0] * w / sensor[0];
    cam.fy = k[1] * h / sensor[1];
    cam.cx = w / 2.0 - k[2] * w / sensor[0];
    cam.cy = h / 2.0 + k[3] * h / sensor[1];
  } else {
    const double f = 0.5 * cam.height / std::tan(m->cam_fovy[id] * M_PI / 360.0);
    cam.fx = cam.fy = f;
    cam.cx = cam.width / 2.0;
    cam.cy = cam.height / 2.0;
  }
  // MuJoCo cam_xmat columns are the camera axes in world (x right, y up, z backward). OpenCV
  // axes: x right, y down, z forward -> flip y and z. R_cw = diag(1,-1,-1) * R_wc^T.
  // Row-major world_from_cam_gl.
  const mjtNum* R = d->cam_xmat + 9 * static_cast<std::ptrdiff_t>(id);
  const mjtNum* p = d->cam_xpos + 3 * static_cast<std::ptrdiff_t>(id);
  const double sign[3] = {1, -1, -1};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) cam.cam_from_world_rotation[3 * i + j] = sign[i] * R[3 * j + i];
  }
  for (int i = 0; i < 3; ++i) {
    double t = 0;
    for (int j = 0; j < 3; ++j) t -= cam.cam_from_world_rotation[3 * i + j] * p[j];
    cam.cam_from_world_translation[i] = t;
  }
  return cam;
}

}  // namespace giftprep::replay

#include "samples/sim/render.h"

#include <GL/osmesa.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <mutex>

namespace giftprep::samples {
namespace {

// One OSMesa context per process, shared by all renderers (MuJoCo's GL loader binds the GL
// entry points once). It is sized to the largest offscreen buffer requested so far.
struct GlContext {
  std::mutex mu;
  OSMesaContext ctx = nullptr;
  std::vector<unsigned char> buffer;
  int width = 0, height = 0;
};
GlContext& Gl() {
  static GlContext* gl = new GlContext();
  return *gl;
}

Status MakeCurrent(int width, int height) {
  GlContext& gl = Gl();
  if (gl.ctx == nullptr) {
    gl.ctx = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 0, nullptr);
    if (gl.ctx == nullptr) return Internal("OSMesaCreateContextExt failed");
  }
  if (width > gl.width || height > gl.height) {
    gl.width = std::max(width, gl.width);
    gl.height = std::max(height, gl.height);
    gl.buffer.assign(static_cast<size_t>(gl.width) * gl.height * 4, 0);
  }
  if (!OSMesaMakeCurrent(gl.ctx, gl.buffer.data(), GL_UNSIGNED_BYTE, gl.width, gl.height)) {
    return Internal("OSMesaMakeCurrent failed");
  }
  return Status::Ok();
}

}  // namespace

struct Renderer::Impl {
  mjvScene scene;
  mjvCamera camera;
  mjvOption option;
  mjrContext context;
  int width = 0, height = 0;
};

Renderer::Renderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

Renderer::~Renderer() {
  std::lock_guard<std::mutex> lock(Gl().mu);
  mjr_freeContext(&impl_->context);
  mjv_freeScene(&impl_->scene);
}

int Renderer::width() const { return impl_->width; }
int Renderer::height() const { return impl_->height; }

StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const mjModel_* model, int multisamples) {
  // mjr_makeContext only reads the model: a shallow copy carries the sample-count override.
  mjModel shallow = *model;
  if (multisamples >= 0) shallow.vis.quality.offsamples = multisamples;
  const mjModel* m = &shallow;
  auto impl = std::make_unique<Impl>();
  impl->width = m->vis.global.offwidth;
  impl->height = m->vis.global.offheight;
  if (impl->width <= 0 || impl->height <= 0) {
    return InvalidInput("model <visual><global offwidth/offheight> must be positive");
  }
  std::lock_guard<std::mutex> lock(Gl().mu);
  GP_RETURN_IF_ERROR(MakeCurrent(impl->width, impl->height));
  mjv_defaultScene(&impl->scene);
  mjv_defaultCamera(&impl->camera);
  mjv_defaultOption(&impl->option);
  mjr_defaultContext(&impl->context);
  mjv_makeScene(m, &impl->scene, 2000);
  mjr_makeContext(m, &impl->context, mjFONTSCALE_100);
  mjr_setBuffer(mjFB_OFFSCREEN, &impl->context);
  if (impl->context.currentBuffer != mjFB_OFFSCREEN) {
    return Internal("MuJoCo offscreen buffer unavailable");
  }
  return std::unique_ptr<Renderer>(new Renderer(std::move(impl)));
}

StatusOr<RenderedView> Renderer::Render(const mjModel_* model, mjData_* data,
                                        const RenderRequest& request) {
  const mjModel* m = model;
  mjData* d = data;
  const int cam_id = mj_name2id(m, mjOBJ_CAMERA, request.camera.c_str());
  if (cam_id < 0) return NotFound("camera '" + request.camera + "' not in the model");
  std::lock_guard<std::mutex> lock(Gl().mu);
  GP_RETURN_IF_ERROR(MakeCurrent(impl_->width, impl_->height));
  mjr_setBuffer(mjFB_OFFSCREEN, &impl_->context);
  Impl& r = *impl_;
  r.camera.type = mjCAMERA_FIXED;
  r.camera.fixedcamid = cam_id;
  const mjrRect viewport = {0, 0, r.width, r.height};
  RenderedView out;
  out.width = r.width;
  out.height = r.height;
  const size_t n = static_cast<size_t>(r.width) * r.height;
  std::vector<unsigned char> buf(n * 3);
  std::vector<float> zbuf(n);

  auto flip_rows = [&](auto& img, int channels) {
    const size_t row = static_cast<size_t>(r.width) * channels;
    for (int y = 0; y < r.height / 2; ++y) {
      std::swap_ranges(img.begin() + y * row, img.begin() + (y + 1) * row,
                       img.begin() + (r.height - 1 - y) * row);
    }
  };

  if (request.rgb || request.depth) {
    mjv_updateScene(m, d, &r.option, nullptr, &r.camera, mjCAT_ALL, &r.scene);
    mjr_render(viewport, &r.scene, &r.context);
    mjr_readPixels(request.rgb ? buf.data() : nullptr, request.depth ? zbuf.data() : nullptr,
                   viewport, &r.context);
    if (request.rgb) {
      out.rgb.assign(buf.begin(), buf.end());
      flip_rows(out.rgb, 3);
    }
    if (request.depth) {
      // OpenGL z-buffer -> metres (the near/far planes MuJoCo used for this render).
      const double extent = m->stat.extent;
      const double znear = m->vis.map.znear * extent;
      const double zfar = m->vis.map.zfar * extent;
      out.depth.resize(n);
      for (size_t i = 0; i < n; ++i) {
        out.depth[i] =
            static_cast<float>(znear / (1.0 - static_cast<double>(zbuf[i]) * (1.0 - znear / zfar)));
      }
      flip_rows(out.depth, 1);
    }
  }
  if (request.segmentation) {
    r.scene.flags[mjRND_SEGMENT] = 1;
    r.scene.flags[mjRND_IDCOLOR] = 1;
    mjv_updateScene(m, d, &r.option, nullptr, &r.camera, mjCAT_ALL, &r.scene);
    mjr_render(viewport, &r.scene, &r.context);
    mjr_readPixels(buf.data(), nullptr, viewport, &r.context);
    r.scene.flags[mjRND_SEGMENT] = 0;
    r.scene.flags[mjRND_IDCOLOR] = 0;
    out.geom_id.assign(n, -1);
    for (size_t i = 0; i < n; ++i) {
      const int seg = static_cast<int>(buf[3 * i]) | (static_cast<int>(buf[3 * i + 1]) << 8) |
                      (static_cast<int>(buf[3 * i + 2]) << 16);
      const int idx = seg - 1;
      if (idx >= 0 && idx < r.scene.ngeom && r.scene.geoms[idx].objtype == mjOBJ_GEOM) {
        out.geom_id[i] = r.scene.geoms[idx].objid;
      }
    }
    flip_rows(out.geom_id, 1);
  }
  return out;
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
  const double f = 0.5 * cam.height / std::tan(m->cam_fovy[id] * M_PI / 360.0);
  cam.fx = cam.fy = f;
  cam.cx = cam.width / 2.0;
  cam.cy = cam.height / 2.0;
  // MuJoCo cam_xmat columns are the camera axes in world (x right, y up, z backward). OpenCV
  // axes: x right, y down, z forward -> flip y and z. R_cw = diag(1,-1,-1) * R_wc^T.
  const mjtNum* R = d->cam_xmat + 9 * id;  // row-major world_from_cam_gl
  const mjtNum* p = d->cam_xpos + 3 * id;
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

}  // namespace giftprep::samples

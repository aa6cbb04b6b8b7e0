#include "stages/replay/gl_context.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/osmesa.h>
#include <dlfcn.h>

#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace giftprep::replay {
namespace {

constexpr const char* kEglLibrary = "libEGL.so.1";
constexpr const char* kOsmesaLibrary = "libOSMesa.so.8";
constexpr unsigned kGlVendor = 0x1F00;
constexpr unsigned kGlRenderer = 0x1F01;
constexpr unsigned kGlVersion = 0x1F02;
constexpr int kMaxEglDevices = 32;

using GlGetStringFn = const unsigned char* (*)(unsigned);

// ---- one thread for every GL call -------------------------------------------------------------

class GlThread {
 public:
  // Runs `fn` on the GL thread and waits for it. Serialised: one task at a time.
  void Run(const std::function<void()>& fn) {
    if (started_ && std::this_thread::get_id() == thread_.get_id()) {
      fn();  // already on the GL thread (a task that calls back in)
      return;
    }
    std::lock_guard<std::mutex> serial(serial_mu_);
    std::unique_lock<std::mutex> lock(mu_);
    if (!started_) {
      // Never joined: the thread lives as long as the process (GL state has no orderly teardown
      // at exit, and a static destructor joining it could run after the GL libraries are gone).
      thread_ = std::thread([this] { Loop(); });
      thread_.detach();
      started_ = true;
    }
    task_ = &fn;
    done_ = false;
    cv_.notify_all();
    cv_.wait(lock, [this] { return done_; });
  }

 private:
  void Loop() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      cv_.wait(lock, [this] { return task_ != nullptr; });
      const std::function<void()>* task = task_;
      lock.unlock();
      (*task)();
      lock.lock();
      task_ = nullptr;
      done_ = true;
      cv_.notify_all();
    }
  }

  std::mutex serial_mu_;
  std::mutex mu_;
  std::condition_variable cv_;
  const std::function<void()>* task_ = nullptr;
  bool done_ = false;
  bool started_ = false;
  std::thread thread_;
};

// ---- the backends ---------------------------------------------------------------------------

struct OsmesaApi {
  decltype(&OSMesaCreateContextExt) create_context_ext = nullptr;
  decltype(&OSMesaMakeCurrent) make_current = nullptr;
  decltype(&OSMesaGetProcAddress) get_proc_address = nullptr;
};

struct EglApi {
  decltype(&eglGetProcAddress) get_proc_address = nullptr;
  decltype(&eglQueryString) query_string = nullptr;
  decltype(&eglInitialize) initialize = nullptr;
  decltype(&eglChooseConfig) choose_config = nullptr;
  decltype(&eglBindAPI) bind_api = nullptr;
  decltype(&eglCreateContext) create_context = nullptr;
  decltype(&eglMakeCurrent) make_current = nullptr;
  decltype(&eglGetError) get_error = nullptr;
  PFNEGLQUERYDEVICESEXTPROC query_devices = nullptr;
  PFNEGLQUERYDEVICESTRINGEXTPROC query_device_string = nullptr;
  PFNEGLGETPLATFORMDISPLAYEXTPROC get_platform_display = nullptr;
};

struct GlState {
  std::mutex mu;  // guards everything below (the GL thread runs under it too)
  bool created = false;
  GlContextInfo info;
  RenderBackend backend = RenderBackend::kAuto;
  GlGetStringFn get_string = nullptr;
  // OSMesa
  OsmesaApi osmesa;
  OSMesaContext osmesa_context = nullptr;
  std::vector<unsigned char> osmesa_buffer;
  int buffer_width = 0, buffer_height = 0;
  // EGL
  EglApi egl;
  EGLDisplay egl_display = EGL_NO_DISPLAY;
  EGLContext egl_context = EGL_NO_CONTEXT;
};

GlState& State() {
  static GlState* state = new GlState();  // never destroyed, like the GL thread
  return *state;
}
GlThread& Thread() {
  static GlThread* thread = new GlThread();
  return *thread;
}

template <typename Fn>
bool Bind(void* lib, const char* name, Fn* out) {
  *out = reinterpret_cast<Fn>(dlsym(lib, name));
  return *out != nullptr;
}

std::string DlError() {
  const char* e = dlerror();
  return e != nullptr ? e : "unknown error";
}

std::string GlString(GlGetStringFn get_string, unsigned name) {
  const unsigned char* s = get_string != nullptr ? get_string(name) : nullptr;
  return s != nullptr ? reinterpret_cast<const char*>(s) : "";
}

bool HasToken(const char* list, std::string_view token) {
  if (list == nullptr) return false;
  const std::string_view all(list);
  for (size_t at = 0; (at = all.find(token, at)) != std::string_view::npos; at += token.size()) {
    const bool starts = at == 0 || all[at - 1] == ' ';
    const size_t end = at + token.size();
    if (starts && (end == all.size() || all[end] == ' ')) return true;
  }
  return false;
}

// Loads libEGL and its entry points. `global`: make its symbols visible to MuJoCo's GL loader.
Status LoadEgl(bool global, EglApi* api, void** handle) {
  void* lib = dlopen(kEglLibrary, RTLD_NOW | (global ? RTLD_GLOBAL : RTLD_LOCAL));
  if (lib == nullptr) {
    return NotFound(std::string("replay.render.backend egl: cannot open ") + kEglLibrary + ": " +
                    DlError() + " (Debian packages libegl1, libegl-mesa0, libgl1-mesa-dri)");
  }
  const bool ok = Bind(lib, "eglGetProcAddress", &api->get_proc_address) &&
                  Bind(lib, "eglQueryString", &api->query_string) &&
                  Bind(lib, "eglInitialize", &api->initialize) &&
                  Bind(lib, "eglChooseConfig", &api->choose_config) &&
                  Bind(lib, "eglBindAPI", &api->bind_api) &&
                  Bind(lib, "eglCreateContext", &api->create_context) &&
                  Bind(lib, "eglMakeCurrent", &api->make_current) &&
                  Bind(lib, "eglGetError", &api->get_error);
  if (!ok) return Internal(std::string(kEglLibrary) + " lacks an EGL 1.4 entry point");
  api->query_devices =
      reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(api->get_proc_address("eglQueryDevicesEXT"));
  api->query_device_string = reinterpret_cast<PFNEGLQUERYDEVICESTRINGEXTPROC>(
      api->get_proc_address("eglQueryDeviceStringEXT"));
  api->get_platform_display = reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(
      api->get_proc_address("eglGetPlatformDisplayEXT"));
  *handle = lib;
  return Status::Ok();
}

// The EGL devices that are not Mesa's software device: GPUs.
std::vector<EGLDeviceEXT> HardwareDevices(const EglApi& api) {
  std::vector<EGLDeviceEXT> out;
  if (api.query_devices == nullptr || api.query_device_string == nullptr) return out;
  EGLDeviceEXT devices[kMaxEglDevices];
  EGLint n = 0;
  if (!api.query_devices(kMaxEglDevices, devices, &n)) return out;
  for (EGLint i = 0; i < n; ++i) {
    const char* ext = api.query_device_string(devices[i], EGL_EXTENSIONS);
    if (!HasToken(ext, "EGL_MESA_device_software")) out.push_back(devices[i]);
  }
  return out;
}

// A GPU is visible to this process at all (device nodes), so that `auto` only opens libEGL
// where it can pay off.
bool MayHaveGpu() {
  std::error_code ec;
  if (std::filesystem::exists("/dev/nvidiactl", ec)) return true;
  for (const auto& e : std::filesystem::directory_iterator("/dev/dri", ec)) {
    if (e.path().filename().string().rfind("renderD", 0) == 0) return true;
  }
  return false;
}

std::string EglErrorText(const EglApi& api) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "0x%04x", api.get_error != nullptr ? api.get_error() : 0);
  return buf;
}

// On the GL thread: an EGL display (a GPU device, else Mesa's surfaceless platform), a desktop
// OpenGL compatibility context (MuJoCo's renderer uses the fixed-function pipeline), current
// without a surface (MuJoCo renders into its own framebuffer object).
Status CreateEgl(GlState* s, bool device_known) {
  EglApi& api = s->egl;
  if (api.get_platform_display == nullptr) {
    return NotFound("replay.render.backend egl: eglGetPlatformDisplayEXT is unavailable");
  }
  std::vector<EGLDeviceEXT> gpus =
      device_known ? HardwareDevices(api) : std::vector<EGLDeviceEXT>{};
  const char* client_ext = api.query_string(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (!gpus.empty()) {
    s->egl_display = api.get_platform_display(EGL_PLATFORM_DEVICE_EXT, gpus.front(), nullptr);
    s->info.platform = "device";
  } else if (HasToken(client_ext, "EGL_MESA_platform_surfaceless")) {
    s->egl_display =
        api.get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    s->info.platform = "surfaceless";
  } else {
    return NotFound(
        "replay.render.backend egl: no EGL GPU device and no EGL_MESA_platform_surfaceless "
        "(client extensions: " +
        std::string(client_ext != nullptr ? client_ext : "none") + ")");
  }
  if (s->egl_display == EGL_NO_DISPLAY) {
    return Internal("EGL: eglGetPlatformDisplayEXT failed (" + EglErrorText(api) + ")");
  }
  EGLint major = 0, minor = 0;
  if (!api.initialize(s->egl_display, &major, &minor)) {
    return Internal("EGL: eglInitialize failed (" + EglErrorText(api) + ")");
  }
  EGLConfig config = nullptr;
  EGLint count = 0;
  for (EGLint surface_type : {EGL_PBUFFER_BIT, 0}) {
    const EGLint attribs[] = {EGL_RED_SIZE,
                              8,
                              EGL_GREEN_SIZE,
                              8,
                              EGL_BLUE_SIZE,
                              8,
                              EGL_ALPHA_SIZE,
                              8,
                              EGL_DEPTH_SIZE,
                              24,
                              EGL_STENCIL_SIZE,
                              8,
                              EGL_SURFACE_TYPE,
                              surface_type,
                              EGL_RENDERABLE_TYPE,
                              EGL_OPENGL_BIT,
                              EGL_NONE};
    if (api.choose_config(s->egl_display, attribs, &config, 1, &count) && count > 0) break;
  }
  if (count < 1) return Internal("EGL: no RGBA8 / depth 24 / stencil 8 OpenGL config");
  if (!api.bind_api(EGL_OPENGL_API)) {
    return Internal("EGL: eglBindAPI(EGL_OPENGL_API) failed (" + EglErrorText(api) + ")");
  }
  s->egl_context = api.create_context(s->egl_display, config, EGL_NO_CONTEXT, nullptr);
  if (s->egl_context == EGL_NO_CONTEXT) {
    return Internal("EGL: eglCreateContext failed (" + EglErrorText(api) + ")");
  }
  if (!api.make_current(s->egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, s->egl_context)) {
    return Internal("EGL: eglMakeCurrent without a surface failed (" + EglErrorText(api) + ")");
  }
  s->get_string = reinterpret_cast<GlGetStringFn>(api.get_proc_address("glGetString"));
  return Status::Ok();
}

Status LoadOsmesa(OsmesaApi* api) {
  void* lib = dlopen(kOsmesaLibrary, RTLD_NOW | RTLD_GLOBAL);
  if (lib == nullptr) {
    return NotFound(std::string("replay.render.backend osmesa: cannot open ") + kOsmesaLibrary +
                    ": " + DlError() + " (Debian package libosmesa6)");
  }
  const bool ok = Bind(lib, "OSMesaCreateContextExt", &api->create_context_ext) &&
                  Bind(lib, "OSMesaMakeCurrent", &api->make_current) &&
                  Bind(lib, "OSMesaGetProcAddress", &api->get_proc_address);
  if (!ok) return Internal(std::string(kOsmesaLibrary) + " lacks an OSMesa entry point");
  return Status::Ok();
}

// On the GL thread. OSMesa renders into a client buffer; it is grown (and re-bound, which makes
// llvmpipe re-validate its framebuffer) only when a larger one is asked for.
Status OsmesaBuffer(GlState* s, int width, int height) {
  if (s->osmesa_context != nullptr && width <= s->buffer_width && height <= s->buffer_height) {
    return Status::Ok();
  }
  s->buffer_width = std::max({width, s->buffer_width, 1});
  s->buffer_height = std::max({height, s->buffer_height, 1});
  s->osmesa_buffer.assign(static_cast<size_t>(s->buffer_width) * s->buffer_height * 4, 0);
  if (s->osmesa_context == nullptr) {
    s->osmesa_context = s->osmesa.create_context_ext(OSMESA_RGBA, 24, 8, 0, nullptr);
    if (s->osmesa_context == nullptr) return Internal("OSMesaCreateContextExt failed");
  }
  if (!s->osmesa.make_current(s->osmesa_context, s->osmesa_buffer.data(), GL_UNSIGNED_BYTE,
                              s->buffer_width, s->buffer_height)) {
    return Internal("OSMesaMakeCurrent failed");
  }
  return Status::Ok();
}

Status Create(GlState* s, RenderBackend requested) {
  RenderBackend backend = requested;
  bool device_known = false;
  void* egl_lib = nullptr;
  if (requested == RenderBackend::kAuto) {
    backend = RenderBackend::kOsmesa;
    if (MayHaveGpu()) {
      EglApi probe;
      if (LoadEgl(/*global=*/false, &probe, &egl_lib).ok() && !HardwareDevices(probe).empty()) {
        backend = RenderBackend::kEgl;
        device_known = true;
      }
    }
  } else if (requested == RenderBackend::kEgl) {
    device_known = MayHaveGpu();
  }
  Status status = Status::Ok();
  if (backend == RenderBackend::kEgl) {
    GP_RETURN_IF_ERROR(LoadEgl(/*global=*/true, &s->egl, &egl_lib));
    Thread().Run([&] { status = CreateEgl(s, device_known); });
  } else {
    GP_RETURN_IF_ERROR(LoadOsmesa(&s->osmesa));
    // MuJoCo's loader prefers eglGetProcAddress when it is visible: it must not be.
    if (dlsym(RTLD_DEFAULT, "eglGetProcAddress") != nullptr) {
      return Internal(
          "replay.render.backend osmesa: libEGL is linked into this process, so MuJoCo would bind "
          "OpenGL through EGL; use backend egl");
    }
    s->info.platform = "osmesa";
    Thread().Run([&] {
      status = OsmesaBuffer(s, 64, 64);
      s->get_string = reinterpret_cast<GlGetStringFn>(s->osmesa.get_proc_address("glGetString"));
    });
  }
  GP_RETURN_IF_ERROR(status);
  s->backend = backend;
  s->info.backend = std::string(RenderBackendName(backend));
  Thread().Run([&] {
    s->info.gl_vendor = GlString(s->get_string, kGlVendor);
    s->info.gl_renderer = GlString(s->get_string, kGlRenderer);
    s->info.gl_version = GlString(s->get_string, kGlVersion);
  });
  s->created = true;
  return Status::Ok();
}

}  // namespace

StatusOr<RenderBackend> ParseRenderBackend(std::string_view name) {
  if (name == "auto") return RenderBackend::kAuto;
  if (name == "egl") return RenderBackend::kEgl;
  if (name == "osmesa") return RenderBackend::kOsmesa;
  return InvalidInput("replay.render.backend: \"" + std::string(name) +
                      "\" is not one of auto | egl | osmesa");
}

std::string_view RenderBackendName(RenderBackend backend) {
  switch (backend) {
    case RenderBackend::kEgl:
      return "egl";
    case RenderBackend::kOsmesa:
      return "osmesa";
    case RenderBackend::kAuto:
      break;
  }
  return "auto";
}

StatusOr<GlContextInfo> EnsureGlContext(RenderBackend requested) {
  GlState& s = State();
  std::lock_guard<std::mutex> lock(s.mu);
  if (!s.created) {
    GP_RETURN_IF_ERROR(Create(&s, requested));
  } else if (requested != RenderBackend::kAuto && requested != s.backend) {
    return InvalidInput("replay.render.backend: " + std::string(RenderBackendName(requested)) +
                        " was asked for, but this process already renders with " + s.info.backend +
                        " (one backend per process)");
  }
  return s.info;
}

Status RunOnGlThread(int width, int height, const std::function<Status()>& fn) {
  GlState& s = State();
  std::lock_guard<std::mutex> lock(s.mu);
  if (!s.created) return Internal("no GL context: EnsureGlContext was not called");
  Status status = Status::Ok();
  Thread().Run([&] {
    if (s.backend == RenderBackend::kOsmesa) {
      status = OsmesaBuffer(&s, width, height);
      if (!status.ok()) return;
    }
    status = fn();
  });
  return status;
}

}  // namespace giftprep::replay

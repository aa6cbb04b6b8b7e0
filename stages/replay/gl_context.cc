#include "stages/replay/gl_context.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/osmesa.h>
#include <dlfcn.h>

#include <algorithm>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <exception>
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

// True on the GL thread: a task that calls back in (a renderer freed inside a GL task) runs
// inline instead of waiting for itself.
thread_local bool on_gl_thread = false;

class GlThread {
 public:
  // Runs `fn` on the GL thread and waits for it. Serialised: one task at a time. An exception
  // thrown by `fn` (bad_alloc) is rethrown here rather than ending the process on the GL thread.
  void Run(const std::function<void()>& fn) {
    if (on_gl_thread) {
      fn();
      return;
    }
    std::lock_guard<std::mutex> serial(serial_mu_);
    std::unique_lock<std::mutex> lock(mu_);
    if (!started_) {
      // Never joined: the thread lives as long as the process (GL state has no orderly teardown
      // at exit, and a static destructor joining it could run after the GL libraries are gone).
      std::thread([this] { Loop(); }).detach();
      started_ = true;
    }
    task_ = &fn;
    error_ = nullptr;
    done_ = false;
    cv_.notify_all();
    cv_.wait(lock, [this] { return done_; });
    if (error_) std::rethrow_exception(error_);
  }

 private:
  void Loop() {
    on_gl_thread = true;
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      cv_.wait(lock, [this] { return task_ != nullptr; });
      const std::function<void()>* task = task_;
      lock.unlock();
      std::exception_ptr error;
      try {
        (*task)();
      } catch (...) {
        error = std::current_exception();
      }
      lock.lock();
      task_ = nullptr;
      error_ = error;
      done_ = true;
      cv_.notify_all();
    }
  }

  std::mutex serial_mu_;
  std::mutex mu_;
  std::condition_variable cv_;
  const std::function<void()>* task_ = nullptr;
  std::exception_ptr error_;
  bool done_ = false;
  bool started_ = false;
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
  bool attempted = false;
  Status failure = Status::Ok();  // why the first creation failed; repeated to later callers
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
  static auto* state = new GlState();  // never destroyed, like the GL thread
  return *state;
}
GlThread& Thread() {
  static auto* thread = new GlThread();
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

// Loads libEGL and its entry points, privately: its symbols become visible to MuJoCo's GL loader
// only once a context works (PromoteEgl).
Status LoadEgl(EglApi* api) {
  void* lib = dlopen(kEglLibrary, RTLD_NOW | RTLD_LOCAL);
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
  return Status::Ok();
}

// Makes the loaded libEGL's symbols global, so that MuJoCo binds OpenGL through eglGetProcAddress.
Status PromoteEgl() {
  if (dlopen(kEglLibrary, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL) == nullptr) {
    return Internal(std::string("cannot make ") + kEglLibrary + " global: " + DlError());
  }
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
  return std::ranges::any_of(std::filesystem::directory_iterator("/dev/dri", ec),
                             [](const std::filesystem::directory_entry& e) {
                               return e.path().filename().string().starts_with("renderD");
                             });
}

std::string EglErrorText(const EglApi& api) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "0x%04x", api.get_error != nullptr ? api.get_error() : 0);
  return buf;
}

// On the GL thread: a desktop OpenGL compatibility context (MuJoCo's renderer uses the
// fixed-function pipeline) on `display`, current without a surface (MuJoCo renders into its own
// framebuffer object).
Status ContextOn(GlState* s, EGLDisplay display) {
  EglApi& api = s->egl;
  if (display == EGL_NO_DISPLAY) {
    return Internal("eglGetPlatformDisplayEXT failed (" + EglErrorText(api) + ")");
  }
  EGLint major = 0;
  EGLint minor = 0;
  if (!api.initialize(display, &major, &minor)) {
    return Internal("eglInitialize failed (" + EglErrorText(api) + ")");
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
    if (api.choose_config(display, attribs, &config, 1, &count) && count > 0) break;
  }
  if (count < 1) return Internal("no RGBA8 / depth 24 / stencil 8 OpenGL config");
  if (!api.bind_api(EGL_OPENGL_API)) {
    return Internal("eglBindAPI(EGL_OPENGL_API) failed (" + EglErrorText(api) + ")");
  }
  EGLContext context = api.create_context(display, config, EGL_NO_CONTEXT, nullptr);
  if (context == EGL_NO_CONTEXT) {
    return Internal("eglCreateContext failed (" + EglErrorText(api) + ")");
  }
  if (!api.make_current(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context)) {
    return Internal("eglMakeCurrent without a surface failed (" + EglErrorText(api) + ")");
  }
  s->egl_display = display;
  s->egl_context = context;
  s->get_string = reinterpret_cast<GlGetStringFn>(api.get_proc_address("glGetString"));
  return Status::Ok();
}

// On the GL thread: a context on a GPU (MUJOCO_EGL_DEVICE_ID picks one, as in MuJoCo's Python
// bindings; otherwise each is tried in order), else, when allowed, on Mesa's surfaceless
// platform (llvmpipe).
Status CreateEgl(GlState* s, bool look_for_gpus, bool allow_surfaceless) {
  EglApi& api = s->egl;
  if (api.get_platform_display == nullptr) {
    return NotFound("eglGetPlatformDisplayEXT is unavailable");
  }
  std::vector<EGLDeviceEXT> gpus =
      look_for_gpus ? HardwareDevices(api) : std::vector<EGLDeviceEXT>{};
  std::string tried;
  if (const char* id = std::getenv("MUJOCO_EGL_DEVICE_ID"); id != nullptr && !gpus.empty()) {
    char* end = nullptr;
    const int64_t index = std::strtoll(id, &end, 10);
    if (end == id || *end != '\0' || index < 0 || index >= static_cast<int64_t>(gpus.size())) {
      return InvalidInput("MUJOCO_EGL_DEVICE_ID=" + std::string(id) + ": not one of the " +
                          std::to_string(gpus.size()) + " EGL GPU device(s) 0.." +
                          std::to_string(gpus.size() - 1));
    }
    gpus = {gpus[static_cast<size_t>(index)]};
  }
  for (size_t i = 0; i < gpus.size(); ++i) {
    Status st = ContextOn(s, api.get_platform_display(EGL_PLATFORM_DEVICE_EXT, gpus[i], nullptr));
    if (st.ok()) {
      s->info.platform = "device";
      return st;
    }
    tried += "; GPU device " + std::to_string(i) + ": " + st.message();
  }
  if (!allow_surfaceless) return NotFound("no usable EGL GPU device" + tried);
  const char* client_ext = api.query_string(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (!HasToken(client_ext, "EGL_MESA_platform_surfaceless")) {
    return NotFound("no usable EGL GPU device and no EGL_MESA_platform_surfaceless" + tried);
  }
  Status st = ContextOn(
      s, api.get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr));
  if (!st.ok()) return Internal("EGL surfaceless: " + st.message() + tried);
  s->info.platform = "surfaceless";
  return st;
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
  const int w = std::max({width, s->buffer_width, 1});
  const int h = std::max({height, s->buffer_height, 1});
  std::vector<unsigned char> buffer(static_cast<size_t>(w) * static_cast<size_t>(h) * 4, 0);
  if (s->osmesa_context == nullptr) {
    s->osmesa_context = s->osmesa.create_context_ext(OSMESA_RGBA, 24, 8, 0, nullptr);
    if (s->osmesa_context == nullptr) return Internal("OSMesaCreateContextExt failed");
  }
  // The context is re-bound before the old buffer is freed, so it never points at freed memory.
  if (!s->osmesa.make_current(s->osmesa_context, buffer.data(), GL_UNSIGNED_BYTE, w, h)) {
    return Internal("OSMesaMakeCurrent failed for a " + std::to_string(w) + "x" +
                    std::to_string(h) + " buffer");
  }
  s->osmesa_buffer.swap(buffer);
  s->buffer_width = w;
  s->buffer_height = h;
  return Status::Ok();
}

Status CreateOsmesa(GlState* s) {
  GP_RETURN_IF_ERROR(LoadOsmesa(&s->osmesa));
  // MuJoCo's loader prefers eglGetProcAddress when it is visible: it must not be.
  if (dlsym(RTLD_DEFAULT, "eglGetProcAddress") != nullptr) {
    return Internal(
        "replay.render.backend osmesa: libEGL is linked into this process, so MuJoCo would bind "
        "OpenGL through EGL; use backend egl");
  }
  Status status = Status::Ok();
  Thread().Run([&] {
    status = OsmesaBuffer(s, 64, 64);
    s->get_string = reinterpret_cast<GlGetStringFn>(s->osmesa.get_proc_address("glGetString"));
  });
  GP_RETURN_IF_ERROR(status);
  s->info.platform = "osmesa";
  s->backend = RenderBackend::kOsmesa;
  return Status::Ok();
}

// EGL with its library private until a context works; then MuJoCo may see it.
Status TryEgl(GlState* s, bool look_for_gpus, bool allow_surfaceless) {
  GP_RETURN_IF_ERROR(LoadEgl(&s->egl));
  Status status = Status::Ok();
  Thread().Run([&] { status = CreateEgl(s, look_for_gpus, allow_surfaceless); });
  GP_RETURN_IF_ERROR(status);
  GP_RETURN_IF_ERROR(PromoteEgl());
  s->backend = RenderBackend::kEgl;
  return Status::Ok();
}

Status Create(GlState* s, RenderBackend requested) {
  if (requested == RenderBackend::kEgl) {
    Status st = TryEgl(s, MayHaveGpu(), /*allow_surfaceless=*/true);
    if (!st.ok()) return st.WithContext("replay.render.backend egl");
  } else if (requested == RenderBackend::kAuto && MayHaveGpu()) {
    // A GPU, if EGL reaches one; a failure (no device, a broken driver) leaves OSMesa. libEGL
    // stays private then, so MuJoCo still binds OpenGL through OSMesa.
    if (!TryEgl(s, /*look_for_gpus=*/true, /*allow_surfaceless=*/false).ok()) {
      GP_RETURN_IF_ERROR(CreateOsmesa(s));
    }
  } else {
    GP_RETURN_IF_ERROR(CreateOsmesa(s));
  }
  s->info.backend = std::string(RenderBackendName(s->backend));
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
  if (!s.attempted) {
    s.attempted = true;
    s.failure = Create(&s, requested);
  }
  if (!s.created) return s.failure;
  if (requested != RenderBackend::kAuto && requested != s.backend) {
    return InvalidInput("replay.render.backend: " + std::string(RenderBackendName(requested)) +
                        " was asked for, but this process already renders with " + s.info.backend +
                        " (one backend per process)");
  }
  return s.info;
}

Status RunOnGlThread(int width, int height, const std::function<Status()>& fn) {
  GlState& s = State();
  // From inside a GL task (its caller holds the lock and waits): run inline.
  if (on_gl_thread) return fn();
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

// The process's OpenGL context for MuJoCo's offscreen renderer, on one of two headless backends:
//   osmesa  Mesa's software rasteriser into a client buffer (libOSMesa.so.8);
//   egl     EGL without a window: on a GPU through EGL_EXT_platform_device, on a CPU through Mesa's
//           surfaceless platform (llvmpipe).
// `auto` takes EGL when the machine has a hardware EGL device (a GPU) and OSMesa otherwise.
//
// Why one context, one thread and one backend per process:
//   - MuJoCo binds its GL entry points once per process (mjGladLoadGL), looking up whichever
//     *GetProcAddress is visible globally, eglGetProcAddress first. The chosen backend's library
//     is therefore loaded RTLD_GLOBAL and the other one never is: a process cannot switch.
//   - A GL context is current on one thread at a time, and EGL refuses to make a context current
//     on a second thread while the first holds it. Every GL call (context creation, rendering,
//     freeing) therefore runs on one GL thread owned here; callers block until it is done.
// Neither EGL's nor OSMesa's headers leak out of gl_context.cc; the libraries are opened at run
// time, so the build links neither.
#pragma once

#include <functional>
#include <string>
#include <string_view>

#include "pipeline/status.h"

namespace giftprep::replay {

enum class RenderBackend { kAuto, kEgl, kOsmesa };

// "auto" | "egl" | "osmesa".
[[nodiscard]] StatusOr<RenderBackend> ParseRenderBackend(std::string_view name);
std::string_view RenderBackendName(RenderBackend backend);

// What the context runs on, recorded in every episode artifact.
struct GlContextInfo {
  std::string backend;      // "egl" | "osmesa" (auto resolved)
  std::string platform;     // "device" | "surfaceless" | "osmesa"
  std::string gl_vendor;    // glGetString(GL_VENDOR)
  std::string gl_renderer;  // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string gl_version;
};

// Creates the context on the first call (the backend is fixed from then on) and returns what it
// runs on. A later call asking for another explicit backend fails, naming both. `auto` accepts
// whichever backend the process already has.
[[nodiscard]] StatusOr<GlContextInfo> EnsureGlContext(RenderBackend requested);

// Runs `fn` on the GL thread with the context current, with the offscreen window buffer at least
// `width` x `height` (OSMesa renders into a client buffer of that size; EGL needs none). Calls
// are serialised. EnsureGlContext must have succeeded.
[[nodiscard]] Status RunOnGlThread(int width, int height, const std::function<Status()>& fn);

}  // namespace giftprep::replay

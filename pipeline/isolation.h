// Running code that a corrupt input can crash inside a third-party library (libhdf5 reading a
// damaged attribute dereferences garbage; no status comes back, the process dies). The code runs
// first in a forked child; only when the child finishes does the caller run it for real. The
// child runs exactly the code the caller will run on the same bytes, so the verdict carries over,
// and a crash or hang costs the child, never the engine and the work it holds.
#pragma once

#include <functional>
#include <string>

#include "pipeline/status.h"

namespace giftprep {

struct IsolatedRunOptions {
  // A child still running after this long is killed and reported as hung. Generous: reading a
  // few hundred MB of compressed images takes seconds, a library loop on a corrupt file forever.
  double timeout_s = 300.0;
};

// Runs `work` in a forked child process and waits for it. Ok when the child returned from `work`
// (whatever `work` concluded: the caller learns that from its own run); an error naming `what`
// when the child was killed by a signal, exited abnormally, or ran past the timeout.
//
// The child is a copy of a possibly multi-threaded process holding only the calling thread: `work`
// must not take locks another thread may hold at the fork (the caller holds them instead), and it
// must not write to shared state (its writes are lost with the child anyway).
[[nodiscard]] Status RunIsolated(const std::function<void()>& work, const std::string& what,
                                 const IsolatedRunOptions& options = {});

}  // namespace giftprep

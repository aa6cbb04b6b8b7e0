// One way to spread independent items over threads, for the engine's episodes and for stages
// that fan out internally (the report's per-episode checks and thumbnails).
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>

#include "pipeline/status.h"

namespace giftprep {

// Runs fn(0) ... fn(n - 1) on up to `jobs` threads, the calling thread being one of them; items
// start in index order. Once `*stop` is true no further item starts (the running ones finish).
// An exception thrown by fn ends only its own item: the others still run, and the first
// exception's message comes back as an internal error.
[[nodiscard]] Status ParallelFor(size_t n, size_t jobs, const std::function<void(size_t)>& fn,
                                 const std::atomic<bool>* stop = nullptr);

}  // namespace giftprep

// Content hashing (xxHash XXH3-128). Digests are 32 lowercase hex characters.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

#include "pipeline/status.h"

namespace giftprep {

// Streaming hasher. Each Add() of a field is length-prefixed so ("ab","c") != ("a","bc").
class Hasher {
 public:
  Hasher();
  ~Hasher();
  // A copy continues from the same state: what a shared prefix was hashed into once.
  Hasher(const Hasher& other);
  Hasher& operator=(const Hasher&) = delete;
  // Forgets what was hashed and continues from `prefix`'s state, reusing this one's memory.
  void ContinueFrom(const Hasher& prefix);

  Hasher& AddField(std::string_view bytes);
  Hasher& AddRaw(const void* data, size_t size);
  std::string HexDigest() const;

 private:
  void* state_;  // XXH3_state_t*, kept opaque so xxhash.h stays out of every includer
};

std::string HashBytes(std::string_view bytes);

// Reads the whole file in blocks; errors name the path.
[[nodiscard]] StatusOr<std::string> HashFile(const std::filesystem::path& path);

}  // namespace giftprep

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
  Hasher(const Hasher&) = delete;
  Hasher& operator=(const Hasher&) = delete;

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

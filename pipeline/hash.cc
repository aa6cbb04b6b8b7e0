#include "pipeline/hash.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <xxhash.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <memory>

namespace giftprep {

namespace {
std::string ToHex(XXH128_hash_t h) {
  XXH128_canonical_t c;
  XXH128_canonicalFromHash(&c, h);
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out(32, '0');
  for (size_t i = 0; i < 16; ++i) {
    out[2 * i] = kDigits[c.digest[i] >> 4];
    out[2 * i + 1] = kDigits[c.digest[i] & 15];
  }
  return out;
}
}  // namespace

Hasher::Hasher() : state_(XXH3_createState()) {
  XXH3_128bits_reset(static_cast<XXH3_state_t*>(state_));
}
Hasher::Hasher(const Hasher& other) : state_(XXH3_createState()) { ContinueFrom(other); }
void Hasher::ContinueFrom(const Hasher& prefix) {
  XXH3_copyState(static_cast<XXH3_state_t*>(state_),
                 static_cast<const XXH3_state_t*>(prefix.state_));
}

Hasher::~Hasher() { XXH3_freeState(static_cast<XXH3_state_t*>(state_)); }

Hasher& Hasher::AddRaw(const void* data, size_t size) {
  XXH3_128bits_update(static_cast<XXH3_state_t*>(state_), data, size);
  return *this;
}

Hasher& Hasher::AddField(std::string_view bytes) {
  const uint64_t n = bytes.size();
  AddRaw(&n, sizeof(n));
  return AddRaw(bytes.data(), bytes.size());
}

std::string Hasher::HexDigest() const {
  return ToHex(XXH3_128bits_digest(static_cast<XXH3_state_t*>(state_)));
}

std::string HashBytes(std::string_view bytes) {
  return ToHex(XXH3_128bits(bytes.data(), bytes.size()));
}

StatusOr<std::string> HashFile(const std::filesystem::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError(path.string() + ": cannot open: " + std::strerror(errno));
  Hasher hasher;
  // Sized by the file (a small file gets a small buffer) and not zero-filled: a dataset stage
  // hashes tens of thousands of small files, and clearing 1 MiB for each dominated its run.
  struct stat st {};
  const size_t size_hint =
      ::fstat(fd, &st) == 0 && st.st_size > 0 ? static_cast<size_t>(st.st_size) + 1 : 0;
  const size_t capacity = std::clamp<size_t>(size_hint, size_t{4096}, size_t{1} << 20);
  const std::unique_ptr<char[]> buffer = std::make_unique_for_overwrite<char[]>(capacity);
  while (true) {
    const ssize_t n = ::read(fd, buffer.get(), capacity);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      return IoError(path.string() + ": read failed: " + std::strerror(err));
    }
    if (n == 0) break;
    hasher.AddRaw(buffer.get(), static_cast<size_t>(n));
  }
  ::close(fd);
  return hasher.HexDigest();
}

}  // namespace giftprep

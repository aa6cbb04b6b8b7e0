// RoboCasa365's per-episode files on arbitrary bytes: the .npz reader (zip members, .npy headers
// and data) and the gzip reader for model.xml.gz, and RoboCasa's ep_meta JSON. An input is read as
// all three; each must return a value or an error, never crash, hang or allocate past its bounds.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "stages/replay/robocasa_files.h"
#include "stages/replay/robocasa_meta.h"
#include "tests/fuzz/fuzz_support.h"

namespace replay = giftprep::replay;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = giftprep::fuzz::ScratchDir("robocasa_files");
  const std::filesystem::path path = dir / "input";
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  if (!giftprep::fuzz::WriteBytes(path, bytes)) std::abort();

  constexpr size_t kMaxValues = size_t{1} << 20;
  auto matrix = replay::ReadNpzMatrix(path.string(), "states", kMaxValues);
  if (matrix.ok() &&
      (matrix->data.size() != matrix->rows * matrix->cols || matrix->data.size() > kMaxValues)) {
    std::abort();  // a matrix that disagrees with its own shape or its bound
  }
  constexpr size_t kMaxBytes = size_t{1} << 20;
  auto text = replay::ReadGzipFile(path.string(), kMaxBytes);
  if (text.ok() && text->size() > kMaxBytes) std::abort();
  auto meta = replay::ParseRoboCasaEpMeta(bytes, "ep_meta.json");
  if (meta.ok()) (void)replay::DescribeRoboCasaEpMeta(*meta);
  return 0;
}

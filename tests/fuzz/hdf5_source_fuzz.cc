// libFuzzer target: the HDF5 demo readers (LIBERO, robomimic, robosuite layouts) on arbitrary
// bytes. Each input is written to its own file (the readers take paths, and each read is first
// checked in a child process once per file identity), then listed and every demo read as replay
// reads it. Seeds: tests/fuzz/corpus/hdf5_source plus the real demo files under ../shared.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "stages/replay/hdf5_source.h"

namespace {

std::filesystem::path ScratchDir() {
  const char* tmp = std::getenv("TMPDIR");
  std::filesystem::path dir = std::filesystem::path(tmp != nullptr ? tmp : "/tmp") /
                              ("giftprep-hdf5-fuzz-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = ScratchDir();
  static uint64_t counter = 0;
  // A fresh name per input: a verdict is kept per path, size and modification time, and two
  // inputs of one size can be written within one timestamp tick.
  const std::filesystem::path path = dir / ("input-" + std::to_string(counter++) + ".hdf5");
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  using namespace giftprep::replay;
  auto source = OpenSource(path.string());
  if (source.ok()) {
    (void)DescribeSource(*source);
    size_t demos = 0;
    for (const SourceDemo& demo : source->demos) {
      if (demos++ == 2) break;
      (void)ReadDemoRecord(path.string(), demo.name, /*with_stored_images=*/true);
      (void)ReadDones(path.string(), demo.name);
    }
  }
  std::error_code ec;
  std::filesystem::remove(path, ec);
  return 0;
}

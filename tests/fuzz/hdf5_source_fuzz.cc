// HDF5 demonstration reader (stages/replay/hdf5_source.h) on arbitrary file bytes: OpenSource,
// the description `inspect` prints, and the first demo's record as replay reads it. A file
// libhdf5 itself crashes on must come back as an error from the checking process, never as a
// crash of this one.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "stages/replay/hdf5_source.h"
#include "tests/fuzz/fuzz_support.h"

namespace replay = giftprep::replay;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = giftprep::fuzz::ScratchDir("hdf5_source");
  // A new name per input: the reader checks each (path, size, mtime) once per process, and two
  // inputs of one size written within the clock's resolution would otherwise share that check.
  static uint64_t input_number = 0;
  const std::filesystem::path path = dir / ("input-" + std::to_string(input_number++) + ".hdf5");
  if (!giftprep::fuzz::WriteBytes(path, {reinterpret_cast<const char*>(data), size})) std::abort();

  // Two reads, so two checking processes per input (a fork of this sanitized process is what
  // costs here): the listing, and everything replay and the PSNR check read of the first demo.
  auto source = replay::OpenSource(path.string());
  if (source.ok()) {
    (void)replay::DescribeSource(*source);
    if (!source->demos.empty()) {
      const replay::SourceDemo& demo = source->demos.front();
      auto record = replay::ReadDemoRecord(path.string(), demo.name, {.read = true});
      if (record.ok() &&
          (record->states.rows != demo.frames || record->states.cols != demo.state_width ||
           record->states.data.size() != record->states.rows * record->states.cols ||
           record->actions.rows != record->states.rows)) {
        std::abort();  // a record that disagrees with the shapes OpenSource reported
      }
      if (record.ok()) {
        for (const auto& [key, images] : record->stored_images) {
          if (images.data.size() !=
              images.frames * images.height * images.width * images.channels) {
            std::abort();
          }
        }
      }
    }
  }
  std::error_code ec;
  std::filesystem::remove(path, ec);
  return 0;
}

// safetensors reader (pipeline/tensor_file.h) on arbitrary file bytes: SafetensorsFile::Open, then
// every tensor read back, and a file that opens written again and reopened with the same entries.
#include <cstdint>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "pipeline/tensor_file.h"
#include "tests/fuzz/fuzz_support.h"

using giftprep::DType;
using giftprep::SafetensorsFile;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::filesystem::path dir = giftprep::fuzz::ScratchDir("safetensors");
  const std::filesystem::path path = dir / "input.safetensors";
  if (!giftprep::fuzz::WriteBytes(path, {reinterpret_cast<const char*>(data), size})) std::abort();
  auto file = SafetensorsFile::Open(path);
  if (!file.ok()) return 0;

  std::vector<giftprep::TensorView> views;
  uint64_t checksum = 0;
  for (const auto& [name, entry] : file->entries()) {
    auto bytes = file->Bytes(name, entry.dtype, entry.shape);
    if (!bytes.ok()) std::abort();  // an entry Open accepted must be readable as declared
    for (const std::byte b : *bytes) checksum += static_cast<uint8_t>(b);
    if (entry.dtype == DType::kF32) {
      auto floats = file->Read<float>(name, entry.shape);
      if (!floats.ok() || floats->size() * sizeof(float) != bytes->size()) std::abort();
    }
    views.push_back({name, entry.dtype, entry.shape, bytes->data(), bytes->size()});
  }
  (void)checksum;

  const std::filesystem::path copy = dir / "copy.safetensors";
  if (!giftprep::WriteSafetensors(copy, views, file->metadata()).ok()) return 0;
  auto reopened = SafetensorsFile::Open(copy);
  if (!reopened.ok() || reopened->entries().size() != file->entries().size() ||
      reopened->metadata() != file->metadata()) {
    std::abort();  // the writer produced a file its own reader refuses
  }
  return 0;
}

// An RGB-D episode folder (schemas/rgbd_episode) through the real ingest stage: episode.json,
// camera.json, robot.jsonl, extrinsics.jsonl, labels and masks, read by IngestStage::RunEpisode
// into an episode artifact in a scratch folder. The input packs the folder's files; see
// rgbd_folder.h.
#include <cstdint>

#include "tests/fuzz/fuzz_support.h"
#include "tests/fuzz/rgbd_folder.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::filesystem::path root = giftprep::fuzz::ScratchDir("rgbd_episode");
  (void)giftprep::fuzz::IngestPackedFolder({reinterpret_cast<const char*>(data), size}, root);
  return 0;
}

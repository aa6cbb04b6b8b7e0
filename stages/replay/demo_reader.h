// What replay reads of one demo, whatever the source kind: a DemoRecord (hdf5_source.h) with the
// states, actions, model XML, rewards / dones, stored images and the file's metadata, read in
// one go. Each source kind that replays in MuJoCo has one reader here; replay looks it up by the
// episode's `sources[].kind` and never reads a source format itself. A new kind (a LeRobot-layout
// RoboCasa dataset, say) adds its reader to the table in demo_reader.cc, and replay schedules it.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"
#include "stages/replay/hdf5_source.h"

namespace giftprep::replay {

// Reads one episode's demo, and the source's recorded camera images that `stored_images` asks for.
using DemoReader = StatusOr<DemoRecord> (*)(const EpisodeRef& episode,
                                            const StoredImageRequest& stored_images);

// The source kinds that have a reader, in table order.
std::vector<std::string> DemoSourceKinds();

// The files the episode's reader reads besides its source file (RoboCasa365: the episode's model,
// metadata, parquet and videos), for the fingerprint.
std::vector<std::filesystem::path> DemoOtherInputs(const EpisodeRef& episode);

// The episode's demo, read by the reader of its source kind; InvalidInput naming the kind when
// there is none.
[[nodiscard]] StatusOr<DemoRecord> ReadDemo(const EpisodeRef& episode,
                                            const StoredImageRequest& stored_images);

}  // namespace giftprep::replay

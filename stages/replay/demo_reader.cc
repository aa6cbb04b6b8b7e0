#include "stages/replay/demo_reader.h"

#include <iterator>

#include "stages/replay/robocasa_source.h"

namespace giftprep::replay {
namespace {

// sim_hdf5: one demo group of a LIBERO / robomimic / robosuite HDF5 file.
StatusOr<DemoRecord> ReadHdf5Demo(const EpisodeRef& episode,
                                  const StoredImageRequest& stored_images) {
  const std::string path = episode.source_path.string();
  if (episode.item.empty()) {
    // The listing keeps a file it could not open as one episode; its error is the reason.
    GP_RETURN_IF_ERROR(OpenSource(path).status());
    return InvalidInput(path + ": holds no demo group under /data (nothing to replay)");
  }
  return ReadDemoRecord(path, episode.item, stored_images);
}

// A source file holds the whole demo (HDF5).
std::vector<std::filesystem::path> NoOtherInputs(const EpisodeRef& /*episode*/) { return {}; }

struct ReaderEntry {
  const char* source_kind;
  DemoReader read;
  // The files the reader reads besides the episode's source file.
  std::vector<std::filesystem::path> (*other_inputs)(const EpisodeRef& episode);
};

constexpr ReaderEntry kReaders[] = {
    {"sim_hdf5", &ReadHdf5Demo, &NoOtherInputs},
    {"robocasa_lerobot", &ReadRoboCasaEpisode, &RoboCasaEpisodeInputs}};

}  // namespace

std::vector<std::string> DemoSourceKinds() {
  std::vector<std::string> kinds;
  for (const ReaderEntry& r : kReaders) kinds.emplace_back(r.source_kind);
  return kinds;
}

std::vector<std::filesystem::path> DemoOtherInputs(const EpisodeRef& episode) {
  for (const ReaderEntry& r : kReaders) {
    if (episode.source_kind() == r.source_kind) return r.other_inputs(episode);
  }
  return {};
}

StatusOr<DemoRecord> ReadDemo(const EpisodeRef& episode, const StoredImageRequest& stored_images) {
  const std::string& kind = episode.source_kind();
  for (const ReaderEntry& r : kReaders) {
    if (kind == r.source_kind) return r.read(episode, stored_images);
  }
  return InvalidInput("sources." + episode.source_name() +
                      ".kind: replay has no demo reader for '" + kind + "'");
}

}  // namespace giftprep::replay

#include "stages/replay/demo_reader.h"

#include <iterator>

namespace giftprep::replay {
namespace {

// sim_hdf5: one demo group of a LIBERO / robomimic / robosuite HDF5 file.
StatusOr<DemoRecord> ReadHdf5Demo(const EpisodeRef& episode, bool stored_images) {
  const std::string path = episode.source_path.string();
  if (episode.item.empty()) {
    // The listing keeps a file it could not open as one episode; its error is the reason.
    GP_RETURN_IF_ERROR(OpenSource(path).status());
    return InvalidInput(path + ": holds no demo group under /data (nothing to replay)");
  }
  return ReadDemoRecord(path, episode.item, stored_images);
}

struct ReaderEntry {
  const char* source_kind;
  DemoReader read;
};

constexpr ReaderEntry kReaders[] = {{"sim_hdf5", &ReadHdf5Demo}};

}  // namespace

std::vector<std::string> DemoSourceKinds() {
  std::vector<std::string> kinds;
  for (const ReaderEntry& r : kReaders) kinds.emplace_back(r.source_kind);
  return kinds;
}

StatusOr<DemoRecord> ReadDemo(const EpisodeRef& episode, bool stored_images) {
  const std::string& kind = episode.source_kind();
  for (const ReaderEntry& r : kReaders) {
    if (kind == r.source_kind) return r.read(episode, stored_images);
  }
  return InvalidInput("sources." + episode.source_name() +
                      ".kind: replay has no demo reader for '" + kind + "'");
}

}  // namespace giftprep::replay

#include "stages/ingest/ingest_options.h"

#include "pipeline/options.h"

namespace giftprep::ingest {
namespace {

const options::FieldTable<IngestOptions>& Table() {
  static const options::FieldTable<IngestOptions> kTable(
      "ingest", "Ingest of RGB-D episode folders (schemas/rgbd_episode).");
  return kTable;
}

}  // namespace

nlohmann::json IngestOptionsSchema() { return Table().Schema(); }

StatusOr<IngestOptions> ParseIngestOptions(const nlohmann::json& section) {
  return Table().Parse(section);
}

}  // namespace giftprep::ingest

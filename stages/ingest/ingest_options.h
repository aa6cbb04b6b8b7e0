// The `ingest:` section of giftprep.yaml. It has no keys yet: everything ingest reads comes with
// each RGB-D episode folder (schemas/rgbd_episode) or its `sources[]` entry. The section is still
// declared through a field table (pipeline/options.h), so that a key added later gets its schema,
// default and parse from one place like every other stage's.
#pragma once

#include <nlohmann/json.hpp>

#include "pipeline/status.h"

namespace giftprep::ingest {

struct IngestOptions {};

// JSON Schema of the section: a mapping without keys.
nlohmann::json IngestOptionsSchema();

// Reads the resolved section (a mapping).
[[nodiscard]] StatusOr<IngestOptions> ParseIngestOptions(const nlohmann::json& section);

}  // namespace giftprep::ingest

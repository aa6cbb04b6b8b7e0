// Source kind `sim_hdf5`: every demo inside the matching HDF5 files (LIBERO, robomimic, robosuite)
// is one episode, with id "<source>/<task>/<demo>". <task> is the file's path below the source
// folder without its extension and without a trailing "_demo" (LIBERO names files
// `<task>_demo.hdf5`); a file named `demo.hdf5` (robosuite collection) takes its folder's name.
//
// Decision: a file that does not open as a demo file is still listed, as the single episode
// "<source>/<task>" with no demo, so that replay fails for that item with the reader's message
// and the other files' episodes are built (one bad file does not stop a make).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/registry.h"

namespace giftprep::replay {

// The source-entry keys every kind replay reads takes (asset_roots, missing_assets, entities,
// instruction, cameras, image_convention), as JSON Schema properties with these descriptions.
struct ReplaySourceDocs {
  std::string asset_roots;
  std::string entities;
  std::string instruction;
  std::string image_convention;
};
nlohmann::json ReplaySourceProperties(const ReplaySourceDocs& docs);

std::unique_ptr<SourceAdapter> MakeSimHdf5SourceAdapter();

}  // namespace giftprep::replay

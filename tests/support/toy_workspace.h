// Builds small workspaces for the test stages: N source files and a giftprep.yaml.
#pragma once

#include <filesystem>
#include <string>

namespace giftprep::testing {

// Writes DIR/data/ep_<i>.txt (i = 0..n-1, zero-padded to 2 digits) and DIR/giftprep.yaml with one
// `files` source named `demos` (ids demos/ep_00, ...), followed by `extra_yaml`.
void MakeToyWorkspace(const std::filesystem::path& dir, int n, const std::string& extra_yaml = "");

// Rewrites giftprep.yaml with the same source and a new `extra_yaml` tail.
void SetToyConfig(const std::filesystem::path& dir, const std::string& extra_yaml);

}  // namespace giftprep::testing

// Test-only stages that exercise the engine before the real ones exist. Not part of the shipped
// CLI. Their outputs are deterministic functions of their inputs, so tests can recompute them.
//
// Fault injection through the environment (never through config, which would enter fingerprints):
//   GIFTPREP_TEST_FAIL=stage:glob[,stage:glob]  the stage fails for matching episodes
//   GIFTPREP_TEST_SLEEP_MS=N                    every stage run sleeps N ms (crash tests)
//   GIFTPREP_TEST_FRAMES=N                      chain stages report N frames of in-item progress
//   GIFTPREP_TEST_FRAME_MS=M                    ... taking M ms each (default 1)
//   GIFTPREP_TEST_CODE_VERSION=stage:N          overrides a stage's code version
//   GIFTPREP_TEST_LAYOUT=bench                  six per-episode stages s1..s6 and a dataset stage
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "pipeline/registry.h"

namespace giftprep::testing {

// Default layout: alpha (reads the source; config alpha.factor) -> beta (config beta.offset)
// -> gamma, and the dataset stage `summary` over gamma.
[[nodiscard]] Status RegisterTestStages(Registry& registry);
// The episodes the last run of `summary` in this process read (the others it took from its last
// index.txt, their inputs unchanged).
std::vector<std::string>& SummaryEpisodesRead();

// Parts for registries with several source kinds, which each test assembles itself.
//
// The `files` kind under another name: the same episodes, listed for a second kind.
std::unique_ptr<SourceAdapter> MakeRenamedFilesAdapter(std::string kind);
// A stage that provides the episode artifact for `source_kinds`: `episode.json` is
// "<name> in=<digest of the source file>\n". With `provides_episode` false it writes the same file
// without the role, a decoy that RootArtifact must pass over.
std::unique_ptr<Stage> MakeProviderStage(std::string name, std::vector<std::string> source_kinds,
                                         bool provides_episode = true);
// A stage that reads the episode artifact through RootArtifact: `out.txt` is
// "<name> read <episode.json>"; it fails when its upstream holds no artifact for the episode.
std::unique_ptr<Stage> MakeArtifactReaderStage(std::string name, std::vector<std::string> upstream,
                                               std::vector<std::string> source_kinds = {});
// A dataset stage over `upstream` whose `index.txt` has "<episode> <its episode.json>" for each
// episode, found through RootArtifact.
std::unique_ptr<Stage> MakeArtifactIndexStage(std::string name, std::vector<std::string> upstream);

}  // namespace giftprep::testing

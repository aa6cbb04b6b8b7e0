// The dataset validation report (schemas/report): what a researcher reads before
// spending GPU-days on a training run.
//
// Two stages. `report_episode` (per episode) measures each episode's artifacts, before any
// threshold, into <output_dir>/report/episodes/<episode id>/measurements.json; it is cached like
// any stage, so re-annotating one episode re-measures only that one. `report` (dataset) applies
// the `report:` thresholds, re-hashes every committed artifact and cache file against the
// digests recorded when they were built, checks cache/index.json, compares with its own previous
// report.json (drift) and writes report.json + a self-contained report.html into
// <output_dir>/report/. `giftprep report` forces the dataset stage, so every call re-verifies.
#pragma once

#include <memory>

#include "pipeline/registry.h"
#include "pipeline/stage.h"

namespace giftprep::report {

inline constexpr int kReportCodeVersion = 2;

// Upstream stages that are used when the registry has them (the episode artifact of recordings;
// estimated object poses with their fit quality).
inline constexpr const char* kOptionalUpstream[] = {"ingest", "object_poses"};

std::unique_ptr<Stage> MakeReportEpisodeStage(const Registry& registry);
std::unique_ptr<Stage> MakeReportStage(const Registry& registry);

}  // namespace giftprep::report

// Per-episode measurements for the validation report (the `report_episode` stage): everything the
// checks need, read from the episode's committed artifacts, before any threshold is applied. The
// result is cached per episode, so re-annotating one episode re-measures only that one and a
// threshold change reruns only the dataset stage. Format: schemas/report (report_episode).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/stage.h"

namespace giftprep::report {

inline constexpr int kMeasureSchemaVersion = 1;

// Histogram of one token channel: `bins` equal bins over [lo, hi), plus under / overflow.
struct ChannelBins {
  double lo;
  double hi;
  int bins;
};
// Channel 0 (role) is an integer 0..4, channel 19 (f) is -1, 0 or 1; the rest are metres or
// rotation-matrix entries, which a tabletop keeps inside [-1, 1].
ChannelBins TokenChannelBins(int channel);
inline constexpr int kTokenChannels = 20;
const char* TokenChannelName(int channel);
// The channel in words, for chart titles: "rotation of slot k in the anchor frame, entry 4".
std::string TokenChannelLabel(int channel);

// Goal-mask area fractions: bin 0 holds empty frames (area 0), bins 1..kAreaLogBins are
// log10-spaced from 1e-4 to 1 (kAreaBinsPerDecade per decade; smaller non-zero areas go to bin 1).
inline constexpr int kAreaBinsPerDecade = 6;
inline constexpr int kAreaLogBins = 4 * kAreaBinsPerDecade;
int AreaBin(double fraction);
// Lower edge of bin `b` >= 1.
double AreaBinLow(int b);

struct MeasureOptions {
  double saturation_level = 0.99;  // report.features.saturation_level
  int max_track_points = 64;       // pose-track samples kept for the plots
};

// Measures one episode from its upstream artifacts (keys: stage names; the episode artifact comes
// from replay or ingest). Never fails on bad data: what cannot be read is recorded under
// `problems` (schema_conformance, frame_counts, cache_integrity) and the checks that needed it
// record why they did not run. Returns null when the episode has no episode artifact at all.
nlohmann::json MeasureEpisode(const std::string& episode_id,
                              const std::map<std::string, UpstreamOutputs>& upstream,
                              const MeasureOptions& options);

}  // namespace giftprep::report

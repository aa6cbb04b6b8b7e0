// report.html: one self-contained page (inline CSS, inline SVG, thumbnails as data: URIs, no
// script) rendered from report.json. Every string from the data goes through Escape (html.h).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace giftprep::report {

struct EpisodeCard {
  std::string episode_id;
  std::string instruction;
  bool failing = false;
  std::vector<std::string> failing_checks;
  std::string camera;
  int64_t frame = -1;
  std::string frame_kind;  // "anchor frame" or "first frame"
  std::string anchor;      // anchor entity ("" when none)
  std::string png_base64;  // empty: no thumbnail (why says why)
  std::string why;
  int width = 0, height = 0;
  bool anchor_drawn = false;
  double anchor_u = 0, anchor_v = 0;  // its pixel in the native image, when drawn
  nlohmann::json tracks;              // measurements' "tracks" (may be null)
  nlohmann::json pose_quality;        // measurements' "pose_quality" (may be null)
};

std::string RenderReportHtml(const nlohmann::json& report, const std::vector<EpisodeCard>& cards);

// The report's episodes that have findings, most severe first: more failing error checks, then
// more failing warning checks, then in the given (id) order. `severity`: check name -> "error" /
// "warning".
std::vector<const nlohmann::json*> BySeverity(const nlohmann::json& episodes,
                                              const std::map<std::string, std::string>& severity);

}  // namespace giftprep::report

// Episode thumbnails for report.html: one RGB frame of a view with the goal mask tinted over it,
// its outline drawn, and the anchor entity's position projected with the camera's K and
// cam_from_world (schemas/episode conventions: OpenCV axes, pixel centres at +0.5).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

#include "pipeline/status.h"

namespace giftprep::report {

struct ThumbnailRequest {
  std::filesystem::path views;       // <root>/views.safetensors
  std::filesystem::path frames;      // <root>/frames.safetensors (cameras, and poses by default)
  std::filesystem::path poses;       // a file with world_from_entity [T,E,7] (object_poses)
  std::filesystem::path goal_masks;  // goal_masks.safetensors (empty: no overlay)
  std::string camera;
  int64_t view_index = 0;      // the camera's index in the episode's camera order
  int64_t frame = 0;           // kept-frame index
  int64_t anchor_entity = -1;  // scene entity index, -1: none drawn
  // Where pixel centres lie in K's coordinates: 0.5 for MuJoCo's cx = W/2 (schemas/episode),
  // 0 for OpenCV-calibrated recordings (`pixel_centres: "integer (OpenCV)"`).
  double pixel_centre = 0.5;
};

struct Thumbnail {
  std::string png;  // PNG bytes (OpenCV imgcodecs)
  int width = 0;
  int height = 0;
  bool anchor_drawn = false;          // false: no anchor, behind the camera or outside the image
  double anchor_u = 0, anchor_v = 0;  // its pixel position when drawn
  std::string anchor_note;            // why it was not drawn
};

[[nodiscard]] StatusOr<Thumbnail> RenderThumbnail(const ThumbnailRequest& request);

// RFC 4648 base64 (for data: URIs).
std::string Base64(std::string_view bytes);

}  // namespace giftprep::report

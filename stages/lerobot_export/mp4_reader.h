// Every frame of a video file decoded to RGB24 with FFmpeg's libraries (Debian's libavformat /
// libavcodec / libswscale): the mp4 videos LeRobot and RoboCasa write (H.264 or AV1, yuv420p),
// read back as images. FFmpeg's headers stay inside mp4_reader.cc.
//
// Decisions:
// - Frames come in presentation order, as the decoder gives them; the stream's timestamps are
//   not used to drop or repeat frames: LeRobot writes one frame per timestamp.
// - YUV is converted with the colour matrix and range the stream declares (BT.601 limited range
//   when it declares none, as Mp4Writer and libx264 write).
// - Sizes are checked before any frame is kept: more than `max_frames` frames, or a frame of more
//   than `max_pixels_per_frame` pixels, is an error, as is a frame whose size differs from the
//   first: output memory is bounded by max_frames * max_pixels_per_frame * 3 bytes.
// - Decoding runs on one thread: episodes are the parallel unit.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::lerobot_export {

struct DecodedVideo {
  int64_t frames = 0;
  int height = 0;
  int width = 0;
  double fps = 0;            // the stream's average frame rate; 0 when it declares none
  std::vector<uint8_t> rgb;  // [frames, height, width, 3], top row first
};

// Decodes every video frame of the first (best) video stream of `path`. InvalidInput naming the
// file when it is missing, not a video or corrupt, has no video stream or no frames, its decoder
// is missing, the frame size changes mid-stream, it holds more than `max_frames` frames, or a
// frame has more than `max_pixels_per_frame` pixels.
[[nodiscard]] StatusOr<DecodedVideo> DecodeVideoRgb(const std::filesystem::path& path,
                                                    int64_t max_frames,
                                                    int64_t max_pixels_per_frame);

}  // namespace giftprep::lerobot_export

// RGB frames encoded into an MP4 file with FFmpeg's libraries (Debian's libavcodec /
// libavformat / libswscale): H.264 (libx264), yuv420p, a key frame every 2 frames so that a
// reader seeks to any frame cheaply, frame i at pts i in a time base of 1 / fps. This is what
// LeRobot's videos are (it defaults to AV1; H.264 is one of the codecs it writes, and every
// decoder it uses reads it). FFmpeg's headers stay inside mp4_writer.cc.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

#include "pipeline/status.h"

namespace giftprep::lerobot_export {

struct Mp4Options {
  int width = 0;   // even, as yuv420p needs
  int height = 0;  // even
  double fps = 0;
  // x264's constant rate factor: lower is closer to the input. On the sample world's 128x128
  // renders every frame stays above 33 dB PSNR at 23 and gains only 0.5 dB at 18 (for 30 % more
  // bytes): yuv420p's halved colour resolution bounds it, as it does LeRobot's own videos.
  int crf = 23;
  int gop_size = 2;  // frames between key frames, as LeRobot encodes
};

inline constexpr const char* kMp4Codec = "h264";
inline constexpr const char* kMp4PixelFormat = "yuv420p";

class Mp4Writer {
 public:
  // Creates `path` and writes the container header. InvalidInput for bad options (named);
  // IoError when the file cannot be made or the encoder is missing.
  [[nodiscard]] static StatusOr<std::unique_ptr<Mp4Writer>> Create(
      const std::filesystem::path& path, const Mp4Options& options);
  ~Mp4Writer();
  Mp4Writer(const Mp4Writer&) = delete;
  Mp4Writer& operator=(const Mp4Writer&) = delete;

  // One frame, rows top first, RGB interleaved: width * height * 3 bytes.
  [[nodiscard]] Status AddFrame(const uint8_t* rgb);
  // Drains the encoder and writes the trailer; the file is complete only after this.
  [[nodiscard]] Status Finish();
  int64_t frames() const { return frames_; }
  // Bytes in the file so far (packets are written as the encoder gives them).
  int64_t BytesWritten() const;

 private:
  struct Impl;
  explicit Mp4Writer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
  int64_t frames_ = 0;
};

}  // namespace giftprep::lerobot_export

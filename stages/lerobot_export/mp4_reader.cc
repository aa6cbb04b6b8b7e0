#include "stages/lerobot_export/mp4_reader.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/error.h>
#include <libavutil/frame.h>
#include <libavutil/pixdesc.h>
#include <libavutil/pixfmt.h>
#include <libswscale/swscale.h>
}

#include <cstdint>
#include <string>
#include <system_error>

namespace giftprep::lerobot_export {

namespace {

// Frames wider or taller than this are refused whatever the pixel bound: sizes stay far from
// int overflow in FFmpeg's and our stride arithmetic.
constexpr int kMaxSide = 16384;
// Packets of the video stream that decode to no frame (parameter sets, corrupt slices dropped
// by the decoder) allowed beyond max_frames before the file counts as garbage.
constexpr int64_t kSparePackets = 1024;
// The most reserved for the output before any frame is decoded.
constexpr uint64_t kMaxReserveBytes = uint64_t{1} << 30;

std::string AvError(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buf, sizeof(buf));
  return buf;
}

// Every FFmpeg object of one decode, freed on every path out of DecodeVideoRgb.
struct Decoder {
  AVFormatContext* format = nullptr;
  AVCodecContext* codec = nullptr;
  AVPacket* packet = nullptr;
  AVFrame* frame = nullptr;
  SwsContext* scale = nullptr;

  Decoder() = default;
  Decoder(const Decoder&) = delete;
  Decoder& operator=(const Decoder&) = delete;
  ~Decoder() {
    sws_freeContext(scale);
    av_frame_free(&frame);
    av_packet_free(&packet);
    avcodec_free_context(&codec);
    avformat_close_input(&format);
  }
};

// The swscale colour matrix for the stream's declared YUV matrix.
int SwsColorspace(AVColorSpace space) {
  switch (space) {
    case AVCOL_SPC_BT709:
      return SWS_CS_ITU709;
    case AVCOL_SPC_FCC:
      return SWS_CS_FCC;
    case AVCOL_SPC_SMPTE240M:
      return SWS_CS_SMPTE240M;
    case AVCOL_SPC_BT2020_NCL:
    case AVCOL_SPC_BT2020_CL:
      return SWS_CS_BT2020;
    default:
      return SWS_CS_DEFAULT;  // BT.601, what an undeclared stream means to FFmpeg too
  }
}

class FrameSink {
 public:
  FrameSink(std::string where, int64_t max_frames, int64_t max_pixels, DecodedVideo* out)
      : where_(std::move(where)), max_frames_(max_frames), max_pixels_(max_pixels), out_(out) {}

  // Converts the decoded `frame` to RGB and appends it.
  Status Add(Decoder& d) {
    const AVFrame* f = d.frame;
    if (f->width <= 0 || f->height <= 0 || f->format == AV_PIX_FMT_NONE) {
      return InvalidInput(where_ + ": frame " + std::to_string(out_->frames) +
                          " decoded without a size or pixel format");
    }
    if (out_->frames == 0) {
      GP_RETURN_IF_ERROR(CheckSize(f->width, f->height));
      out_->width = f->width;
      out_->height = f->height;
    } else if (f->width != out_->width || f->height != out_->height) {
      return InvalidInput(where_ + ": frame " + std::to_string(out_->frames) + " is " +
                          std::to_string(f->width) + "x" + std::to_string(f->height) +
                          ", earlier frames " + std::to_string(out_->width) + "x" +
                          std::to_string(out_->height) + " (the size changes mid-stream)");
    }
    if (out_->frames >= max_frames_) {
      return InvalidInput(where_ + ": more than " + std::to_string(max_frames_) + " frames");
    }
    const auto format = static_cast<AVPixelFormat>(f->format);
    d.scale = sws_getCachedContext(d.scale, f->width, f->height, format, f->width, f->height,
                                   AV_PIX_FMT_RGB24, SWS_BICUBIC, nullptr, nullptr, nullptr);
    if (!d.scale) {
      return InvalidInput(
          where_ + ": no conversion from pixel format " +
          std::string(av_get_pix_fmt_name(format) ? av_get_pix_fmt_name(format) : "unknown") +
          " to RGB");
    }
    // The matrix and range the stream declares (yuvj formats are full range by name).
    const int full_range = f->color_range == AVCOL_RANGE_JPEG ? 1 : 0;
    sws_setColorspaceDetails(d.scale, sws_getCoefficients(SwsColorspace(f->colorspace)), full_range,
                             sws_getCoefficients(SWS_CS_DEFAULT), 1, 0, 1 << 16, 1 << 16);
    const size_t frame_bytes = static_cast<size_t>(f->width) * f->height * 3;
    const size_t offset = out_->rgb.size();
    out_->rgb.resize(offset + frame_bytes);
    uint8_t* dst[4] = {out_->rgb.data() + offset, nullptr, nullptr, nullptr};
    const int dst_stride[4] = {3 * f->width, 0, 0, 0};
    const int rows = sws_scale(d.scale, f->data, f->linesize, 0, f->height, dst, dst_stride);
    if (rows != f->height) {
      return InvalidInput(where_ + ": frame " + std::to_string(out_->frames) +
                          " could not be converted to RGB");
    }
    ++out_->frames;
    return Status::Ok();
  }

  // A frame size within the bounds, before anything of that size is allocated.
  Status CheckSize(int width, int height) const {
    if (width <= 0 || height <= 0 || width > kMaxSide || height > kMaxSide ||
        int64_t{width} * height > max_pixels_) {
      return InvalidInput(where_ + ": frame size " + std::to_string(width) + "x" +
                          std::to_string(height) + " is over the limit of " +
                          std::to_string(max_pixels_) + " pixels (and " + std::to_string(kMaxSide) +
                          " a side)");
    }
    return Status::Ok();
  }

 private:
  std::string where_;
  int64_t max_frames_;
  int64_t max_pixels_;
  DecodedVideo* out_;
};

// Takes every frame the decoder has ready.
Status Drain(Decoder& d, FrameSink& sink, const std::string& where) {
  while (true) {
    const int rc = avcodec_receive_frame(d.codec, d.frame);
    if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return Status::Ok();
    if (rc < 0) return InvalidInput(where + ": corrupt video data: " + AvError(rc));
    const Status s = sink.Add(d);
    av_frame_unref(d.frame);
    GP_RETURN_IF_ERROR(s);
  }
}

}  // namespace

StatusOr<DecodedVideo> DecodeVideoRgb(const std::filesystem::path& path, int64_t max_frames,
                                      int64_t max_pixels_per_frame) {
  const std::string where = path.string();
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (st.type() == std::filesystem::file_type::not_found) {
    return InvalidInput(where + ": no such file");
  }
  if (ec) return InvalidInput(where + ": cannot open: " + ec.message());
  if (!std::filesystem::is_regular_file(st)) return InvalidInput(where + ": not a regular file");
  if (max_frames < 0 || max_pixels_per_frame < 0) {
    return Internal(where + ": negative frame or pixel limit");
  }
  // FFmpeg's info and warning lines about a stream are noise here (its return codes say what
  // failed); its error lines stay. The writer sets the same level.
  static const bool quiet = [] {
    av_log_set_level(AV_LOG_ERROR);
    return true;
  }();
  (void)quiet;

  Decoder d;
  int rc = avformat_open_input(&d.format, where.c_str(), nullptr, nullptr);
  if (rc < 0) {
    return InvalidInput(where + ": not a video file, or corrupt: " + AvError(rc));
  }
  rc = avformat_find_stream_info(d.format, nullptr);
  if (rc < 0) return InvalidInput(where + ": unreadable stream info: " + AvError(rc));
  const AVCodec* codec = nullptr;
  const int index = av_find_best_stream(d.format, AVMEDIA_TYPE_VIDEO, -1, -1, &codec, 0);
  if (index == AVERROR_STREAM_NOT_FOUND) return InvalidInput(where + ": no video stream");
  if (index < 0 || !codec) {
    return InvalidInput(where + ": no decoder for its video stream (" +
                        std::string(index < 0 ? AvError(index) : "unknown codec") + ")");
  }
  // The demuxer skips packets of the other streams (audio, data) instead of handing them over.
  for (unsigned i = 0; i < d.format->nb_streams; ++i) {
    if (static_cast<int>(i) != index) d.format->streams[i]->discard = AVDISCARD_ALL;
  }
  const AVStream* stream = d.format->streams[index];

  DecodedVideo out;
  FrameSink sink(where, max_frames, max_pixels_per_frame, &out);
  // The container's claimed size, checked before the decoder allocates for it.
  if (stream->codecpar->width != 0 || stream->codecpar->height != 0) {
    GP_RETURN_IF_ERROR(sink.CheckSize(stream->codecpar->width, stream->codecpar->height));
  }
  d.codec = avcodec_alloc_context3(codec);
  d.packet = av_packet_alloc();
  d.frame = av_frame_alloc();
  if (!d.codec || !d.packet || !d.frame) return Internal(where + ": out of memory");
  rc = avcodec_parameters_to_context(d.codec, stream->codecpar);
  if (rc < 0) return InvalidInput(where + ": bad video stream parameters: " + AvError(rc));
  d.codec->thread_count = 1;
  // The decoder itself refuses bigger pictures, before allocating them from a corrupt header.
  d.codec->max_pixels = max_pixels_per_frame;
  rc = avcodec_open2(d.codec, codec, nullptr);
  if (rc < 0) {
    return InvalidInput(where + ": cannot open the " + codec->name + " decoder: " + AvError(rc));
  }
  const AVRational rate = stream->avg_frame_rate.num > 0 && stream->avg_frame_rate.den > 0
                              ? stream->avg_frame_rate
                              : stream->r_frame_rate;
  out.fps = rate.num > 0 && rate.den > 0 ? av_q2d(rate) : 0;
  // Frames reserved up front when the container's count is believable, so the buffer does not
  // move while growing. The count is only a hint a corrupt file may inflate: the reservation
  // stays within the caller's bounds and kMaxReserveBytes (nb_frames <= 2^30 and sides <=
  // kMaxSide, checked above, keep the product below 2^64).
  if (stream->nb_frames > 0 && stream->nb_frames <= max_frames &&
      static_cast<uint64_t>(stream->nb_frames) <= kMaxReserveBytes && stream->codecpar->width > 0 &&
      stream->codecpar->height > 0) {
    const auto bytes = static_cast<uint64_t>(stream->nb_frames) *
                       static_cast<uint64_t>(stream->codecpar->width) *
                       static_cast<uint64_t>(stream->codecpar->height) * 3;
    if (bytes <= kMaxReserveBytes) out.rgb.reserve(static_cast<size_t>(bytes));
  }

  // Each av_read_frame consumes file data or ends in EOF / an error, and the packet count is
  // bounded too, so a garbage file ends the loop.
  int64_t packets = 0;
  const int64_t max_packets =
      max_frames > INT64_MAX - kSparePackets ? INT64_MAX : max_frames + kSparePackets;
  while (true) {
    rc = av_read_frame(d.format, d.packet);
    if (rc == AVERROR_EOF) break;
    if (rc < 0) return InvalidInput(where + ": corrupt or truncated file: " + AvError(rc));
    if (d.packet->stream_index != index) {
      av_packet_unref(d.packet);
      continue;
    }
    if (++packets > max_packets) {
      av_packet_unref(d.packet);
      return InvalidInput(where + ": more than " + std::to_string(max_frames) + " frames");
    }
    rc = avcodec_send_packet(d.codec, d.packet);
    if (rc == AVERROR(EAGAIN)) {
      // The decoder wants its frames taken first; the packet is still ours to send again.
      const Status s = Drain(d, sink, where);
      if (!s.ok()) {
        av_packet_unref(d.packet);
        return s;
      }
      rc = avcodec_send_packet(d.codec, d.packet);
    }
    av_packet_unref(d.packet);
    if (rc < 0) return InvalidInput(where + ": corrupt video data: " + AvError(rc));
    GP_RETURN_IF_ERROR(Drain(d, sink, where));
  }
  rc = avcodec_send_packet(d.codec, nullptr);  // flush: the frames the decoder still holds
  if (rc < 0 && rc != AVERROR_EOF) {
    return InvalidInput(where + ": corrupt video data: " + AvError(rc));
  }
  GP_RETURN_IF_ERROR(Drain(d, sink, where));
  if (out.frames == 0) return InvalidInput(where + ": no video frames decoded");
  return out;
}

}  // namespace giftprep::lerobot_export

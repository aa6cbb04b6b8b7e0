#include "stages/lerobot_export/mp4_writer.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/error.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

#include <cmath>
#include <cstring>

namespace giftprep::lerobot_export {

namespace {

std::string AvError(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buf, sizeof(buf));
  return buf;
}

}  // namespace

struct Mp4Writer::Impl {
  std::string where;
  AVFormatContext* format = nullptr;
  AVCodecContext* codec = nullptr;
  AVStream* stream = nullptr;
  SwsContext* scale = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  bool header_written = false;
  bool finished = false;
  int width = 0;
  int height = 0;

  ~Impl() {
    if (format && header_written && !finished) av_write_trailer(format);
    av_packet_free(&packet);
    av_frame_free(&frame);
    sws_freeContext(scale);
    avcodec_free_context(&codec);
    if (format) {
      if (format->pb) avio_closep(&format->pb);
      avformat_free_context(format);
    }
  }

  Status Fail(const std::string& what, int code) const {
    return IoError(where + ": " + what + ": " + AvError(code));
  }

  // Sends `f` (null: flush) and writes every packet the encoder has ready.
  Status Encode(const AVFrame* f) {
    int rc = avcodec_send_frame(codec, f);
    if (rc < 0) return Fail("encoding a frame", rc);
    while (true) {
      rc = avcodec_receive_packet(codec, packet);
      if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return Status::Ok();
      if (rc < 0) return Fail("encoding a frame", rc);
      av_packet_rescale_ts(packet, codec->time_base, stream->time_base);
      packet->stream_index = stream->index;
      rc = av_interleaved_write_frame(format, packet);  // takes the packet's data
      if (rc < 0) return Fail("writing a frame", rc);
    }
  }

  Status OpenEncoder(const Mp4Options& o) {
    const AVCodec* encoder = avcodec_find_encoder_by_name("libx264");
    if (!encoder)
      return IoError(where + ": FFmpeg has no libx264 encoder (libavcodec built without it)");
    stream = avformat_new_stream(format, nullptr);
    codec = avcodec_alloc_context3(encoder);
    if (!stream || !codec) return IoError(where + ": out of memory");
    const AVRational rate = av_d2q(o.fps, 1000000);
    codec->width = o.width;
    codec->height = o.height;
    codec->time_base = av_inv_q(rate);
    codec->framerate = rate;
    codec->gop_size = o.gop_size;
    codec->max_b_frames = 0;  // pts order is decode order: exact seeks by timestamp
    codec->pix_fmt = AV_PIX_FMT_YUV420P;
    codec->thread_count = 1;  // deterministic output; episodes are the parallel unit
    if (format->oformat->flags & AVFMT_GLOBALHEADER) codec->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    av_opt_set_int(codec->priv_data, "crf", o.crf, 0);
    int rc = avcodec_open2(codec, encoder, nullptr);
    if (rc < 0) return Fail("opening the H.264 encoder", rc);
    rc = avcodec_parameters_from_context(stream->codecpar, codec);
    if (rc < 0) return Fail("stream parameters", rc);
    stream->time_base = codec->time_base;
    stream->avg_frame_rate = rate;
    return Status::Ok();
  }

  Status OpenFrames() {
    frame = av_frame_alloc();
    packet = av_packet_alloc();
    if (!frame || !packet) return IoError(where + ": out of memory");
    frame->format = AV_PIX_FMT_YUV420P;
    frame->width = width;
    frame->height = height;
    const int rc = av_frame_get_buffer(frame, 0);
    if (rc < 0) return Fail("frame buffer", rc);
    scale = sws_getContext(width, height, AV_PIX_FMT_RGB24, width, height, AV_PIX_FMT_YUV420P,
                           SWS_BICUBIC, nullptr, nullptr, nullptr);
    if (!scale) return IoError(where + ": no RGB to yuv420p conversion");
    return Status::Ok();
  }
};

Mp4Writer::Mp4Writer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Mp4Writer::~Mp4Writer() = default;

StatusOr<std::unique_ptr<Mp4Writer>> Mp4Writer::Create(const std::filesystem::path& path,
                                                       const Mp4Options& o) {
  const std::string where = path.string();
  if (o.width <= 0 || o.height <= 0 || o.width % 2 || o.height % 2 || o.width > 16384 ||
      o.height > 16384) {
    return InvalidInput(where + ": " + std::to_string(o.width) + "x" + std::to_string(o.height) +
                        " is not an even size up to 16384 (yuv420p video needs even sizes)");
  }
  if (!(o.fps > 0 && o.fps <= 1000)) {
    return InvalidInput(where + ": fps " + std::to_string(o.fps) + " is not in (0, 1000]");
  }
  if (o.crf < 0 || o.crf > 51 || o.gop_size < 1) {
    return InvalidInput(where + ": crf must be in [0, 51] and gop_size at least 1");
  }
  // FFmpeg and x264 report to stderr at "info" level; only their errors matter here, and those
  // come back as return codes.
  static const bool quiet = [] {
    av_log_set_level(AV_LOG_ERROR);
    return true;
  }();
  (void)quiet;
  auto impl = std::make_unique<Impl>();
  impl->where = where;
  impl->width = o.width;
  impl->height = o.height;
  int rc = avformat_alloc_output_context2(&impl->format, nullptr, "mp4", where.c_str());
  if (rc < 0 || !impl->format) return impl->Fail("mp4 container", rc);
  GP_RETURN_IF_ERROR(impl->OpenEncoder(o));
  GP_RETURN_IF_ERROR(impl->OpenFrames());
  rc = avio_open(&impl->format->pb, where.c_str(), AVIO_FLAG_WRITE);
  if (rc < 0) return impl->Fail("cannot create", rc);
  rc = avformat_write_header(impl->format, nullptr);
  if (rc < 0) return impl->Fail("writing the header", rc);
  impl->header_written = true;
  return std::unique_ptr<Mp4Writer>(new Mp4Writer(std::move(impl)));
}

Status Mp4Writer::AddFrame(const uint8_t* rgb) {
  Impl& m = *impl_;
  if (m.finished) return Internal(m.where + ": frame added after Finish");
  const int rc = av_frame_make_writable(m.frame);
  if (rc < 0) return m.Fail("frame buffer", rc);
  const uint8_t* src[1] = {rgb};
  const int src_stride[1] = {3 * m.width};
  sws_scale(m.scale, src, src_stride, 0, m.height, m.frame->data, m.frame->linesize);
  m.frame->pts = frames_;
  GP_RETURN_IF_ERROR(m.Encode(m.frame));
  ++frames_;
  return Status::Ok();
}

int64_t Mp4Writer::BytesWritten() const {
  const Impl& m = *impl_;
  return m.format && m.format->pb ? avio_tell(m.format->pb) : 0;
}

Status Mp4Writer::Finish() {
  Impl& m = *impl_;
  if (m.finished) return Status::Ok();
  GP_RETURN_IF_ERROR(m.Encode(nullptr));
  m.finished = true;
  int rc = av_write_trailer(m.format);
  if (rc < 0) return m.Fail("writing the trailer", rc);
  rc = avio_closep(&m.format->pb);
  if (rc < 0) return m.Fail("closing", rc);
  return Status::Ok();
}

}  // namespace giftprep::lerobot_export

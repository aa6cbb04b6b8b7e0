#include "stages/lerobot_export/dataset_videos.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <memory>

#include "pipeline/fs.h"
#include "stages/lerobot_export/mp4_writer.h"

namespace giftprep::lerobot_export {
namespace {

namespace fs = std::filesystem;
using Histogram = std::array<std::array<int64_t, 256>, 3>;

// The value of rank `rank` (0-based) among the histogram's values.
int ValueAtRank(const std::array<int64_t, 256>& counts, int64_t rank) {
  int64_t seen = 0;
  for (int v = 0; v < 256; ++v) {
    seen += counts[static_cast<size_t>(v)];
    if (seen > rank) return v;
  }
  return 255;
}

double Quantile(const std::array<int64_t, 256>& counts, int64_t n, double q) {
  const double position = q * static_cast<double>(n - 1);
  const auto below = static_cast<int64_t>(std::floor(position));
  const double fraction = position - static_cast<double>(below);
  const int lo = ValueAtRank(counts, below);
  const int hi = fraction > 0 ? ValueAtRank(counts, below + 1) : lo;
  return (lo + fraction * (hi - lo)) / 255.0;
}

void AddToHistogram(const std::vector<uint8_t>& rgb, Histogram& h) {
  for (size_t i = 0; i + 2 < rgb.size(); i += 3) {
    ++h[0][rgb[i]];
    ++h[1][rgb[i + 1]];
    ++h[2][rgb[i + 2]];
  }
}

// One video over every episode, in files of at most about video_file_size_mb.
StatusOr<WrittenVideo> WriteVideo(const LeRobotDataset& d, size_t v, const fs::path& root) {
  const VideoSpec& spec = d.videos[v];
  const Mp4Options options{.width = spec.width, .height = spec.height, .fps = d.fps};
  const int64_t limit_bytes = d.video_file_size_mb * 1024 * 1024;  // LeRobot's MB
  const size_t frame_bytes = static_cast<size_t>(spec.width) * static_cast<size_t>(spec.height) * 3;
  WrittenVideo out;
  Histogram all{};
  std::unique_ptr<Mp4Writer> writer;
  int64_t chunk = 0;
  int64_t file = 0;
  for (size_t e = 0; e < d.episodes.size(); ++e) {
    const std::string what = "video '" + spec.name + "', episode " + std::to_string(e);
    auto frames = d.video_frames(e, v);
    if (!frames.ok()) return frames.status().WithContext(what);
    const auto length = static_cast<size_t>(d.episodes[e].length);
    if (frames->size() != length * frame_bytes) {
      return InvalidInput(what + ": " + std::to_string(frames->size()) + " bytes of frames for " +
                          std::to_string(length) + " frames of " + std::to_string(spec.width) +
                          "x" + std::to_string(spec.height) + " RGB");
    }
    if (!writer) {
      const fs::path path = root / VideoFilePath(spec.name, chunk, file);
      GP_RETURN_IF_ERROR(MakeDirs(path.parent_path()));
      GP_ASSIGN_OR_RETURN(writer, Mp4Writer::Create(path, options));
    }
    out.chunk_index.push_back(chunk);
    out.file_index.push_back(file);
    out.from_s.push_back(static_cast<double>(writer->frames()) / d.fps);
    for (size_t k = 0; k < length; ++k) {
      GP_RETURN_IF_ERROR(writer->AddFrame(frames->data() + k * frame_bytes));
    }
    out.to_s.push_back(static_cast<double>(writer->frames()) / d.fps);
    Histogram h{};
    AddToHistogram(*frames, h);
    for (size_t c = 0; c < 3; ++c) {
      for (size_t i = 0; i < 256; ++i) all[c][i] += h[c][i];
    }
    out.per_episode.push_back(ChannelStats(h, static_cast<int64_t>(length)));
    if (writer->BytesWritten() >= limit_bytes || e + 1 == d.episodes.size()) {
      GP_RETURN_IF_ERROR(writer->Finish());
      writer.reset();
      NextFileIndex(chunk, file);
    }
  }
  int64_t frames = 0;
  for (const EpisodeData& ep : d.episodes) frames += ep.length;
  out.dataset = ChannelStats(all, frames);
  return out;
}

}  // namespace

std::string VideoFilePath(const std::string& name, int64_t chunk, int64_t file) {
  char tail[48];
  std::snprintf(tail, sizeof(tail), "/chunk-%03lld/file-%03lld.mp4", static_cast<long long>(chunk),
                static_cast<long long>(file));
  return "videos/" + name + tail;
}

FeatureStats ChannelStats(const Histogram& histogram, int64_t frames) {
  FeatureStats s;
  s.count = frames;
  for (const auto& counts : histogram) {
    // Integer sums, divided once: a constant channel has std exactly 0.
    int64_t n = 0;
    int64_t sum = 0;
    int64_t sum_sq = 0;
    int lo = -1;
    int hi = 0;
    for (int v = 0; v < 256; ++v) {
      const int64_t c = counts[static_cast<size_t>(v)];
      if (c == 0) continue;
      if (lo < 0) lo = v;
      hi = v;
      n += c;
      sum += c * v;
      sum_sq += c * v * v;
    }
    const double count = static_cast<double>(std::max<int64_t>(n, 1));
    const double mean = static_cast<double>(sum) / count;
    // n * sum_sq - sum^2 >= 0 exactly, in 128 bits (n up to 2^40 pixels: sum^2 up to 2^96).
    __extension__ using Int128 = __int128;
    const Int128 spread = static_cast<Int128>(n) * sum_sq - static_cast<Int128>(sum) * sum;
    const double variance = static_cast<double>(spread) / (count * count);
    s.min.push_back(std::max(lo, 0) / 255.0);
    s.max.push_back(hi / 255.0);
    s.mean.push_back(mean / 255.0);
    s.std.push_back(std::sqrt(variance) / 255.0);
    const bool any = n > 0;
    s.q01.push_back(any ? Quantile(counts, n, 0.01) : 0);
    s.q10.push_back(any ? Quantile(counts, n, 0.10) : 0);
    s.q50.push_back(any ? Quantile(counts, n, 0.50) : 0);
    s.q90.push_back(any ? Quantile(counts, n, 0.90) : 0);
    s.q99.push_back(any ? Quantile(counts, n, 0.99) : 0);
  }
  return s;
}

StatusOr<std::vector<WrittenVideo>> WriteDatasetVideos(const LeRobotDataset& d,
                                                       const fs::path& root) {
  std::vector<WrittenVideo> out;
  for (size_t v = 0; v < d.videos.size(); ++v) {
    GP_ASSIGN_OR_RETURN(WrittenVideo written, WriteVideo(d, v, root));
    out.push_back(std::move(written));
  }
  return out;
}

}  // namespace giftprep::lerobot_export

// An RGB-D episode folder packed into one input (fuzz_support.h, SplitFiles; the first file is
// episode.json), unpacked into a folder and read by the real ingest stage. Shared by the
// rgbd_episode fuzz target and the unit tests that keep the inputs it found.
//
// The colour and depth images are not fuzzed (OpenCV reads them): for the first frames, where
// the input has none, small ones of camera.json's size are written, so that inputs get as far as
// the masks and the artifact.
#pragma once

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <string>
#include <string_view>
#include <utility>

#include "pipeline/stage.h"
#include "pipeline/status.h"
#include "stages/ingest/frame_names.h"
#include "stages/ingest/ingest_stage.h"
#include "tests/fuzz/fuzz_support.h"

namespace giftprep::fuzz {
namespace rgbd_detail {

namespace fs = std::filesystem;
using nlohmann::json;

class ScratchSink : public OutputSink {
 public:
  explicit ScratchSink(fs::path dir) : dir_(std::move(dir)) {}
  fs::path StagePath(const std::string& relative) override {
    const fs::path p = dir_ / relative;
    fs::create_directories(p.parent_path());
    return p;
  }
  void Warn(std::string) override {}

 private:
  fs::path dir_;
};

inline std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

inline std::string StringAt(const json& j, const char* object, const char* key,
                            std::string fallback) {
  if (!j.is_object() || !j.contains(object)) return fallback;
  const json& o = j[object];
  if (key == nullptr) return o.is_string() ? o.get<std::string>() : fallback;
  return o.is_object() && o.contains(key) && o[key].is_string() ? o[key].get<std::string>()
                                                                : fallback;
}

// Colour and depth images for the first frames, unless the input has them.
inline void WriteImages(const fs::path& folder, const std::set<std::string>& given) {
  const json episode = json::parse(ReadAll(folder / "episode.json"), nullptr, false);
  std::string camera_name = StringAt(episode, "camera", nullptr, "camera.json");
  if (!SafeRelativeName(camera_name)) return;
  const json camera = json::parse(ReadAll(folder / camera_name), nullptr, false);
  if (!camera.is_object() || !camera.contains("width") || !camera.contains("height") ||
      !camera["width"].is_number_integer() || !camera["height"].is_number_integer()) {
    return;
  }
  const int64_t w = camera["width"].get<int64_t>();
  const int64_t h = camera["height"].get<int64_t>();
  if (w < 1 || w > 64 || h < 1 || h > 64) return;
  auto pattern =
      ingest::ParseFrameNamePattern(StringAt(episode, "frame_name_format", nullptr, "%06d.png"));
  if (!pattern.ok()) return;
  int64_t frames = 1;
  if (episode.is_object() && episode.contains("num_frames") &&
      episode["num_frames"].is_number_integer()) {
    frames = std::clamp<int64_t>(episode["num_frames"].get<int64_t>(), 1, 3);
  }
  const std::string rgb_dir = StringAt(episode, "rgb", "dir", "rgb");
  const std::string depth_dir = StringAt(episode, "depth", "dir", "depth");
  const cv::Mat rgb(static_cast<int>(h), static_cast<int>(w), CV_8UC3, cv::Scalar(10, 20, 30));
  const cv::Mat depth(static_cast<int>(h), static_cast<int>(w), CV_16UC1, cv::Scalar(1000));
  for (int64_t t = 0; t < frames; ++t) {
    for (const auto& [dir, image] : {std::pair{rgb_dir, &rgb}, std::pair{depth_dir, &depth}}) {
      const std::string name = dir + "/" + pattern->Name(t);
      if (given.contains(name) || !SafeRelativeName(name)) continue;
      // The frame-name pattern comes from the input, so its extension may be one OpenCV
      // cannot write (imwrite throws then); such a frame stays missing, which ingest reports.
      if (!cv::haveImageWriter(name)) continue;
      fs::create_directories((folder / name).parent_path());
      try {
        cv::imwrite((folder / name).string(), *image);
      } catch (const cv::Exception&) {
        continue;
      }
    }
  }
}

}  // namespace rgbd_detail

// Unpacks `input` into `root`/source/ep (`root` should be empty) and runs the ingest stage on
// it, writing the artifact under `root`/out. Returns the stage's status.
inline Status IngestPackedFolder(std::string_view input, const std::filesystem::path& root) {
  namespace fs = std::filesystem;
  using nlohmann::json;
  static const std::unique_ptr<Stage> stage = ingest::MakeIngestStage();
  const fs::path folder = root / "source" / "ep";
  std::set<std::string> given;
  for (const auto& [name, bytes] : SplitFiles(input, "episode.json")) {
    if (WriteBytes(folder / name, bytes)) given.insert(name);
  }
  if (!given.contains("episode.json")) return NotFound("no episode.json in the input");
  rgbd_detail::WriteImages(folder, given);

  EpisodeRef ref;
  ref.id = "recordings/ep";
  ref.source_path = folder / "episode.json";
  ref.source = EpisodeSource::Make(
      "recordings",
      {{"name", "recordings"}, {"kind", "rgbd_episode"}, {"path", "source"}, {"instruction", ""}},
      root);
  const json config = {{"ingest", json::object()}};
  const std::map<std::string, UpstreamOutputs> upstream;
  rgbd_detail::ScratchSink sink(root / "out");
  EpisodeContext ctx{ref, config, upstream, sink, "digest"};
  return stage->RunEpisode(ctx);
}

}  // namespace giftprep::fuzz

#include "stages/goal_masks/goal_masks_stage.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/goal_masks/area_downsample.h"
#include "stages/goal_masks/goal_masks_doc.h"
#include "stages/goal_masks/goal_masks_options.h"

namespace giftprep::goal_masks {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class GoalMasksStage : public Stage {
 public:
  GoalMasksStage() {
    info_.name = "goal_masks";
    info_.code_version = kGoalMasksCodeVersion;
    info_.schema_version = "goal_masks/1";
    info_.config_keys = {"goal_masks"};
    info_.upstream = {"replay", "ingest"};
    info_.options_schema = GoalMasksOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseGoalMasksOptions(LookupDotted(config, "goal_masks")).status();
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  StageInfo info_;
};

Status GoalMasksStage::RunEpisode(EpisodeContext& ctx) {
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact: nothing to mask
  const episode::EpisodeDoc& doc = artifact->doc;
  GP_ASSIGN_OR_RETURN(const GoalMasksOptions opt, ParseGoalMasksOptions(ctx.Option("goal_masks")));
  const auto grid_h = static_cast<size_t>(opt.grid_height);
  const auto grid_w = static_cast<size_t>(opt.grid_width);
  const double threshold = opt.binary_threshold;

  // Relevant entities by instance id (ids are index + 1, checked by the reader).
  std::vector<uint8_t> relevant_id(65536, 0);  // indexed by any u16 the views hold
  GoalMasksDoc out;
  out.episode_id = ctx.episode.id;
  out.grid_height = opt.grid_height;
  out.grid_width = opt.grid_width;
  if (threshold > 0) out.binary_threshold = threshold;
  for (const episode::EntityDoc& e : doc.entities) {
    if (!e.relevant) continue;
    relevant_id[static_cast<size_t>(e.instance_id)] = 1;
    out.relevant_entities.push_back({e.name, e.instance_id});
  }
  GP_ASSIGN_OR_RETURN(SafetensorsFile views, SafetensorsFile::Open(artifact->views_path));
  const int64_t T = doc.NumFrames();

  std::vector<TensorSpec> specs;
  std::vector<std::string> cameras;
  std::map<std::string, std::pair<int64_t, int64_t>> sizes;
  for (const episode::CameraDoc& c : doc.cameras) {
    const std::string& cam = c.name;
    const int64_t H = c.height;
    const int64_t W = c.width;
    if (grid_h > static_cast<size_t>(H) || grid_w > static_cast<size_t>(W)) {
      return InvalidInput("goal_masks.grid_height/grid_width: " + std::to_string(grid_h) + "x" +
                          std::to_string(grid_w) + " is finer than camera '" + cam + "' (" +
                          std::to_string(H) + "x" + std::to_string(W) + ")");
    }
    cameras.push_back(cam);
    sizes[cam] = {H, W};
    specs.push_back({FullMaskTensor(cam), DType::kU8, {T, H, W}});
    specs.push_back({GridTensor(cam),
                     DType::kU8,
                     {T, static_cast<int64_t>(grid_h), static_cast<int64_t>(grid_w)}});
    if (threshold > 0) {
      specs.push_back({GridBinaryTensor(cam),
                       DType::kU8,
                       {T, static_cast<int64_t>(grid_h), static_cast<int64_t>(grid_w)}});
    }
  }
  out.views = cameras;
  GP_ASSIGN_OR_RETURN(auto writer,
                      SafetensorsStreamWriter::Create(ctx.Output(kGoalMasksTensorFile), specs,
                                                      {{"schema", kGoalMasksSchema},
                                                       {"schema_version", "1"},
                                                       {"episode_id", ctx.episode.id},
                                                       {"metadata", HeaderJson(out).dump()}}));
  for (const std::string& cam : cameras) {
    const auto [H, W] = sizes[cam];
    GP_ASSIGN_OR_RETURN(auto instance, views.Bytes(cam + "/instance", DType::kU16, {T, H, W}));
    const auto* ids = reinterpret_cast<const uint16_t*>(instance.data());
    const size_t pixels = static_cast<size_t>(H) * static_cast<size_t>(W);
    const size_t cells = grid_h * grid_w;
    std::vector<uint8_t> full(pixels);
    std::vector<uint8_t> soft(cells);
    std::vector<uint8_t> binary(cells);
    size_t empty_frames = 0;
    std::vector<double> area(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) {
      const uint16_t* frame = ids + static_cast<size_t>(t) * pixels;
      size_t covered = 0;
      for (size_t p = 0; p < pixels; ++p) {
        full[p] = relevant_id[frame[p]];
        covered += full[p];
      }
      empty_frames += covered == 0;
      area[static_cast<size_t>(t)] = static_cast<double>(covered) / static_cast<double>(pixels);
      const std::vector<float> frac = AreaFractions(full.data(), static_cast<size_t>(H),
                                                    static_cast<size_t>(W), grid_h, grid_w);
      for (size_t c = 0; c < cells; ++c) {
        soft[c] = SoftU8(frac[c]);
        binary[c] = frac[c] >= threshold ? 1 : 0;
      }
      const auto tt = static_cast<uint64_t>(t);
      GP_RETURN_IF_ERROR(writer->Write(FullMaskTensor(cam), tt * pixels, full.data(), pixels));
      GP_RETURN_IF_ERROR(writer->Write(GridTensor(cam), tt * cells, soft.data(), cells));
      if (threshold > 0) {
        GP_RETURN_IF_ERROR(writer->Write(GridBinaryTensor(cam), tt * cells, binary.data(), cells));
      }
    }
    out.per_view[cam] = {static_cast<int64_t>(empty_frames), std::move(area)};
  }
  GP_RETURN_IF_ERROR(writer->Finish());
  out.frames = T;
  const fs::path path = ctx.Output(kGoalMasksDocFile);
  return WriteFileAtomic(path, ToJson(out).dump(1) + "\n", path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeGoalMasksStage() { return std::make_unique<GoalMasksStage>(); }

}  // namespace giftprep::goal_masks

#include "stages/cache/cache_stage.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/json_file.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/affordance_doc.h"
#include "stages/affordance/tokens.h"
#include "stages/cache/cache_file.h"
#include "stages/cache/cache_options.h"
#include "stages/episode/episode_doc.h"
#include "stages/goal_masks/goal_masks_doc.h"
#include "stages/teacher_features/features_doc.h"

namespace giftprep::cache {
namespace {

namespace fs = std::filesystem;
using affordance::kAffordanceDocFile;
using affordance::kAffordanceTensorFile;
using goal_masks::GridBinaryTensor;
using goal_masks::GridTensor;
using goal_masks::kGoalMasksDocFile;
using goal_masks::kGoalMasksTensorFile;
using nlohmann::json;
using teacher_features::kFeaturesDocFile;
using teacher_features::kFeaturesTensorFile;

StatusOr<fs::path> Require(const UpstreamOutputs& up, const std::string& stage,
                           const std::string& name, const std::string& episode_id) {
  fs::path p = up.Find(name);
  if (p.empty()) {
    return NotFound("cache: episode " + episode_id + " has no " + stage + "/" + name +
                    " (that stage wrote nothing for it)");
  }
  return p;
}

class CacheStage : public Stage {
 public:
  CacheStage() {
    info_.name = "cache";
    info_.code_version = kCacheCodeVersion;
    info_.schema_version = "cache/1";
    info_.config_keys = {"cache"};
    info_.upstream = {"replay", "ingest", "goal_masks", "affordance", "teacher_features"};
    info_.options_schema = CacheOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseCacheOptions(LookupDotted(config, "cache")).status();
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  StageInfo info_;
};

// The committed upstream outputs one cache file is made from.
struct CacheInputs {
  goal_masks::GoalMasksDoc goal;
  SafetensorsFile goal_tensors;
  affordance::AffordanceDoc affordance;
  SafetensorsFile affordance_tensors;
  teacher_features::FeaturesDoc features;
  SafetensorsFile feature_tensors;
  std::vector<int64_t> frame_index;  // the episode's, checked against the features'
};

StatusOr<CacheInputs> ReadInputs(const EpisodeContext& ctx,
                                 const episode::EpisodeArtifact& artifact) {
  const std::string& id = ctx.episode.id;
  const UpstreamOutputs& goal = ctx.upstream.at("goal_masks");
  const UpstreamOutputs& aff = ctx.upstream.at("affordance");
  const UpstreamOutputs& feat = ctx.upstream.at("teacher_features");
  GP_ASSIGN_OR_RETURN(fs::path goal_doc, Require(goal, "goal_masks", kGoalMasksDocFile, id));
  GP_ASSIGN_OR_RETURN(fs::path goal_file, Require(goal, "goal_masks", kGoalMasksTensorFile, id));
  GP_ASSIGN_OR_RETURN(fs::path aff_doc, Require(aff, "affordance", kAffordanceDocFile, id));
  GP_ASSIGN_OR_RETURN(fs::path aff_file, Require(aff, "affordance", kAffordanceTensorFile, id));
  GP_ASSIGN_OR_RETURN(fs::path feat_doc, Require(feat, "teacher_features", kFeaturesDocFile, id));
  GP_ASSIGN_OR_RETURN(fs::path feat_file,
                      Require(feat, "teacher_features", kFeaturesTensorFile, id));
  GP_ASSIGN_OR_RETURN(goal_masks::GoalMasksDoc goal_masks, goal_masks::ReadGoalMasksDoc(goal_doc));
  GP_ASSIGN_OR_RETURN(affordance::AffordanceDoc affordance, affordance::ReadAffordanceDoc(aff_doc));
  GP_ASSIGN_OR_RETURN(teacher_features::FeaturesDoc features,
                      teacher_features::ReadFeaturesDoc(feat_doc));
  GP_ASSIGN_OR_RETURN(SafetensorsFile goal_tensors, SafetensorsFile::Open(goal_file));
  GP_ASSIGN_OR_RETURN(SafetensorsFile aff_tensors, SafetensorsFile::Open(aff_file));
  GP_ASSIGN_OR_RETURN(SafetensorsFile feat_tensors, SafetensorsFile::Open(feat_file));
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(artifact.frames_path));
  const int64_t T = artifact.doc.NumFrames();
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> frame_index, frames.Read<int64_t>("frame_index", {T}));
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> feat_frames,
                      feat_tensors.Read<int64_t>(teacher_features::kFrameIndexTensor, {T}));
  if (feat_frames != frame_index) {
    return InvalidInput(feat_file.string() + ": frame_index differs from the episode's " +
                        artifact.doc_path.string() + " (built from another artifact?)");
  }
  return CacheInputs{std::move(goal_masks),  std::move(goal_tensors), std::move(affordance),
                     std::move(aff_tensors), std::move(features),     std::move(feat_tensors),
                     std::move(frame_index)};
}

CacheFileHeader HeaderOf(const std::string& episode_id, const episode::EpisodeDoc& episode,
                         const CacheInputs& in, std::map<std::string, std::string> upstream) {
  const teacher_features::FeaturesDoc& f = in.features;
  CacheFileHeader h;
  h.episode_id = episode_id;
  h.frames = episode.NumFrames();
  h.views = f.views;
  h.teacher_id = f.teacher_id;
  h.geometry_grid_height = f.grid_height;
  h.geometry_grid_width = f.grid_width;
  h.goal_grid_height = in.goal.grid_height;
  h.goal_grid_width = in.goal.grid_width;
  h.geometry_dtype = f.dtype;
  h.resample = f.resample;
  h.rotation_layout = Rot6dLayoutName(in.affordance.rotation_layout);
  h.source_digest = episode.source.digest;
  h.slots = in.affordance.slots;
  h.dim = f.dim;
  h.goal_binary = in.goal.binary_threshold.has_value();
  h.upstream = std::move(upstream);
  return h;
}

// The "metadata" document of the header: everything a data loader needs besides the tensors.
json MetadataDoc(const episode::EpisodeDoc& episode, const CacheInputs& in,
                 const CacheFileHeader& h) {
  const teacher_features::FeaturesDoc& f = in.features;
  const affordance::AffordanceDoc& a = in.affordance;
  return {
      {"schema", kCacheSchema},
      {"schema_version", kCacheSchemaVersion},
      {"episode_id", h.episode_id},
      {"frames", h.frames},
      {"views", h.views},
      {"instruction", episode.instruction},
      {"fps", episode.fps},
      {"success", episode.success ? json(*episode.success) : json(nullptr)},
      {"source_digest", h.source_digest},
      {"teacher",
       {{"teacher_id", f.teacher_id},
        {"kind", f.teacher},
        {"teacher_grid", {f.teacher_grid_height, f.teacher_grid_width}},
        {"grid", {f.grid_height, f.grid_width}},
        {"dim", f.dim},
        {"dtype", std::string(DTypeName(f.dtype))},
        {"resample", f.resample},
        {"fp16_overflow", ToJson(f.fp16_overflow)},
        {"views", f.views}}},
      {"goal",
       {{"grid", {in.goal.grid_height, in.goal.grid_width}},
        {"binary_threshold", in.goal.binary_threshold ? json(*in.goal.binary_threshold) : json()},
        {"relevant_entities", ToJson(in.goal.relevant_entities)}}},
      {"affordance",
       {{"slots", a.slots},
        {"rotation_layout", h.rotation_layout},
        {"anchor", ToJson(a.anchor)},
        {"slot_assignment", ToJson(a.slot_assignment)},
        {"closure_from", a.closure_from}}},
      {"conventions",
       {{"frames", "named X_from_Y (COLMAP style); metres, radians"},
        {"images", "upright (row 0 = top); masks and features follow the image"},
        {"frame_index", "source row of each frame after the success / no-op filters"},
        {"goal/mask",
         "round(255 * covered fraction) on the decoder grid (adaptive_avg_pool2d bins)"},
        {"affordance/tokens", affordance::kTokenConvention},
        {"affordance/roles", affordance::kRolesConvention},
        {"geometry/features", "[T,V,h,w,D], views in `views` order (primary first); " + f.resample +
                                  " from the teacher grid"},
        {"geometry/valid", "1 where every teacher patch the token reads from was valid"}}},
      {"upstream", h.upstream}};
}

std::map<std::string, std::string> HeaderMetadata(const CacheFileHeader& h, const json& doc) {
  return {{"schema", kCacheSchema},
          {"schema_version", std::to_string(kCacheSchemaVersion)},
          {"episode_id", h.episode_id},
          {"frames", std::to_string(h.frames)},
          {"views", json(h.views).dump()},
          {"teacher_id", h.teacher_id},
          {"geometry_grid", json({h.geometry_grid_height, h.geometry_grid_width}).dump()},
          {"goal_grid", json({h.goal_grid_height, h.goal_grid_width}).dump()},
          {"geometry_dtype", std::string(DTypeName(h.geometry_dtype))},
          {"resample", h.resample},
          {"rotation_layout", h.rotation_layout},
          {"source_digest", h.source_digest},
          {"metadata", doc.dump()}};
}

// Goal masks are stored per camera; the cache is frame-major [T, V, ...] in the teacher's order.
Status WriteGoalMasks(SafetensorsStreamWriter& writer, const SafetensorsFile& goal,
                      const CacheFileHeader& h) {
  const int64_t T = h.frames;
  const auto V = static_cast<int64_t>(h.views.size());
  const int64_t hm = h.goal_grid_height;
  const int64_t wm = h.goal_grid_width;
  const auto cells = static_cast<size_t>(hm * wm);
  for (int64_t v = 0; v < V; ++v) {
    const std::string& view = h.views[static_cast<size_t>(v)];
    for (const bool binary : {false, true}) {
      if (binary && !h.goal_binary) continue;
      const std::string from = binary ? GridBinaryTensor(view) : GridTensor(view);
      GP_ASSIGN_OR_RETURN(auto bytes, goal.Bytes(from, DType::kU8, {T, hm, wm}));
      const char* to = binary ? "goal/mask_binary" : "goal/mask";
      for (int64_t t = 0; t < T; ++t) {
        const auto offset = (static_cast<size_t>(t * V + v)) * cells;
        GP_RETURN_IF_ERROR(
            writer.Write(to, offset, bytes.data() + static_cast<size_t>(t) * cells, cells));
      }
    }
  }
  return Status::Ok();
}

// Copies the upstream tensors into the cache file's frame-major layout.
Status WriteTensors(SafetensorsStreamWriter& writer, const CacheInputs& in,
                    const CacheFileHeader& h) {
  const int64_t T = h.frames;
  const int64_t K = h.slots;
  const auto V = static_cast<int64_t>(h.views.size());
  const int64_t gh = h.geometry_grid_height;
  const int64_t gw = h.geometry_grid_width;
  const auto width = static_cast<int64_t>(affordance::kTokenWidth);
  auto copy = [&](const std::string& to, const SafetensorsFile& from, const std::string& name,
                  DType dtype, const std::vector<int64_t>& shape) -> Status {
    GP_ASSIGN_OR_RETURN(auto bytes, from.Bytes(name, dtype, shape));
    return writer.Write(to, 0, bytes.data(), bytes.size());
  };
  GP_RETURN_IF_ERROR(writer.Write("frame_index", 0, in.frame_index.data(),
                                  in.frame_index.size() * sizeof(int64_t)));
  GP_RETURN_IF_ERROR(copy("affordance/tokens", in.affordance_tensors, affordance::kTokensTensor,
                          DType::kF32, {T, K, width}));
  GP_RETURN_IF_ERROR(copy("affordance/valid", in.affordance_tensors, affordance::kValidTensor,
                          DType::kU8, {T, K}));
  GP_RETURN_IF_ERROR(copy("geometry/features", in.feature_tensors,
                          teacher_features::kFeaturesTensor, h.geometry_dtype,
                          {T, V, gh, gw, h.dim}));
  GP_RETURN_IF_ERROR(copy("geometry/valid", in.feature_tensors, teacher_features::kValidTensor,
                          DType::kU8, {T, V, gh, gw}));
  return WriteGoalMasks(writer, in.goal_tensors, h);
}

Status CacheStage::RunEpisode(EpisodeContext& ctx) {
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact
  const episode::EpisodeDoc& episode = artifact->doc;
  if (episode.excluded) return Status::Ok();  // no training frames
  GP_ASSIGN_OR_RETURN(const CacheInputs in, ReadInputs(ctx, *artifact));
  const CacheFileHeader header =
      HeaderOf(ctx.episode.id, episode, in,
               {{"episode", artifact->digest},
                {"goal_masks", ctx.upstream.at("goal_masks").digest},
                {"affordance", ctx.upstream.at("affordance").digest},
                {"teacher_features", ctx.upstream.at("teacher_features").digest}});
  GP_ASSIGN_OR_RETURN(const CacheOptions opt, ParseCacheOptions(ctx.Option("cache")));
  GP_ASSIGN_OR_RETURN(
      auto writer,
      SafetensorsStreamWriter::Create(ctx.sink.StagePath(CacheFilePath(ctx.episode.id, opt.shards)),
                                      CacheTensorSpecs(header),
                                      HeaderMetadata(header, MetadataDoc(episode, in, header))));
  GP_RETURN_IF_ERROR(WriteTensors(*writer, in, header));
  return writer->Finish();
}

// "shard-NNNNN/<id>.safetensors" of a committed cache file: its last (id components + 1) parts.
std::string PathInCache(const fs::path& file, const std::string& episode_id) {
  const auto keep = 2 + static_cast<size_t>(std::count(episode_id.begin(), episode_id.end(), '/'));
  std::vector<fs::path> parts(file.begin(), file.end());
  fs::path rel;
  for (size_t i = parts.size() >= keep ? parts.size() - keep : 0; i < parts.size(); ++i)
    rel /= parts[i];
  return rel.generic_string();
}

class CacheIndexStage : public Stage {
 public:
  CacheIndexStage() {
    info_.name = "cache_index";
    info_.code_version = kCacheCodeVersion;
    info_.schema_version = "cache_index/1";
    info_.config_keys = {};
    info_.upstream = {"cache"};
    info_.scope = StageScope::kDataset;
    info_.output_folder = "cache";
  }
  const StageInfo& Info() const override { return info_; }
  Status RunDataset(DatasetContext& ctx) override;

 private:
  StageInfo info_;
};

// What the last index.json said of each episode, for the episodes whose cache file did not change
// since (DatasetEpisode::changed false): re-opening 100,000 files to re-read the same headers is
// most of a cache_index run. An unreadable last index just means reading every file.
struct LastIndex {
  std::optional<DatasetShape> shape;
  std::map<std::string, CacheIndexEntry> entries;
  std::set<std::string> skipped;
};

LastIndex ReadLastIndex(const DatasetContext& ctx) {
  LastIndex last;
  const fs::path path = ctx.previous.Find(kCacheIndexFile);
  if (path.empty()) return last;
  StatusOr<nlohmann::json> j = ReadJsonFile(path);
  if (!j.ok()) return last;
  StatusOr<CacheIndexDoc> doc = ParseCacheIndex(*j, path.string());
  if (!doc.ok()) return last;
  last.shape = doc->shape;
  for (CacheIndexEntry& e : doc->episodes) last.entries[e.episode_id] = std::move(e);
  last.skipped.insert(doc->skipped.begin(), doc->skipped.end());
  return last;
}

Status CacheIndexStage::RunDataset(DatasetContext& ctx) {
  const fs::path index_path = ctx.Output(kCacheIndexFile);
  const LastIndex last = ReadLastIndex(ctx);
  CacheIndexDoc index;
  uint64_t read = 0;
  uint64_t reused = 0;
  // One episode's cache file of this shape: in the index, or failed when the dataset has another.
  auto add = [&](const std::string& id, const fs::path& file, const DatasetShape& shape,
                 CacheIndexEntry entry) {
    if (!index.shape) index.shape = shape;
    if (!(shape == *index.shape)) {
      index.failed.push_back({id, "cache: " + file.string() + " has " + ToJson(shape).dump() +
                                      ", the dataset has " + ToJson(*index.shape).dump()});
      return;
    }
    index.episodes.push_back(std::move(entry));
  };
  for (const DatasetEpisode& de : ctx.episodes) {
    const std::string& id = de.episode.id;
    if (!de.ok) {
      index.failed.push_back({id, de.error});
      continue;
    }
    const UpstreamOutputs& up = de.upstream.at("cache");
    size_t which = up.files.size();
    for (size_t i = 0; i < up.files.size(); ++i) {
      if (up.files[i].extension() == ".safetensors") which = i;
    }
    if (!de.changed) {
      // Listed before with this very file, so with the dataset's shape of then.
      auto was = last.entries.find(id);
      if (which < up.files.size() && was != last.entries.end() && last.shape &&
          was->second.digest == up.file_digests[which]) {
        ++reused;
        add(id, up.files[which], *last.shape, was->second);
        continue;
      }
      if (which == up.files.size() && last.skipped.contains(id)) {
        ++reused;
        index.skipped.push_back(id);
        continue;
      }
    }
    if (which == up.files.size()) {
      index.skipped.push_back(id);  // excluded by the filters, or not an episode of a root stage
      continue;
    }
    ++read;
    const fs::path& file = up.files[which];
    GP_ASSIGN_OR_RETURN(SafetensorsFile st, SafetensorsFile::Open(file));
    StatusOr<CacheFileHeader> header = ParseCacheFileHeader(st.metadata(), file.string());
    if (!header.ok()) {
      index.failed.push_back({id, "cache: " + header.status().message()});
      continue;
    }
    add(id, file, DatasetShape::Of(*header),
        {id, PathInCache(file, id), static_cast<uint64_t>(header->frames),
         static_cast<uint64_t>(fs::file_size(file)), up.file_digests[which]});
  }
  ctx.sink.Metrics({{"episodes_read", read}, {"episodes_reused", reused}});
  return WriteFileAtomic(index_path, ToJson(index).dump(1) + "\n", index_path.parent_path());
}

}  // namespace

std::unique_ptr<Stage> MakeCacheStage() { return std::make_unique<CacheStage>(); }
std::unique_ptr<Stage> MakeCacheIndexStage() { return std::make_unique<CacheIndexStage>(); }

}  // namespace giftprep::cache

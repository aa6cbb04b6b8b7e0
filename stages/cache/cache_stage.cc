#include "stages/cache/cache_stage.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/hash.h"
#include "pipeline/json_file.h"
#include "pipeline/tensor_file.h"
#include "stages/affordance/tokens.h"
#include "stages/cache/cache_options.h"
#include "stages/episode/episode_doc.h"

namespace giftprep::cache {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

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

Status CacheStage::RunEpisode(EpisodeContext& ctx) {
  const std::string& id = ctx.episode.id;
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact
  const episode::EpisodeDoc& episode = artifact->doc;
  if (episode.excluded) return Status::Ok();  // no training frames
  GP_ASSIGN_OR_RETURN(fs::path goal_path, Require(ctx.upstream.at("goal_masks"), "goal_masks",
                                                  "goal_masks.safetensors", id));
  GP_ASSIGN_OR_RETURN(fs::path goal_doc_path,
                      Require(ctx.upstream.at("goal_masks"), "goal_masks", "goal_masks.json", id));
  GP_ASSIGN_OR_RETURN(fs::path aff_path, Require(ctx.upstream.at("affordance"), "affordance",
                                                 "affordance.safetensors", id));
  GP_ASSIGN_OR_RETURN(fs::path aff_doc_path,
                      Require(ctx.upstream.at("affordance"), "affordance", "affordance.json", id));
  GP_ASSIGN_OR_RETURN(fs::path feat_path, Require(ctx.upstream.at("teacher_features"),
                                                  "teacher_features", "features.safetensors", id));
  GP_ASSIGN_OR_RETURN(fs::path feat_doc_path, Require(ctx.upstream.at("teacher_features"),
                                                      "teacher_features", "features.json", id));
  GP_ASSIGN_OR_RETURN(const json goal_doc, ReadJsonFile(goal_doc_path));
  GP_ASSIGN_OR_RETURN(const json aff_doc, ReadJsonFile(aff_doc_path));
  GP_ASSIGN_OR_RETURN(const json feat_doc, ReadJsonFile(feat_doc_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(artifact->frames_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile goal, SafetensorsFile::Open(goal_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile aff, SafetensorsFile::Open(aff_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile feat, SafetensorsFile::Open(feat_path));

  const int64_t T = episode.NumFrames();
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> frame_index, frames.Read<int64_t>("frame_index", {T}));
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> feat_frames, feat.Read<int64_t>("frame_index", {T}));
  if (feat_frames != frame_index) {
    return InvalidInput(feat_path.string() + ": frame_index differs from the episode's " +
                        artifact->doc_path.string() + " (built from another artifact?)");
  }
  JsonFields feat_fields(feat_doc, feat_doc_path.string());
  JsonFields goal_fields(goal_doc, goal_doc_path.string());
  JsonFields aff_fields(aff_doc, aff_doc_path.string());
  const auto views = feat_fields.Get<std::vector<std::string>>("views");
  const auto grid = feat_fields.Get<std::vector<int64_t>>("grid");
  const auto D = feat_fields.Get<int64_t>("dim");
  const auto dtype_name = feat_fields.Get<std::string>("dtype");
  const auto teacher_id = feat_fields.Get<std::string>("teacher_id");
  const auto resample = feat_fields.Get<std::string>("resample");
  const auto goal_grid = goal_fields.Get<std::vector<int64_t>>("grid");
  const auto K = aff_fields.Get<int64_t>("slots");
  const auto rotation_layout = aff_fields.Get<std::string>("rotation_layout");
  if (grid.size() != 2) feat_fields.Fail("grid", "expected [h, w]");
  if (goal_grid.size() != 2) goal_fields.Fail("grid", "expected [h, w]");
  for (const JsonFields* f : {&feat_fields, &goal_fields, &aff_fields})
    GP_RETURN_IF_ERROR(f->status());
  const auto V = static_cast<int64_t>(views.size());
  const int64_t h = grid[0], w = grid[1];
  GP_ASSIGN_OR_RETURN(DType feat_dtype, ParseDType(dtype_name));
  const int64_t hm = goal_grid[0], wm = goal_grid[1];
  const bool binary = !goal_doc.value("binary_threshold", json()).is_null();
  const auto token_width = static_cast<int64_t>(affordance::kTokenWidth);

  std::vector<TensorSpec> specs = {{"frame_index", DType::kI64, {T}},
                                   {"goal/mask", DType::kU8, {T, V, hm, wm}},
                                   {"affordance/tokens", DType::kF32, {T, K, token_width}},
                                   {"affordance/valid", DType::kU8, {T, K}},
                                   {"geometry/features", feat_dtype, {T, V, h, w, D}},
                                   {"geometry/valid", DType::kU8, {T, V, h, w}}};
  if (binary) specs.push_back({"goal/mask_binary", DType::kU8, {T, V, hm, wm}});

  const json upstream_digests = {{"episode", artifact->digest},
                                 {"goal_masks", ctx.upstream.at("goal_masks").digest},
                                 {"affordance", ctx.upstream.at("affordance").digest},
                                 {"teacher_features", ctx.upstream.at("teacher_features").digest}};
  const std::string& source_digest = episode.source.digest;
  json meta_doc = {
      {"schema", "giftprep.cache"},
      {"schema_version", 1},
      {"episode_id", id},
      {"frames", T},
      {"views", views},
      {"instruction", episode.instruction},
      {"fps", episode.fps},
      {"success", episode.success ? json(*episode.success) : json(nullptr)},
      {"source_digest", source_digest},
      {"teacher",
       {{"teacher_id", teacher_id},
        {"kind", feat_fields.Raw("teacher")},
        {"teacher_grid", feat_fields.Raw("teacher_grid")},
        {"grid", grid},
        {"dim", D},
        {"dtype", dtype_name},
        {"resample", resample},
        {"fp16_overflow", feat_doc.value("fp16_overflow", json())},
        {"views", views}}},
      {"goal",
       {{"grid", goal_grid},
        {"binary_threshold", goal_doc.value("binary_threshold", json())},
        {"relevant_entities", goal_doc.value("relevant_entities", json::array())}}},
      {"affordance",
       {{"slots", K},
        {"rotation_layout", rotation_layout},
        {"anchor", aff_doc.value("anchor", json())},
        {"slot_assignment", aff_doc.value("slot_assignment", json::array())},
        {"closure_from", aff_doc.value("closure_from", json())}}},
      {"conventions",
       {{"frames", "named X_from_Y (COLMAP style); metres, radians"},
        {"images", "upright (row 0 = top); masks and features follow the image"},
        {"frame_index", "source row of each frame after the success / no-op filters"},
        {"goal/mask",
         "round(255 * covered fraction) on the decoder grid (adaptive_avg_pool2d bins)"},
        {"affordance/tokens", aff_doc.value("conventions", json::object()).value("token", "")},
        {"affordance/roles", aff_doc.value("conventions", json::object()).value("roles", "")},
        {"geometry/features", "[T,V,h,w,D], views in `views` order (primary first); " + resample +
                                  " from the teacher grid"},
        {"geometry/valid", "1 where every teacher patch the token reads from was valid"}}},
      {"upstream", upstream_digests}};
  const std::map<std::string, std::string> metadata = {
      {"schema", "giftprep.cache"},
      {"schema_version", "1"},
      {"episode_id", id},
      {"frames", std::to_string(T)},
      {"views", json(views).dump()},
      {"teacher_id", teacher_id},
      {"geometry_grid", json({h, w}).dump()},
      {"goal_grid", json({hm, wm}).dump()},
      {"geometry_dtype", std::string(DTypeName(feat_dtype))},
      {"resample", resample},
      {"rotation_layout", rotation_layout},
      {"source_digest", source_digest},
      {"metadata", meta_doc.dump()}};
  GP_ASSIGN_OR_RETURN(const CacheOptions opt, ParseCacheOptions(ctx.Option("cache")));
  const int64_t shards = opt.shards;
  GP_ASSIGN_OR_RETURN(auto writer,
                      SafetensorsStreamWriter::Create(ctx.sink.StagePath(CacheFilePath(id, shards)),
                                                      specs, metadata));

  auto copy = [&](const std::string& to, const SafetensorsFile& from, const std::string& name,
                  DType dtype, const std::vector<int64_t>& shape) -> Status {
    GP_ASSIGN_OR_RETURN(auto bytes, from.Bytes(name, dtype, shape));
    return writer->Write(to, 0, bytes.data(), bytes.size());
  };
  GP_RETURN_IF_ERROR(
      writer->Write("frame_index", 0, frame_index.data(), frame_index.size() * sizeof(int64_t)));
  GP_RETURN_IF_ERROR(copy("affordance/tokens", aff, "tokens", DType::kF32, {T, K, token_width}));
  GP_RETURN_IF_ERROR(copy("affordance/valid", aff, "valid", DType::kU8, {T, K}));
  GP_RETURN_IF_ERROR(copy("geometry/features", feat, "features", feat_dtype, {T, V, h, w, D}));
  GP_RETURN_IF_ERROR(copy("geometry/valid", feat, "valid", DType::kU8, {T, V, h, w}));
  // Goal masks are stored per camera; the cache is frame-major [T, V, ...] in the teacher's order.
  const auto cells = static_cast<size_t>(hm * wm);
  for (int64_t v = 0; v < V; ++v) {
    for (const std::string& kind : binary ? std::vector<std::string>{"grid", "grid_binary"}
                                          : std::vector<std::string>{"grid"}) {
      GP_ASSIGN_OR_RETURN(auto bytes, goal.Bytes(views[static_cast<size_t>(v)] + "/" + kind,
                                                 DType::kU8, {T, hm, wm}));
      const std::string to = kind == "grid" ? "goal/mask" : "goal/mask_binary";
      for (int64_t t = 0; t < T; ++t) {
        const auto offset = (static_cast<size_t>(t * V + v)) * cells;
        GP_RETURN_IF_ERROR(
            writer->Write(to, offset, bytes.data() + static_cast<size_t>(t) * cells, cells));
      }
    }
  }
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

// What every episode file must agree on.
struct DatasetShape {
  json views, teacher_id, geometry_grid, goal_grid, dim, slots;
  bool operator==(const DatasetShape&) const = default;
  json ToJson() const {
    return {{"views", views},
            {"teacher_id", teacher_id},
            {"geometry_grid", geometry_grid},
            {"goal_grid", goal_grid},
            {"dim", dim},
            {"slots", slots}};
  }
};

Status CacheIndexStage::RunDataset(DatasetContext& ctx) {
  const fs::path index_path = ctx.Output("index.json");
  json episodes = json::array();
  json failed = json::array();
  json skipped = json::array();
  std::optional<DatasetShape> dataset;
  uint64_t total_frames = 0, total_bytes = 0;
  for (const DatasetEpisode& de : ctx.episodes) {
    const std::string& id = de.episode.id;
    if (!de.ok) {
      failed.push_back({{"episode_id", id}, {"error", de.error}});
      continue;
    }
    const UpstreamOutputs& up = de.upstream.at("cache");
    size_t which = up.files.size();
    for (size_t i = 0; i < up.files.size(); ++i) {
      if (up.files[i].extension() == ".safetensors") which = i;
    }
    if (which == up.files.size()) {
      skipped.push_back(id);  // excluded by the filters, or not an episode of a root stage
      continue;
    }
    const fs::path& file = up.files[which];
    GP_ASSIGN_OR_RETURN(SafetensorsFile st, SafetensorsFile::Open(file));
    const auto& md = st.metadata();
    auto field = [&](const std::string& key) -> json {
      auto it = md.find(key);
      if (it == md.end()) return json();
      json v = json::parse(it->second, nullptr, false);
      return v.is_discarded() ? json(it->second) : v;
    };
    const json meta = field("metadata");
    const auto member = [&](const char* section, const char* key) -> json {
      if (!meta.is_object() || !meta.contains(section) || !meta[section].is_object()) return {};
      return meta[section].value(key, json());
    };
    const json frames_json = field("frames");
    if (!frames_json.is_number_unsigned()) {
      return InvalidInput(file.string() + ": __metadata__.frames: expected a count, got " +
                          frames_json.dump());
    }
    const DatasetShape shape{
        field("views"),           md.contains("teacher_id") ? json(md.at("teacher_id")) : json(),
        field("geometry_grid"),   field("goal_grid"),
        member("teacher", "dim"), member("affordance", "slots")};
    if (!dataset) dataset = shape;
    if (!(shape == *dataset)) {
      failed.push_back({{"episode_id", id},
                        {"error", "cache: " + file.string() + " has " + shape.ToJson().dump() +
                                      ", the dataset has " + dataset->ToJson().dump()}});
      continue;
    }
    const auto frames = frames_json.get<uint64_t>();
    const uint64_t bytes = fs::file_size(file);
    total_frames += frames;
    total_bytes += bytes;
    episodes.push_back({{"episode_id", id},
                        {"path", PathInCache(file, id)},
                        {"frames", frames},
                        {"bytes", bytes},
                        {"digest", up.file_digests[which]}});
  }
  json index = {{"schema", "giftprep.cache_index"}, {"schema_version", 1}};
  if (dataset) index.update(dataset->ToJson());
  index["totals"] = {
      {"episodes", episodes.size()}, {"frames", total_frames}, {"bytes", total_bytes}};
  index["episodes"] = std::move(episodes);
  index["failed"] = std::move(failed);
  index["skipped"] = std::move(skipped);
  return WriteFileAtomic(index_path, index.dump(1) + "\n", index_path.parent_path());
}

}  // namespace

std::string CacheFilePath(const std::string& episode_id, int64_t shards) {
  const uint64_t h = std::stoull(HashBytes(episode_id).substr(0, 16), nullptr, 16);
  char shard[32];
  std::snprintf(shard, sizeof(shard), "shard-%05llu/",
                static_cast<unsigned long long>(h % static_cast<uint64_t>(shards)));
  return shard + episode_id + ".safetensors";
}

std::unique_ptr<Stage> MakeCacheStage() { return std::make_unique<CacheStage>(); }
std::unique_ptr<Stage> MakeCacheIndexStage() { return std::make_unique<CacheIndexStage>(); }

}  // namespace giftprep::cache

#include "stages/teacher_features/teacher_features_stage.h"

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/fs.h"
#include "pipeline/half.h"
#include "pipeline/tensor_file.h"
#include "stages/episode/episode_doc.h"
#include "stages/teacher_features/builtin_teacher.h"
#include "stages/teacher_features/external_teacher.h"
#include "stages/teacher_features/features_doc.h"
#include "stages/teacher_features/precomputed_teacher.h"
#include "stages/teacher_features/resample.h"
#include "stages/teacher_features/teacher_features_options.h"

namespace giftprep::teacher_features {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// External teacher processes live as long as the stage (one `make`), shared by the episode
// workers: at most `max_processes` of them, since each may hold a GPU model.
class ExternalTeacherPool {
 public:
  StatusOr<std::unique_ptr<ExternalTeacher>> Acquire(const ExternalTeacherOptions& options,
                                                     int max_processes) {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return !idle_.empty() || live_ < max_processes; });
    if (!idle_.empty()) {
      auto teacher = std::move(idle_.back());
      idle_.pop_back();
      return teacher;
    }
    ++live_;
    lock.unlock();
    auto started = ExternalTeacher::Start(options);
    if (!started.ok()) {
      Drop();
      return started.status();
    }
    return std::move(*started);
  }
  // A teacher that failed (crash, timeout, bad reply) is dropped; a fresh one starts next time.
  void Release(std::unique_ptr<ExternalTeacher> teacher) {
    if (!teacher->usable()) {
      teacher.reset();
      Drop();
      return;
    }
    std::lock_guard<std::mutex> lock(mu_);
    idle_.push_back(std::move(teacher));
    cv_.notify_one();
  }

 private:
  void Drop() {
    std::lock_guard<std::mutex> lock(mu_);
    --live_;
    cv_.notify_one();
  }
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::unique_ptr<ExternalTeacher>> idle_;
  int live_ = 0;
};

// One view's inputs in the artifact, mapped.
struct ViewSource {
  std::string name;
  int64_t height = 0, width = 0;
  const uint8_t* rgb = nullptr;
  const float* depth = nullptr;
  std::array<double, 9> intrinsics{};
  size_t camera_index = 0;  // in the artifact's camera order (cam_from_world's second axis)
};

class TeacherFeaturesStage : public Stage {
 public:
  TeacherFeaturesStage() {
    info_.name = "teacher_features";
    info_.code_version = kTeacherFeaturesCodeVersion;
    info_.schema_version = "teacher_features/1";
    info_.config_keys = {"teacher_features"};
    info_.upstream = {"replay", "ingest"};
    info_.options_schema = TeacherFeaturesOptionsSchema();
  }
  const StageInfo& Info() const override { return info_; }
  Status ValidateOptions(const json& config) const override {
    return ParseTeacherFeaturesOptions(LookupDotted(config, "teacher_features")).status();
  }
  std::vector<fs::path> ExtraInputs(const EpisodeRef& episode, const json& config) const override {
    auto opt = ParseTeacherFeaturesOptions(LookupDotted(config, "teacher_features"));
    if (!opt.ok() || opt->teacher != "precomputed") return {};
    PrecomputedTeacherOptions p = opt->precomputed;
    p.workspace_root = episode.workspace_root();
    return {p.PathFor(episode.id)};
  }
  Status RunEpisode(EpisodeContext& ctx) override;

 private:
  // Runs the teacher over the episode and writes the feature file; `bf16` selects the storage
  // dtype. Sets `overflow` (and returns Ok without finishing the file) when fp16 storage would
  // overflow, so the caller can redo the episode in bf16.
  Status Produce(EpisodeContext& ctx, const TeacherFeaturesOptions& o, Teacher& teacher,
                 const std::vector<ViewSource>& views, const SafetensorsFile& frames, int64_t T,
                 bool bf16, bool& overflow, FeaturesDoc& doc) const;

  StageInfo info_;
  mutable ExternalTeacherPool pool_;
};

Status TeacherFeaturesStage::RunEpisode(EpisodeContext& ctx) {
  GP_ASSIGN_OR_RETURN(std::optional<episode::EpisodeArtifact> artifact,
                      episode::LoadEpisodeArtifact(ctx.upstream));
  if (!artifact) return Status::Ok();  // the episode has no artifact
  const episode::EpisodeDoc& episode_doc = artifact->doc;
  GP_ASSIGN_OR_RETURN(TeacherFeaturesOptions o,
                      ParseTeacherFeaturesOptions(ctx.Option("teacher_features")));
  o.external.working_dir = ctx.episode.workspace_root();
  o.precomputed.workspace_root = ctx.episode.workspace_root();
  const int64_t T = episode_doc.NumFrames();
  GP_ASSIGN_OR_RETURN(SafetensorsFile frames, SafetensorsFile::Open(artifact->frames_path));
  GP_ASSIGN_OR_RETURN(SafetensorsFile images, SafetensorsFile::Open(artifact->views_path));

  std::vector<std::string> camera_names;
  for (const episode::CameraDoc& c : episode_doc.cameras) camera_names.push_back(c.name);
  const std::vector<std::string> order = o.views.empty() ? camera_names : o.views;
  GP_ASSIGN_OR_RETURN(
      std::vector<double> K_all,
      frames.Read<double>("intrinsics", {static_cast<int64_t>(camera_names.size()), 3, 3}));
  std::vector<ViewSource> views;
  for (const std::string& name : order) {
    auto it = std::find(camera_names.begin(), camera_names.end(), name);
    if (it == camera_names.end()) {
      return InvalidConfig("teacher_features.views: '" + name + "' is not a camera of episode " +
                           ctx.episode.id + " (it has: " + json(camera_names).dump() + ")");
    }
    const auto index = static_cast<size_t>(it - camera_names.begin());
    const episode::CameraDoc& cam = episode_doc.cameras[index];
    ViewSource v;
    v.name = name;
    v.height = cam.height;
    v.width = cam.width;
    GP_ASSIGN_OR_RETURN(auto rgb,
                        images.Bytes(name + "/rgb", DType::kU8, {T, v.height, v.width, 3}));
    v.rgb = reinterpret_cast<const uint8_t*>(rgb.data());
    if (images.Has(name + "/depth")) {
      GP_ASSIGN_OR_RETURN(auto depth,
                          images.Bytes(name + "/depth", DType::kF32, {T, v.height, v.width}));
      v.depth = reinterpret_cast<const float*>(depth.data());
    }
    std::copy_n(K_all.begin() + static_cast<std::ptrdiff_t>(index * 9), 9, v.intrinsics.begin());
    v.camera_index = index;
    views.push_back(std::move(v));
  }

  FeaturesDoc doc;
  auto run = [&](Teacher& teacher) -> Status {
    bool overflow = false;
    GP_RETURN_IF_ERROR(Produce(ctx, o, teacher, views, frames, T, false, overflow, doc));
    if (!overflow) return Status::Ok();
    ctx.sink.Warn("teacher_features: episode " + ctx.episode.id + ": " +
                  ToJson(doc.fp16_overflow).dump() + "; stored as BF16");
    const std::optional<Fp16Overflow> overflow_record = doc.fp16_overflow;
    GP_RETURN_IF_ERROR(Produce(ctx, o, teacher, views, frames, T, true, overflow, doc));
    doc.fp16_overflow = overflow_record;
    return Status::Ok();
  };
  if (o.teacher == "external") {
    GP_ASSIGN_OR_RETURN(auto teacher, pool_.Acquire(o.external, o.external_max_processes));
    Status s = run(*teacher);
    pool_.Release(std::move(teacher));
    GP_RETURN_IF_ERROR(s);
  } else if (o.teacher == "precomputed") {
    auto teacher = MakePrecomputedTeacher(o.precomputed);
    GP_RETURN_IF_ERROR(run(*teacher));
  } else {
    auto teacher = MakeBuiltinTeacher(o.builtin);
    GP_RETURN_IF_ERROR(run(*teacher));
  }
  const fs::path out = ctx.Output(kFeaturesDocFile);
  return WriteFileAtomic(out, ToJson(doc).dump(1) + "\n", out.parent_path());
}

// The document's fields known before the first frame (features.json's header).
FeaturesDoc HeaderDocOf(const std::string& id, const TeacherDescription& desc,
                        const TeacherFeaturesOptions& o, const std::vector<ViewSource>& views,
                        DType storage, int64_t T) {
  FeaturesDoc doc;
  doc.episode_id = id;
  doc.teacher_id = desc.teacher_id;
  doc.teacher = o.teacher;
  doc.teacher_grid_height = desc.grid_height;
  doc.teacher_grid_width = desc.grid_width;
  doc.dim = desc.dim;
  doc.grid_height = o.grid_height;
  doc.grid_width = o.grid_width;
  for (const ViewSource& v : views) doc.views.push_back(v.name);
  doc.resample = ResampleModeName(o.mode);
  doc.dtype = storage;
  doc.frames = T;
  return doc;
}

std::map<std::string, std::string> TensorMetadata(const FeaturesDoc& doc) {
  return {{"schema", kFeaturesSchema},
          {"schema_version", std::to_string(kFeaturesSchemaVersion)},
          {"episode_id", doc.episode_id},
          {"teacher_id", doc.teacher_id},
          {"dtype", std::string(DTypeName(doc.dtype))},
          {"views", json(doc.views).dump()},
          {"grid", json({doc.grid_height, doc.grid_width}).dump()},
          {"metadata", HeaderJson(doc).dump()}};
}

// The teacher's answer for one frame: [V, Hg, Wg, D] finite features and [V, Hg, Wg] validity
// (all valid when it sends none). `where` names the episode and frame.
Status CheckTeacherOutput(TeacherOutput& out, const TeacherDescription& desc,
                          const std::vector<ViewSource>& views, const std::string& where) {
  const auto V = static_cast<int64_t>(views.size());
  const int64_t gh = desc.grid_height, gw = desc.grid_width, D = desc.dim;
  const auto teacher_cells = static_cast<size_t>(gh * gw);
  if (out.features.size() != static_cast<size_t>(V) * teacher_cells * static_cast<size_t>(D)) {
    return InvalidInput("teacher_features: teacher " + desc.teacher_id + " returned " +
                        std::to_string(out.features.size()) + " values for " + where +
                        ", expected [V " + std::to_string(V) + ", Hg " + std::to_string(gh) +
                        ", Wg " + std::to_string(gw) + ", D " + std::to_string(D) + "]");
  }
  if (out.valid.empty()) out.valid.assign(static_cast<size_t>(V) * teacher_cells, 1);
  if (out.valid.size() != static_cast<size_t>(V) * teacher_cells) {
    return InvalidInput("teacher_features: teacher " + desc.teacher_id + " returned " +
                        std::to_string(out.valid.size()) + " validity flags for " + where +
                        ", expected " + std::to_string(V * gh * gw));
  }
  for (size_t i = 0; i < out.features.size(); ++i) {
    if (!std::isfinite(out.features[i])) {
      const size_t cell = i / static_cast<size_t>(D);
      return InvalidInput("teacher_features: teacher " + desc.teacher_id + " gave " +
                          (std::isnan(out.features[i]) ? "NaN" : "Inf") + " at " + where +
                          " view '" + views[cell / teacher_cells].name + "' patch (" +
                          std::to_string((cell % teacher_cells) / static_cast<size_t>(gw)) + ", " +
                          std::to_string(cell % static_cast<size_t>(gw)) + ") channel " +
                          std::to_string(i % static_cast<size_t>(D)));
    }
  }
  return Status::Ok();
}

// Points the frame's views at frame t's images and camera poses ([T, cameras, 3, 4]).
void PointFrameAt(int64_t t, const std::vector<ViewSource>& views,
                  const std::vector<TeacherView>& meta, const std::vector<double>& cam_from_world,
                  size_t cameras, TeacherFrame& frame) {
  for (size_t v = 0; v < views.size(); ++v) {
    TeacherView& tv = frame.views[v];
    tv = meta[v];
    const auto pixels = static_cast<size_t>(views[v].height * views[v].width);
    tv.rgb = views[v].rgb + static_cast<size_t>(t) * pixels * 3;
    tv.depth = views[v].depth ? views[v].depth + static_cast<size_t>(t) * pixels : nullptr;
    std::copy_n(cam_from_world.begin() +
                    static_cast<std::ptrdiff_t>(
                        (static_cast<size_t>(t) * cameras + views[v].camera_index) * 12),
                12, tv.cam_from_world.begin());
  }
}

Status TeacherFeaturesStage::Produce(EpisodeContext& ctx, const TeacherFeaturesOptions& o,
                                     Teacher& teacher, const std::vector<ViewSource>& views,
                                     const SafetensorsFile& frames, int64_t T, bool bf16,
                                     bool& overflow, FeaturesDoc& doc) const {
  overflow = false;
  const std::string& id = ctx.episode.id;
  const auto V = static_cast<int64_t>(views.size());
  std::vector<TeacherView> meta(views.size());
  for (size_t v = 0; v < views.size(); ++v) {
    meta[v].name = views[v].name;
    meta[v].height = views[v].height;
    meta[v].width = views[v].width;
    meta[v].intrinsics = views[v].intrinsics;
  }
  GP_RETURN_IF_ERROR(teacher.BeginEpisode(id, T, meta));
  const TeacherDescription desc = teacher.Description();
  const int64_t gh = desc.grid_height, gw = desc.grid_width, D = desc.dim;
  const int64_t h = o.grid_height, w = o.grid_width;
  if (desc.needs_depth) {
    for (const ViewSource& v : views) {
      if (v.depth == nullptr) {
        return InvalidInput("teacher_features: teacher " + desc.teacher_id +
                            " needs depth and episode " + id + " view '" + v.name +
                            "' has none (replay.depth: false?)");
      }
    }
  }
  GP_ASSIGN_OR_RETURN(std::vector<int64_t> frame_index, frames.Read<int64_t>("frame_index", {T}));
  GP_ASSIGN_OR_RETURN(std::vector<double> cam_from_world,
                      frames.Read<double>("cam_from_world", {T, -1, 3, 4}));
  const size_t cameras = T == 0 ? 0 : cam_from_world.size() / (static_cast<size_t>(T) * 12);

  const Resampler resampler(o.mode, gh, gw, h, w, D);
  const DType storage = bf16 ? DType::kBF16 : DType::kF16;
  doc = HeaderDocOf(id, desc, o, views, storage, T);
  GP_ASSIGN_OR_RETURN(auto writer,
                      SafetensorsStreamWriter::Create(ctx.Output(kFeaturesTensorFile),
                                                      {{kFeaturesTensor, storage, {T, V, h, w, D}},
                                                       {kValidTensor, DType::kU8, {T, V, h, w}},
                                                       {kFrameIndexTensor, DType::kI64, {T}}},
                                                      TensorMetadata(doc)));
  GP_RETURN_IF_ERROR(writer->Write(kFrameIndexTensor, 0, frame_index.data(),
                                   frame_index.size() * sizeof(int64_t)));
  const size_t teacher_cells = static_cast<size_t>(gh * gw);
  const size_t student_cells = static_cast<size_t>(h * w);
  const size_t per_view_out = student_cells * static_cast<size_t>(D);
  std::vector<float> resampled(static_cast<size_t>(V) * per_view_out);
  std::vector<uint8_t> valid(static_cast<size_t>(V) * student_cells);
  std::vector<uint16_t> stored(resampled.size());
  std::vector<size_t> invalid_tokens(views.size(), 0);
  float max_abs = 0;
  TeacherOutput out;
  TeacherFrame frame;
  frame.episode_id = id;
  frame.views.resize(views.size());
  for (int64_t t = 0; t < T; ++t) {
    frame.frame = t;
    frame.source_frame = frame_index[static_cast<size_t>(t)];
    PointFrameAt(t, views, meta, cam_from_world, cameras, frame);
    out.features.clear();
    out.valid.clear();
    GP_RETURN_IF_ERROR(teacher.Infer(frame, out));
    GP_RETURN_IF_ERROR(
        CheckTeacherOutput(out, desc, views, "episode " + id + " frame " + std::to_string(t)));
    for (size_t v = 0; v < views.size(); ++v) {
      resampler.Run(out.features.data() + v * teacher_cells * static_cast<size_t>(D),
                    out.valid.data() + v * teacher_cells, resampled.data() + v * per_view_out,
                    valid.data() + v * student_cells);
      for (size_t c = 0; c < student_cells; ++c)
        invalid_tokens[v] += valid[v * student_cells + c] == 0;
    }
    uint16_t* bits = stored.data();
    if (bf16) {
      FloatsToBfloat16s(resampled.data(), bits, resampled.size());
      for (float x : resampled) max_abs = std::max(max_abs, std::fabs(x));
    } else {
      const float frame_max = FloatsToHalves(resampled.data(), bits, resampled.size());
      max_abs = std::max(max_abs, frame_max);
      if (frame_max > kHalfMax) {
        overflow = true;
        doc.fp16_overflow = Fp16Overflow{t, frame_max};
        return Status::Ok();  // the writer's destructor removes the unfinished file
      }
    }
    // Written synchronously: a background writer thread (and sync_file_range) measured no
    // faster on the 2-core machine (tests/bench/teacher_bench.cc).
    const auto tt = static_cast<uint64_t>(t);
    GP_RETURN_IF_ERROR(
        writer->Write(kFeaturesTensor, tt * stored.size() * 2, stored.data(), stored.size() * 2));
    GP_RETURN_IF_ERROR(writer->Write(kValidTensor, tt * valid.size(), valid.data(), valid.size()));
    ctx.sink.ReportProgress(static_cast<uint64_t>(t) + 1, static_cast<uint64_t>(T), "frames");
  }
  GP_RETURN_IF_ERROR(writer->Finish());
  for (size_t v = 0; v < views.size(); ++v) {
    const double tokens = static_cast<double>(static_cast<size_t>(T) * student_cells);
    doc.per_view[views[v].name] = {static_cast<int64_t>(invalid_tokens[v]),
                                   T == 0 ? 0.0 : static_cast<double>(invalid_tokens[v]) / tokens};
  }
  doc.max_abs = max_abs;
  doc.fp16_overflow = std::nullopt;
  return Status::Ok();
}

}  // namespace

std::unique_ptr<Stage> MakeTeacherFeaturesStage() {
  return std::make_unique<TeacherFeaturesStage>();
}

}  // namespace giftprep::teacher_features

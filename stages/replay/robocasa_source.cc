#include "stages/replay/robocasa_source.h"

#include <algorithm>
#include <cctype>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "pipeline/fs.h"
#include "pipeline/json_file.h"
#include "stages/lerobot_export/mp4_reader.h"
#include "stages/lerobot_export/parquet_table.h"
#include "stages/replay/robocasa_files.h"
#include "stages/replay/robocasa_meta.h"
#include "stages/replay/sim_source.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kKind = "robocasa_lerobot";
constexpr const char* kImagePrefix = "observation.images.";
constexpr int kMaxSearchDepth = 8;
// Bounds on what one episode's files may claim: a composed kitchen's XML is a few MB, its
// states a few MB; the limits leave room for long episodes and stop a corrupt file early.
constexpr size_t kMaxModelXmlBytes = size_t{256} << 20;
constexpr size_t kMaxStateValues = size_t{1} << 28;
constexpr int64_t kMaxParquetBytes = int64_t{1} << 30;
constexpr int64_t kMaxVideoPixels = int64_t{4096} * 4096;
// info.json, dataset_meta.json and ep_meta.json (its size; ParseRoboCasaEpMeta bounds its
// nesting): the first two are dumped later, so their nesting is bounded here.
constexpr JsonFileLimits kMetadataJson{
    .max_bytes = size_t{64} << 20, .max_depth = 64, .what = "metadata file"};

// A metadata file's text, bounded in size.
StatusOr<std::string> ReadTextBounded(const fs::path& path) {
  return ReadFileAtMost(path, kMetadataJson.max_bytes, kMetadataJson.what);
}

// A metadata file's JSON object, bounded in size and nesting (it is dumped later).
StatusOr<json> ReadJsonObject(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(json doc, ReadJsonFile(path, kMetadataJson));
  if (!doc.is_object()) return InvalidInput(path.string() + ": not a JSON object");
  return doc;
}

// One `{name}` or `{name:0Nd}` field of a LeRobot path template, filled with `value`.
// Templates come from info.json: they are never used as printf formats.
std::string FillTemplate(const std::string& tpl, const std::string& name, const std::string& value,
                         int64_t number) {
  std::string out;
  for (size_t i = 0; i < tpl.size();) {
    const size_t open = tpl.find('{', i);
    const size_t close = open == std::string::npos ? open : tpl.find('}', open);
    if (close == std::string::npos) {
      out += tpl.substr(i);
      break;
    }
    out += tpl.substr(i, open - i);
    const std::string field = tpl.substr(open + 1, close - open - 1);
    const size_t colon = field.find(':');
    if (field.substr(0, colon) != name) {
      out += tpl.substr(open, close - open + 1);
    } else if (colon == std::string::npos || number < 0) {
      out += value;
    } else {
      // The zero padding of `:0Nd` (LeRobot writes :03d and :06d).
      const std::string spec = field.substr(colon + 1);
      int width = 0;
      for (char c : spec) {
        if (std::isdigit(static_cast<unsigned char>(c)) && width < 20)
          width = width * 10 + (c - '0');
      }
      std::string digits = std::to_string(number);
      if (static_cast<int>(digits.size()) < width) {
        digits.insert(0, static_cast<size_t>(width) - digits.size(), '0');
      }
      out += digits;
    }
    i = close + 1;
  }
  return out;
}

struct DatasetInfo {
  fs::path root;
  std::string codebase_version;
  std::string robot_type;
  double fps = 0;
  int64_t chunks_size = 1000;
  std::string data_path;
  std::string video_path;
  std::vector<std::string> video_keys;  // "observation.images.robot0_agentview_left", ...
};

StatusOr<DatasetInfo> ReadInfo(const fs::path& root) {
  const fs::path file = root / "meta" / "info.json";
  GP_ASSIGN_OR_RETURN(json doc, ReadJsonObject(file));
  JsonFields f(doc, file.string());
  DatasetInfo info;
  info.root = root;
  info.codebase_version = f.Get<std::string>("codebase_version");
  info.robot_type = f.Optional<std::string>("robot_type").value_or("");
  info.fps = f.Get<double>("fps");
  info.chunks_size = f.Optional<int64_t>("chunks_size").value_or(1000);
  info.data_path = f.Get<std::string>("data_path");
  info.video_path = f.Optional<std::string>("video_path").value_or("");
  GP_RETURN_IF_ERROR(f.status());
  if (!info.codebase_version.starts_with("v2.")) {
    return InvalidInput(file.string() + ": codebase_version: '" + info.codebase_version +
                        "' is not v2.x (RoboCasa365 folders are LeRobot v2.1, one parquet and one "
                        "video per episode, with RoboCasa's extras/)");
  }
  if (!(info.fps > 0 && info.fps <= 10000)) {
    return InvalidInput(file.string() + ": fps: " + std::to_string(info.fps) +
                        " is not in (0, 10000]");
  }
  if (info.chunks_size < 1) {
    return InvalidInput(file.string() + ": chunks_size: " + std::to_string(info.chunks_size) +
                        " is not >= 1");
  }
  const json& features = f.Raw("features");
  if (features.is_object()) {
    for (const auto& [key, feature] : features.items()) {
      const bool video = feature.is_object() && feature.contains("dtype") &&
                         feature["dtype"].is_string() && feature["dtype"] == "video";
      if (key.starts_with(kImagePrefix) && video) {
        info.video_keys.push_back(key);
      }
    }
  }
  return info;
}

// The episode index of "episode_000012"; nullopt for another name.
std::optional<int64_t> EpisodeIndex(const std::string& name) {
  constexpr std::string_view kPrefix = "episode_";
  if (!name.starts_with(kPrefix) || name.size() == kPrefix.size() ||
      name.size() > kPrefix.size() + 12) {
    return std::nullopt;
  }
  int64_t index = 0;
  for (size_t i = kPrefix.size(); i < name.size(); ++i) {
    if (!std::isdigit(static_cast<unsigned char>(name[i]))) return std::nullopt;
    index = index * 10 + (name[i] - '0');
  }
  return index;
}

// The file of episode `index` by an info.json path template; nullopt when the filled template
// would leave the dataset folder (absolute, or climbing out with "..").
std::optional<fs::path> EpisodeFile(const DatasetInfo& info, const std::string& tpl, int64_t index,
                                    const std::string& video_key) {
  const int64_t chunk = index / info.chunks_size;
  std::string rel = FillTemplate(tpl, "episode_chunk", "", chunk);
  rel = FillTemplate(rel, "episode_index", "", index);
  rel = FillTemplate(rel, "video_key", video_key, -1);
  const fs::path relative = fs::path(rel).lexically_normal();
  if (relative.empty() || relative.is_absolute() || *relative.begin() == "..") return std::nullopt;
  return info.root / relative;
}

StatusOr<fs::path> EpisodeFileOrError(const DatasetInfo& info, const std::string& tpl,
                                      const char* key, int64_t index,
                                      const std::string& video_key) {
  std::optional<fs::path> file = EpisodeFile(info, tpl, index, video_key);
  if (!file) {
    return InvalidInput((info.root / "meta" / "info.json").string() + ": " + key + ": '" + tpl +
                        "' names a file outside the dataset folder");
  }
  return *file;
}

// The dataset folder of an episode: <dataset>/extras/episode_N/states.npz.
fs::path DatasetRoot(const EpisodeRef& episode) {
  return episode.source_path.parent_path().parent_path().parent_path();
}

StatusOr<Matrix> ReadActions(const DatasetInfo& info, int64_t index, size_t rows) {
  GP_ASSIGN_OR_RETURN(const fs::path file,
                      EpisodeFileOrError(info, info.data_path, "data_path", index, ""));
  GP_ASSIGN_OR_RETURN(lerobot_export::Table table,
                      lerobot_export::ReadParquet(file, kMaxParquetBytes, {"action"}));
  const lerobot_export::Column& col = table.columns.at(0);
  const std::string where = file.string() + ": action";
  if (col.shape.size() != 1) {
    return InvalidInput(where + ": expected one vector per row, found shape of " +
                        std::to_string(col.shape.size()) + " dimensions");
  }
  Matrix m;
  m.cols = static_cast<size_t>(col.shape[0]);
  if (col.type == lerobot_export::ElementType::kFloat64) {
    m.data = col.float64_values;
  } else if (col.type == lerobot_export::ElementType::kFloat32) {
    m.data.assign(col.float32_values.begin(), col.float32_values.end());
  } else {
    return InvalidInput(where + ": " + lerobot_export::ElementTypeName(col.type) +
                        ", expected float64 or float32");
  }
  m.rows = m.cols == 0 ? 0 : m.data.size() / m.cols;
  if (m.rows != rows) {
    return InvalidInput(where + ": " + std::to_string(m.rows) + " rows, but states.npz has " +
                        std::to_string(rows) + " (one action per state)");
  }
  return m;
}

// extras/dataset_meta.json (optional): the env name, the recorded versions, env_args (for the
// control frequency) as the HDF5 /data attributes would hold them.
Status ReadDatasetMeta(const fs::path& root, SourceFile& src) {
  const fs::path file = root / "extras" / "dataset_meta.json";
  std::error_code ec;
  if (!fs::exists(file, ec)) return Status::Ok();
  GP_ASSIGN_OR_RETURN(json doc, ReadJsonObject(file));
  for (const auto& [key, value] : doc.items()) {
    src.attributes[key] = value.is_string() ? value.get<std::string>() : value.dump();
  }
  const json& env_args = doc.contains("env_args") ? doc["env_args"] : json();
  if (env_args.is_object() && env_args.contains("env_name") && env_args["env_name"].is_string()) {
    src.env_name = env_args["env_name"].get<std::string>();
  }
  if (doc.contains("mujoco_version") && doc["mujoco_version"].is_string()) {
    src.recorded_mujoco = {doc["mujoco_version"].get<std::string>(),
                           "extras/dataset_meta.json mujoco_version"};
  }
  return Status::Ok();
}

// A video of the episode, at most `max_frames` long (a longer one is an error naming the file).
StatusOr<ImageStack> ReadVideo(const fs::path& file, int64_t max_frames) {
  GP_ASSIGN_OR_RETURN(lerobot_export::DecodedVideo video,
                      lerobot_export::DecodeVideoRgb(file, max_frames, kMaxVideoPixels));
  ImageStack stack;
  stack.frames = static_cast<size_t>(video.frames);
  stack.height = static_cast<size_t>(video.height);
  stack.width = static_cast<size_t>(video.width);
  stack.channels = 3;
  stack.data = std::move(video.rgb);
  return stack;
}

// A dataset folder's path below the source path, as the episode id's middle part.
std::string DatasetName(const fs::path& dataset, const fs::path& source_root) {
  fs::path rel = dataset.lexically_relative(source_root);
  if (rel.empty() || rel == ".") rel = dataset.filename();
  if (rel.filename() == "lerobot" && rel.has_parent_path()) rel = rel.parent_path();
  if (rel == "lerobot") {
    // The source path is <task>/<date>/lerobot itself: name it by the folders above.
    rel = dataset.parent_path().parent_path().filename() / dataset.parent_path().filename();
  }
  return rel.generic_string();
}

// The dataset folders at or below `dir`; the first folder that cannot be listed is an error.
std::error_code FindDatasets(const fs::path& dir, int depth, std::vector<fs::path>& out) {
  if (IsRoboCasaDataset(dir)) {
    out.push_back(dir);
    return {};
  }
  if (depth >= kMaxSearchDepth) return {};
  std::error_code ec;
  std::vector<fs::path> children;
  for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator();
       it.increment(ec)) {
    std::error_code type_ec;
    if (it->is_directory(type_ec) && !it->is_symlink(type_ec)) children.push_back(it->path());
  }
  if (ec) return ec;
  std::sort(children.begin(), children.end());
  for (const fs::path& child : children) {
    if (std::error_code child_ec = FindDatasets(child, depth + 1, out)) return child_ec;
  }
  return {};
}

// The extras/episode_N folders of a dataset, in index order.
StatusOr<std::vector<std::pair<int64_t, std::string>>> EpisodeFolders(const fs::path& dataset) {
  std::vector<std::pair<int64_t, std::string>> out;
  std::error_code ec;
  const fs::path extras = dataset / "extras";
  for (auto it = fs::directory_iterator(extras, ec); !ec && it != fs::directory_iterator();
       it.increment(ec)) {
    const std::string name = it->path().filename().string();
    const std::optional<int64_t> index = EpisodeIndex(name);
    std::error_code type_ec;
    if (index && it->is_directory(type_ec)) out.emplace_back(*index, name);
  }
  if (ec) return IoError(extras.string() + ": cannot list: " + ec.message());
  std::sort(out.begin(), out.end());
  return out;
}

// Why a folder holds no dataset folder, when it holds a LeRobot folder without RoboCasa's extras.
std::string NoDatasetReason(const fs::path& dir) {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it.depth() >= kMaxSearchDepth) it.disable_recursion_pending();
    if (it->path().filename() == "info.json" && it->path().parent_path().filename() == "meta") {
      return "; " + it->path().string() +
             " is a LeRobot dataset without RoboCasa's extras/ (model.xml.gz, states.npz and "
             "ep_meta.json per episode), which replay needs";
    }
  }
  return "";
}

class RoboCasaLeRobotSourceAdapter : public SourceAdapter {
 public:
  std::string Kind() const override { return kKind; }

  json ExtraProperties() const override {
    return ReplaySourceProperties(
        {.asset_roots = "Folders holding the meshes and textures the recorded model references: "
                        "robosuite's robosuite/models/assets/ and RoboCasa's "
                        "robocasa/models/assets/. Relative to the workspace. Empty: the folder of "
                        "the episode's states.npz.",
         .entities = "Entity names, all instruction-relevant objects; overrides the rule that "
                     "takes them from ep_meta (obj and the task's other objects, not distr_*; "
                     "the fixtures fixture_refs names).",
         .instruction = "Instruction (overrides ep_meta's lang).",
         .image_convention = "Orientation of the stored video frames: auto = upright, as RoboCasa "
                             "writes them."});
  }

  StatusOr<std::vector<EpisodeRef>> List(const json& source, const fs::path& given,
                                         const std::string& field) const override {
    const std::string name = source["name"].get<std::string>();
    // "data/" and "data/." name the folder "data".
    const fs::path path = given.has_filename() ? given : given.parent_path();
    std::error_code ec;
    if (!fs::is_directory(path, ec)) {
      return NotFound(field + ".path: " + path.string() +
                      " is not a folder (a RoboCasa365 dataset folder, or one above such folders)");
    }
    std::vector<fs::path> datasets;
    if (std::error_code list_ec = FindDatasets(path, 0, datasets)) {
      return IoError(field + ".path: " + path.string() + ": cannot list: " + list_ec.message());
    }
    if (datasets.empty()) {
      return NotFound(field + ".path: " + path.string() +
                      " holds no RoboCasa365 dataset folder (meta/info.json and extras/)" +
                      NoDatasetReason(path));
    }
    std::vector<EpisodeRef> out;
    for (const fs::path& dataset : datasets) {
      const std::string middle = DatasetName(dataset, path);
      GP_ASSIGN_OR_RETURN(const auto folders, EpisodeFolders(dataset));
      for (const auto& [index, folder] : folders) {
        out.push_back({name + "/" + middle + "/" + folder,
                       dataset / "extras" / folder / "states.npz", folder, nullptr});
      }
    }
    return out;
  }

  std::optional<Detection> Detect(const fs::path& folder) const override {
    auto listed = List({{"name", "detect"}}, folder, "detect");
    if (!listed.ok() || listed->empty()) return std::nullopt;
    std::vector<fs::path> datasets;
    if (FindDatasets(folder, 0, datasets)) return std::nullopt;
    return Detection{listed->size(), "",
                     std::to_string(datasets.size()) +
                         " RoboCasa365 (LeRobot v2.1) dataset "
                         "folder(s) holding " +
                         std::to_string(listed->size()) + " episode(s)"};
  }
};

}  // namespace

bool IsRoboCasaDataset(const fs::path& dir) {
  std::error_code ec;
  return fs::is_regular_file(dir / "meta" / "info.json", ec) &&
         fs::is_directory(dir / "extras", ec);
}

std::unique_ptr<SourceAdapter> MakeRoboCasaLeRobotSourceAdapter() {
  return std::make_unique<RoboCasaLeRobotSourceAdapter>();
}

StatusOr<DemoRecord> ReadRoboCasaEpisode(const EpisodeRef& episode,
                                         const StoredImageRequest& stored_images) {
  const fs::path root = DatasetRoot(episode);
  const fs::path extras = episode.source_path.parent_path();
  const std::optional<int64_t> index = EpisodeIndex(episode.item);
  if (!index) {
    return InvalidInput(extras.string() + ": not an extras/episode_NNNNNN folder");
  }
  GP_ASSIGN_OR_RETURN(const DatasetInfo info, ReadInfo(root));
  DemoRecord r;
  r.source.path = root.string();
  r.source.layout = kKind;
  r.source.image_convention = "upright";
  GP_RETURN_IF_ERROR(ReadDatasetMeta(root, r.source));

  const fs::path meta_file = extras / "ep_meta.json";
  GP_ASSIGN_OR_RETURN(r.source.ep_meta, ReadTextBounded(meta_file));
  r.ep_meta_origin = meta_file.string();
  GP_ASSIGN_OR_RETURN(r.ep_meta, ParseRoboCasaEpMeta(r.source.ep_meta, r.ep_meta_origin));
  r.source.instruction = r.ep_meta->instruction;

  const fs::path model_file = extras / "model.xml.gz";
  GP_ASSIGN_OR_RETURN(r.model.xml, ReadGzipFile(model_file.string(), kMaxModelXmlBytes));
  r.model.origin = model_file.string();
  r.states_origin = episode.source_path.string() + ": states";
  GP_ASSIGN_OR_RETURN(r.states,
                      ReadNpzMatrix(episode.source_path.string(), "states", kMaxStateValues));
  GP_ASSIGN_OR_RETURN(r.actions, ReadActions(info, *index, r.states.rows));
  r.actions_origin =
      EpisodeFile(info, info.data_path, *index, "").value_or(fs::path()).string() + ": action";

  r.demo = {episode.item, r.states.rows, r.states.cols, r.actions.cols, false, false, true};
  r.source.demos = {r.demo};
  if (!r.source.attributes.contains("env_args")) {
    r.source.attributes["env_args"] = json{{"env_kwargs", {{"control_freq", info.fps}}}}.dump();
  }
  // Without a video_path there are no stored images: the check says so per camera.
  const std::vector<std::string> videos =
      info.video_path.empty() ? std::vector<std::string>{} : info.video_keys;
  for (const std::string& key : videos) {
    r.source.cameras.push_back(key.substr(std::string(kImagePrefix).size()));
    r.source.camera_obs_keys.push_back(key);
    if (!stored_images.Wants(r.source.cameras.back())) continue;
    GP_ASSIGN_OR_RETURN(const fs::path video,
                        EpisodeFileOrError(info, info.video_path, "video_path", *index, key));
    // One frame per state: a longer video is an error, a shorter one is not compared.
    const auto max_frames = std::max<int64_t>(static_cast<int64_t>(r.states.rows), 1);
    GP_ASSIGN_OR_RETURN(r.stored_images[key], ReadVideo(video, max_frames));
  }
  return r;
}

std::vector<fs::path> RoboCasaEpisodeInputs(const EpisodeRef& episode) {
  const fs::path root = DatasetRoot(episode);
  const fs::path extras = episode.source_path.parent_path();
  std::vector<fs::path> files = {root / "meta" / "info.json", extras / "ep_meta.json",
                                 extras / "model.xml.gz"};
  const std::optional<int64_t> index = EpisodeIndex(episode.item);
  StatusOr<DatasetInfo> info = ReadInfo(root);
  if (!index || !info.ok()) return files;  // replay reports why
  if (auto data = EpisodeFile(*info, info->data_path, *index, "")) files.push_back(*data);
  std::error_code ec;
  const std::vector<std::string> videos =
      info->video_path.empty() ? std::vector<std::string>{} : info->video_keys;
  for (const std::string& key : videos) {
    const std::optional<fs::path> video = EpisodeFile(*info, info->video_path, *index, key);
    if (video && fs::exists(*video, ec)) files.push_back(*video);
  }
  if (fs::exists(root / "extras" / "dataset_meta.json", ec)) {
    files.push_back(root / "extras" / "dataset_meta.json");
  }
  return files;
}

StatusOr<json> DescribeRoboCasaDataset(const fs::path& dir) {
  GP_ASSIGN_OR_RETURN(const DatasetInfo info, ReadInfo(dir));
  json out = {{"layout", kKind},
              {"path", dir.string()},
              {"codebase_version", info.codebase_version},
              {"robot_type", info.robot_type},
              {"fps", info.fps}};
  json cameras = json::array();
  for (const std::string& key : info.video_keys) {
    cameras.push_back(key.substr(std::string(kImagePrefix).size()));
  }
  out["cameras"] = cameras;
  json episodes = json::array();
  size_t total = 0;
  GP_ASSIGN_OR_RETURN(const auto folders, EpisodeFolders(dir));
  for (const auto& [index, folder] : folders) {
    const fs::path states = dir / "extras" / folder / "states.npz";
    json entry = {{"name", folder}};
    StatusOr<Matrix> m = ReadNpzMatrix(states.string(), "states", kMaxStateValues);
    if (m.ok()) {
      entry["frames"] = m->rows;
      entry["state_width"] = m->cols;
      total += m->rows;
    } else {
      entry["error"] = m.status().message();
    }
    episodes.push_back(std::move(entry));
  }
  out["demos"] = episodes;
  out["total_frames"] = total;
  if (!folders.empty()) {
    const fs::path meta_file = dir / "extras" / folders.front().second / "ep_meta.json";
    StatusOr<std::string> text = ReadTextBounded(meta_file);
    StatusOr<RoboCasaEpisodeMeta> meta = text.ok() ? ParseRoboCasaEpMeta(*text, meta_file.string())
                                                   : StatusOr<RoboCasaEpisodeMeta>(text.status());
    if (!meta.ok()) {
      out["ep_meta_error"] = meta.status().message();
    } else {
      out.update(DescribeRoboCasaEpMeta(*meta));
    }
  }
  return out;
}

}  // namespace giftprep::replay

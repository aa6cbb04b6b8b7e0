#include "stages/replay/sim_source.h"

#include <algorithm>
#include <filesystem>
#include <optional>
#include <set>

#include "pipeline/fs.h"
#include "stages/replay/hdf5_source.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string TaskName(const fs::path& file, const fs::path& relative) {
  fs::path rel = relative;
  rel.replace_extension();
  if (rel.filename() == "demo") {
    // robosuite collections are <task>/demo.hdf5: the folder names the task, even when the
    // source path points into it.
    rel = rel.has_parent_path() ? rel.parent_path() : file.parent_path().filename();
  }
  std::string task = rel.generic_string();
  if (task.size() > 5 && task.ends_with("_demo")) task.resize(task.size() - 5);
  return task;
}

class SimHdf5SourceAdapter : public SourceAdapter {
 public:
  std::string Kind() const override { return "sim_hdf5"; }

  json ExtraProperties() const override {
    json properties = ReplaySourceProperties(
        {.asset_roots =
             "Folders holding the meshes and textures the recorded model_file references "
             "(robosuite: a folder laid out as robosuite/models/assets/; LIBERO: the "
             "libero package folder). Relative to the workspace. Empty: the HDF5 file's "
             "folder.",
         .entities = "Entity names for sources without a BDDL (robosuite Lift: [cube]); all are "
                     "instruction-relevant objects. Overrides the BDDL when given. A scene whose "
                     "model has no free body (robosuite Wipe) needs none.",
         .instruction = "Instruction for sources that store none (overrides the file's).",
         .image_convention =
             "Orientation of the stored observation images: auto = the file's attribute, else "
             "opengl (bottom-up) for LIBERO / robosuite, upright for robomimic and RoboCasa."});
    properties["pattern"] = {
        {"type", "string"}, {"default", "*.hdf5"}, {"description", "glob on file names"}};
    properties["recursive"] = {
        {"type", "boolean"}, {"default", true}, {"description", "descend into sub-folders"}};
    return properties;
  }

  StatusOr<std::vector<EpisodeRef>> List(const json& source, const fs::path& path,
                                         const std::string& field) const override {
    const std::string name = source["name"].get<std::string>();
    const std::string pattern = source.value("pattern", "*.hdf5");
    std::vector<ListedFile> files;
    std::error_code ec;
    if (fs::is_regular_file(path, ec)) {
      files.push_back({path, path.filename()});
    } else if (fs::is_directory(path, ec)) {
      ec = ListMatchingFiles(path, pattern, source.value("recursive", true), files);
      if (ec) return IoError(field + ".path: " + path.string() + ": cannot list: " + ec.message());
    } else {
      return NotFound(field + ".path: " + path.string() + " does not exist");
    }
    std::sort(files.begin(), files.end(),
              [](const ListedFile& a, const ListedFile& b) { return a.path < b.path; });
    std::vector<EpisodeRef> out;
    for (const auto& [file, rel] : files) {
      const std::string task = TaskName(file, rel);
      auto opened = OpenSource(file.string());
      if (!opened.ok() || opened->demos.empty()) {
        out.push_back({name + "/" + task, file, "", nullptr});
        continue;
      }
      for (const SourceDemo& demo : opened->demos) {
        out.push_back({name + "/" + task + "/" + demo.name, file, demo.name, nullptr});
      }
    }
    return out;
  }

  // HDF5 files (by extension) whose demos the reader lists; files that do not open as demo files
  // are not counted.
  std::optional<Detection> Detect(const fs::path& folder) const override {
    std::optional<Detection> best;
    for (const char* pattern : {"*.hdf5", "*.h5"}) {
      auto listed = List({{"name", "detect"}, {"pattern", pattern}}, folder, "detect");
      if (!listed.ok()) continue;
      std::set<fs::path> files;
      size_t demos = 0;
      for (const EpisodeRef& e : *listed) {
        if (e.item.empty()) continue;
        ++demos;
        files.insert(e.source_path);
      }
      if (demos > 0 && (!best || demos > best->episodes)) {
        best = Detection{demos, pattern,
                         std::to_string(files.size()) + " HDF5 demo file(s) holding " +
                             std::to_string(demos) + " demo(s)"};
      }
    }
    return best;
  }
};

}  // namespace

json ReplaySourceProperties(const ReplaySourceDocs& docs) {
  const json strings = {{"type", "array"}, {"items", {{"type", "string"}}}};
  auto with = [](json schema, json dflt, const std::string& description) {
    schema["default"] = std::move(dflt);
    schema["description"] = description;
    return schema;
  };
  return {
      {"asset_roots", with(strings, json::array(), docs.asset_roots)},
      {"missing_assets",
       {{"type", "string"},
        {"enum", {"error", "drop_geoms"}},
        {"default", "error"},
        {"description",
         "A referenced asset file that is absent: fail, or drop the geoms using it (warned)."}}},
      {"entities", with(strings, json::array(), docs.entities)},
      {"instruction", {{"type", "string"}, {"default", ""}, {"description", docs.instruction}}},
      {"cameras", with(strings, json::array(),
                       "Cameras to render for this source (overrides replay.cameras).")},
      {"image_convention",
       {{"type", "string"},
        {"enum", {"auto", "opengl", "upright", "rotate180"}},
        {"default", "auto"},
        {"description", docs.image_convention}}}};
}

std::unique_ptr<SourceAdapter> MakeSimHdf5SourceAdapter() {
  return std::make_unique<SimHdf5SourceAdapter>();
}

}  // namespace giftprep::replay

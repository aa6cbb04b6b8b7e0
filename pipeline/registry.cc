#include "pipeline/registry.h"


#include <algorithm>
#include <map>
#include <set>

#include "pipeline/fs.h"
#include "pipeline/yaml_schema.h"

extern const char kGiftprepConfigSchema[];

namespace giftprep {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

class FilesSourceAdapter : public SourceAdapter {
 public:
  std::string Kind() const override { return "files"; }
  json ExtraProperties() const override {
    return {
        {"pattern",
         {{"type", "string"},
          {"default", "*"},
          {"description", "glob on file names; each matching file is one episode"}}},
        {"recursive",
         {{"type", "boolean"}, {"default", false}, {"description", "descend into sub-folders"}}}};
  }
  StatusOr<std::vector<EpisodeRef>> List(const json& source, const fs::path& path,
                                         const std::string& field) const override {
    std::vector<EpisodeRef> out;
    const std::string name = source["name"].get<std::string>();
    const std::string pattern = source.value("pattern", "*");
    std::error_code ec;
    auto add = [&](const fs::path& file, const fs::path& rel) {
      fs::path stem = rel;
      stem.replace_extension();
      out.push_back({name + "/" + stem.generic_string(), file, "", nullptr});
    };
    if (fs::is_regular_file(path, ec)) {
      add(path, path.filename());
      return out;
    }
    if (!fs::is_directory(path, ec)) {
      return NotFound(field + ".path: " + path.string() + " does not exist");
    }
    std::vector<ListedFile> files;
    ec = ListMatchingFiles(path, pattern, source.value("recursive", false), files);
    if (ec) return IoError(field + ".path: " + path.string() + ": cannot list: " + ec.message());
    out.reserve(files.size());
    for (const ListedFile& f : files) add(f.path, f.relative);
    return out;
  }
};

std::string JoinNames(const std::vector<std::string>& names) {
  std::string all;
  for (const auto& n : names) all += (all.empty() ? "'" : ", '") + n + "'";
  return all.empty() ? "none" : all;
}

// Source kinds select the episodes a stage runs for, so only per-episode stages have them, and a
// kind no adapter lists (a typo) would silently leave the stage with no episode at all.
Status CheckSourceKinds(const std::vector<const StageInfo*>& stages,
                        const std::vector<std::string>& adapter_kinds) {
  for (const StageInfo* info : stages) {
    if (info->scope == StageScope::kDataset &&
        (info->provides_episode || !info->source_kinds.empty()))
      return Internal("dataset stage '" + info->name +
                      "' cannot provide the episode artifact or be limited to source kinds");
    for (const auto& kind : info->source_kinds) {
      if (std::find(adapter_kinds.begin(), adapter_kinds.end(), kind) == adapter_kinds.end())
        return Internal("stage '" + info->name + "' is for source kind '" + kind +
                        "', which no source adapter lists (kinds: " + JoinNames(adapter_kinds) +
                        ")");
    }
  }
  return Status::Ok();
}

// The providers among `names` that apply to source kind `kind`.
std::vector<std::string> ProvidersFor(const std::string& kind,
                                      const std::vector<std::string>& names,
                                      const std::map<std::string, const StageInfo*>& by_name) {
  std::vector<std::string> providers;
  for (const auto& n : names) {
    const StageInfo* info = by_name.at(n);
    if (info->provides_episode && info->AppliesToSourceKind(kind)) providers.push_back(n);
  }
  return providers;
}

// A stage reads the episode artifact when it lists a provider of it upstream (RootArtifact looks
// at its direct upstream only). For every source kind it is for, and that some stage provides the
// artifact for, exactly one of its upstream stages must provide it: with none, its episodes of
// that kind would quietly lack the artifact; with two, which one RootArtifact returns would be
// arbitrary. A stage for every kind is checked against the kinds some provider serves; kinds no
// provider serves (the built-in `files` kind, in the shipped registry) are left alone, as an
// episode there has no artifact to miss.
Status CheckEpisodeProviders(const std::vector<const StageInfo*>& stages,
                             const std::vector<std::string>& adapter_kinds) {
  std::map<std::string, const StageInfo*> by_name;
  std::vector<std::string> all_names;
  for (const StageInfo* info : stages) {
    by_name[info->name] = info;
    all_names.push_back(info->name);
  }
  for (const StageInfo* info : stages) {
    const bool reads_artifact =
        std::any_of(info->upstream.begin(), info->upstream.end(),
                    [&](const std::string& up) { return by_name.at(up)->provides_episode; });
    if (!reads_artifact) continue;
    const std::vector<std::string>& kinds =
        info->source_kinds.empty() ? adapter_kinds : info->source_kinds;
    for (const auto& kind : kinds) {
      const std::vector<std::string> anywhere = ProvidersFor(kind, all_names, by_name);
      const std::vector<std::string> upstream = ProvidersFor(kind, info->upstream, by_name);
      if (upstream.size() > 1)
        return Internal("stage '" + info->name + "' lists " + JoinNames(upstream) +
                        " upstream, which all provide the episode artifact for source kind '" +
                        kind + "'; it must list one");
      if (upstream.empty() && (!anywhere.empty() || !info->source_kinds.empty()))
        return Internal("stage '" + info->name +
                        "' reads the episode artifact, but none of its upstream stages provides "
                        "it for source kind '" +
                        kind + "' (providers of that kind: " + JoinNames(anywhere) + ")");
    }
  }
  return Status::Ok();
}

}  // namespace

std::unique_ptr<SourceAdapter> MakeFilesSourceAdapter() {
  return std::make_unique<FilesSourceAdapter>();
}

Registry::Registry() { AddSourceAdapter(MakeFilesSourceAdapter()); }

Status Registry::AddStage(std::unique_ptr<Stage> stage) {
  const std::string& name = stage->Info().name;
  if (name.empty() ||
      name.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_") != std::string::npos) {
    return Internal("stage name '" + name + "' must be lower_snake_case");
  }
  if (FindStage(name)) return Internal("stage '" + name + "' registered twice");
  stages_.push_back(std::move(stage));
  return Status::Ok();
}

void Registry::AddSourceAdapter(std::unique_ptr<SourceAdapter> adapter) {
  adapters_.push_back(std::move(adapter));
}

Stage* Registry::FindStage(const std::string& name) const {
  for (const auto& s : stages_) {
    if (s->Info().name == name) return s.get();
  }
  return nullptr;
}

const SourceAdapter* Registry::FindSourceAdapter(const std::string& kind) const {
  for (const auto& a : adapters_) {
    if (a->Kind() == kind) return a.get();
  }
  return nullptr;
}

std::vector<std::string> Registry::StageNames() const {
  std::vector<std::string> names;
  for (const Stage* s : order_) names.push_back(s->Info().name);
  return names;
}

std::vector<const SourceAdapter*> Registry::SourceAdapters() const {
  std::vector<const SourceAdapter*> out;
  for (const auto& a : adapters_) out.push_back(a.get());
  return out;
}

std::vector<std::string> Registry::SourceKinds() const {
  std::vector<std::string> kinds;
  for (const auto& a : adapters_) kinds.push_back(a->Kind());
  return kinds;
}

Status Registry::Finalize() {
  order_.clear();
  std::map<std::string, int> state;  // 0 unvisited, 1 in progress, 2 done
  std::function<Status(Stage*)> visit = [&](Stage* s) -> Status {
    const StageInfo& info = s->Info();
    int& st = state[info.name];
    if (st == 2) return Status::Ok();
    if (st == 1) return Internal("stage dependency cycle through '" + info.name + "'");
    st = 1;
    for (const auto& up : info.upstream) {
      Stage* u = FindStage(up);
      if (!u) return Internal("stage '" + info.name + "' names unknown upstream '" + up + "'");
      if (info.scope == StageScope::kPerEpisode && u->Info().scope == StageScope::kDataset) {
        return Internal("per-episode stage '" + info.name + "' cannot depend on dataset stage '" +
                        up + "'");
      }
      GP_RETURN_IF_ERROR(visit(u));
    }
    state[info.name] = 2;
    order_.push_back(s);
    return Status::Ok();
  };
  for (const auto& s : stages_) GP_RETURN_IF_ERROR(visit(s.get()));
  std::vector<const StageInfo*> infos;
  for (const Stage* s : order_) infos.push_back(&s->Info());
  GP_RETURN_IF_ERROR(CheckSourceKinds(infos, SourceKinds()));
  GP_RETURN_IF_ERROR(CheckEpisodeProviders(infos, SourceKinds()));
  // Per-episode stages first (in dependency order), then dataset stages: the scheduler runs
  // every episode's chain before the dataset stages.
  std::stable_partition(order_.begin(), order_.end(),
                        [](Stage* s) { return s->Info().scope == StageScope::kPerEpisode; });
  return Status::Ok();
}

StatusOr<std::vector<Stage*>> Registry::Closure(const std::vector<std::string>& targets) const {
  if (targets.empty()) return order_;
  std::set<std::string> wanted;
  std::function<void(const Stage*)> add = [&](const Stage* s) {
    if (!wanted.insert(s->Info().name).second) return;
    for (const auto& up : s->Info().upstream) add(FindStage(up));
  };
  for (const auto& t : targets) {
    const Stage* s = FindStage(t);
    if (!s) {
      std::string msg = "unknown target '" + t + "'";
      const std::string guess = ClosestMatch(t, StageNames());
      if (!guess.empty()) msg += " (did you mean '" + guess + "'?)";
      std::string all;
      for (const auto& n : StageNames()) all += (all.empty() ? "" : ", ") + n;
      msg += "; stages: " + (all.empty() ? std::string("(none registered)") : all);
      return InvalidInput(msg);
    }
    add(s);
  }
  std::vector<Stage*> out;
  for (Stage* s : order_) {
    if (wanted.contains(s->Info().name)) out.push_back(s);
  }
  return out;
}

json Registry::ConfigSchema() const {
  json schema = json::parse(kGiftprepConfigSchema);
  json variants = json::array();
  const json common = schema["properties"]["sources"]["items"];
  for (const auto& a : adapters_) {
    json v = common;
    v["properties"]["kind"] = {{"const", a->Kind()}, {"type", "string"}};
    const json extra = a->ExtraProperties();  // keep alive: items() does not own it
    for (const auto& [k, p] : extra.items()) v["properties"][k] = p;
    variants.push_back(v);
  }
  schema["properties"]["sources"]["items"] = {{"anyOf", variants}};
  for (const Stage* s : order_) {
    if (!s->Info().options_schema.is_null()) {
      schema["properties"][s->Info().name] = s->Info().options_schema;
    }
  }
  return schema;
}

}  // namespace giftprep

#include "pipeline/stage.h"

namespace giftprep {

std::shared_ptr<const EpisodeSource> EpisodeSource::Make(std::string name, nlohmann::json config,
                                                         std::filesystem::path workspace_root) {
  auto source = std::make_shared<EpisodeSource>();
  source->name = std::move(name);
  source->kind = config.is_object() ? config.value("kind", std::string()) : std::string();
  source->config_text = config.dump();
  source->config = std::move(config);
  source->workspace_root = std::move(workspace_root);
  return source;
}

namespace {
const EpisodeSource& NoSource() {
  static const EpisodeSource none;
  return none;
}
}  // namespace

const std::string& EpisodeRef::source_name() const { return (source ? *source : NoSource()).name; }
const std::string& EpisodeRef::source_kind() const { return (source ? *source : NoSource()).kind; }
const nlohmann::json& EpisodeRef::source_config() const {
  return (source ? *source : NoSource()).config;
}
const std::string& EpisodeRef::source_config_text() const {
  return (source ? *source : NoSource()).config_text;
}
const std::filesystem::path& EpisodeRef::workspace_root() const {
  return (source ? *source : NoSource()).workspace_root;
}

const nlohmann::json& LookupDotted(const nlohmann::json& root, const std::string& dotted_key) {
  static const nlohmann::json kNull;
  const nlohmann::json* cur = &root;
  size_t start = 0;
  while (start <= dotted_key.size()) {
    const size_t dot = dotted_key.find('.', start);
    const std::string part = dotted_key.substr(start, dot == std::string::npos ? dot : dot - start);
    if (!cur->is_object() || !cur->contains(part)) return kNull;
    cur = &(*cur)[part];
    if (dot == std::string::npos) break;
    start = dot + 1;
  }
  return *cur;
}

const UpstreamOutputs& RootArtifact(const std::map<std::string, UpstreamOutputs>& upstream) {
  static const UpstreamOutputs kNone;
  for (const auto& [stage, outputs] : upstream) {
    if (outputs.episode_artifact && !outputs.Find("episode.json").empty()) return outputs;
  }
  return kNone;
}

std::filesystem::path UpstreamOutputs::Find(const std::string& name) const {
  for (const auto& f : files) {
    const std::string s = f.string();
    if (s.size() >= name.size() && s.compare(s.size() - name.size(), name.size(), name) == 0 &&
        (s.size() == name.size() || s[s.size() - name.size() - 1] == '/')) {
      return f;
    }
  }
  return {};
}

const nlohmann::json& EpisodeContext::Option(const std::string& dotted_key) const {
  return LookupDotted(config, dotted_key);
}
const nlohmann::json& DatasetContext::Option(const std::string& dotted_key) const {
  return LookupDotted(config, dotted_key);
}

Status Stage::RunEpisode(EpisodeContext&) {
  return Internal("stage " + Info().name + " does not run per episode");
}
Status Stage::RunDataset(DatasetContext&) {
  return Internal("stage " + Info().name + " does not run per dataset");
}

}  // namespace giftprep

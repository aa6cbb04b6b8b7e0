#include "pipeline/stage.h"

namespace giftprep {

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

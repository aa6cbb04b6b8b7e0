#include "pipeline/selection.h"

#include <fnmatch.h>
#include <xxhash.h>

#include <charconv>
#include <regex>
#include <set>

#include "pipeline/yaml_schema.h"

namespace giftprep {

namespace {

std::vector<std::string> SplitCommas(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= s.size()) {
    const size_t comma = s.find(',', start);
    std::string part = s.substr(start, comma == std::string::npos ? comma : comma - start);
    if (!part.empty()) out.push_back(part);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

// Expands one {A..B} range into alternatives (ranges with leading zeros keep their width).
StatusOr<std::vector<std::string>> ExpandRange(const std::string& pattern) {
  static const std::regex kRange(R"(\{(\d+)\.\.(\d+)\})");
  std::smatch m;
  if (!std::regex_search(pattern, m, kRange)) return std::vector<std::string>{pattern};
  const std::string a = m[1].str();
  const std::string b = m[2].str();
  uint64_t lo = 0;
  uint64_t hi = 0;
  std::from_chars(a.data(), a.data() + a.size(), lo);
  std::from_chars(b.data(), b.data() + b.size(), hi);
  if (lo > hi) return InvalidInput("-e " + pattern + ": range {" + a + ".." + b + "} is empty");
  if (hi - lo > 10000000) return InvalidInput("-e " + pattern + ": range is too large");
  const size_t width = (a.size() > 1 && a[0] == '0') ? a.size() : 0;
  std::vector<std::string> out;
  for (uint64_t i = lo; i <= hi; ++i) {
    std::string n = std::to_string(i);
    if (n.size() < width) n = std::string(width - n.size(), '0') + n;
    GP_ASSIGN_OR_RETURN(std::vector<std::string> rest,
                        ExpandRange(m.prefix().str() + n + m.suffix().str()));
    out.insert(out.end(), rest.begin(), rest.end());
  }
  return out;
}

}  // namespace

StatusOr<std::vector<EpisodeRef>> SelectEpisodes(const std::vector<EpisodeRef>& catalog,
                                                 const std::vector<std::string>& patterns) {
  if (patterns.empty()) return catalog;
  std::set<std::string> chosen;
  std::vector<std::string> ids;
  for (const auto& e : catalog) ids.push_back(e.id);
  for (const auto& arg : patterns) {
    for (const auto& raw : SplitCommas(arg)) {
      GP_ASSIGN_OR_RETURN(std::vector<std::string> alternatives, ExpandRange(raw));
      size_t matched = 0;
      for (const auto& p : alternatives) {
        const bool glob = p.find_first_of("*?[") != std::string::npos;
        for (const auto& id : ids) {
          if (glob ? ::fnmatch(p.c_str(), id.c_str(), FNM_PATHNAME) == 0 : p == id) {
            chosen.insert(id);
            ++matched;
          }
        }
      }
      if (matched == 0) {
        std::string msg = "-e " + raw + ": matches no episode";
        const std::string guess = ClosestMatch(raw, ids);
        if (!guess.empty()) msg += " (did you mean '" + guess + "'?)";
        return InvalidInput(msg);
      }
    }
  }
  std::vector<EpisodeRef> out;
  for (const auto& e : catalog) {
    if (chosen.contains(e.id)) out.push_back(e);
  }
  return out;
}

StatusOr<Shard> ParseShard(const std::string& text) {
  static const std::regex kShard(R"((\d+)/(\d+))");
  std::smatch m;
  if (!std::regex_match(text, m, kShard)) {
    return InvalidInput("--shard " + text + ": expected I/N, e.g. 0/4");
  }
  Shard s;
  s.index = static_cast<uint32_t>(std::stoul(m[1].str()));
  s.count = static_cast<uint32_t>(std::stoul(m[2].str()));
  if (s.count == 0 || s.index >= s.count) {
    return InvalidInput("--shard " + text + ": I must be in [0, N-1] and N at least 1");
  }
  return s;
}

bool InShard(const std::string& episode_id, const Shard& shard) {
  if (shard.count <= 1) return true;
  return XXH3_64bits(episode_id.data(), episode_id.size()) % shard.count == shard.index;
}

}  // namespace giftprep

#include "stages/replay/model_loader.h"

#include <mujoco/mujoco.h>
#include <tinyxml2.h>

#include <cctype>
#include <charconv>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>

#include "pipeline/fs.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;
using tinyxml2::XMLDocument;
using tinyxml2::XMLElement;

constexpr const char* kFileAttrs[] = {"file",     "fileright", "fileleft", "fileup",
                                      "filedown", "filefront", "fileback"};

std::string Quote(const std::string& s) { return "\"" + s + "\""; }

std::string ElementLabel(const XMLElement* el) {
  std::string out = "<" + std::string(el->Name());
  if (const char* name = el->Attribute("name")) out += " name=" + Quote(name);
  return out + ">";
}

void CollectElements(XMLElement* el, std::vector<XMLElement*>* out) {
  out->push_back(el);
  for (XMLElement* c = el->FirstChildElement(); c != nullptr; c = c->NextSiblingElement()) {
    CollectElements(c, out);
  }
}

bool InsideDefault(const XMLElement* el) {
  for (const tinyxml2::XMLNode* p = el->Parent(); p != nullptr; p = p->Parent()) {
    const XMLElement* pe = p->ToElement();
    if (pe != nullptr && std::strcmp(pe->Name(), "default") == 0) return true;
  }
  return false;
}

struct Root {
  fs::path lexical;    // absolute, lexically normal
  fs::path canonical;  // symlinks resolved
};

// The path relative to a root (rule 2 in the header); nullopt when no rule applies. `package`
// receives the folder holding `models/assets` under rule a ("robosuite", "robocasa"), if any.
std::optional<fs::path> RelativePart(const fs::path& normal, fs::path* package) {
  std::vector<fs::path> comps(normal.begin(), normal.end());
  auto tail = [&](size_t from) {
    fs::path rel;
    for (size_t i = from; i < comps.size(); ++i) rel /= comps[i];
    return rel;
  };
  for (size_t i = comps.size(); i-- > 1;) {
    if (comps[i - 1] == "models" && comps[i] == "assets") {
      if (i >= 2) *package = comps[i - 2];
      return tail(i + 1);
    }
  }
  for (size_t i = comps.size(); i-- > 0;) {
    if (comps[i] == "robosuite" || comps[i] == "libero" || comps[i] == "chiliocosm" ||
        comps[i] == "robocasa") {
      return tail(i + 1);
    }
  }
  if (normal.is_relative()) return normal;
  return std::nullopt;
}

// The order roots are tried in: those laid out as `<package>/models/assets` first, then the
// others as configured. robosuite and RoboCasa both keep textures under models/assets/textures,
// so with both roots configured a recorded `.../robocasa/models/assets/...` path must find
// RoboCasa's file even where robosuite has one of the same name.
std::vector<size_t> RootOrder(const std::vector<Root>& roots, const fs::path& package) {
  std::vector<size_t> order;
  std::vector<size_t> others;
  for (size_t i = 0; i < roots.size(); ++i) {
    fs::path r = roots[i].lexical;
    if (!r.has_filename()) r = r.parent_path();  // a root given with a trailing slash
    const bool preferred = !package.empty() && r.filename() == "assets" &&
                           r.parent_path().filename() == "models" &&
                           r.parent_path().parent_path().filename() == package;
    (preferred ? order : others).push_back(i);
  }
  order.insert(order.end(), others.begin(), others.end());
  return order;
}

struct Resolution {
  bool found = false;
  fs::path path;
  fs::path relative;  // the part looked for under a root (the first root's)
  std::vector<std::string> tried;
  std::string refused;  // non-empty: path escapes the roots
};

Resolution Resolve(const std::string& recorded, const std::string& dir,
                   const std::vector<Root>& roots) {
  Resolution r;
  fs::path p(recorded);
  if (p.is_relative() && !dir.empty()) p = fs::path(dir) / p;
  fs::path normal = p.lexically_normal();
  // Per root, the path relative to it; nullopt: an absolute path not inside this root.
  std::vector<std::optional<fs::path>> rels;
  fs::path package;
  if (std::optional<fs::path> rel = RelativePart(normal, &package)) {
    rels.assign(roots.size(), rel);
  } else {
    // Absolute, no marker: acceptable only inside a root.
    bool any = false;
    for (const Root& root : roots) {
      const bool inside = PathIsWithin(normal, root.lexical);
      any = any || inside;
      rels.push_back(inside ? std::optional<fs::path>(normal.lexically_relative(root.lexical))
                            : std::nullopt);
    }
    if (!any) {
      r.refused = "path " + Quote(normal.string()) + " lies outside the configured asset roots";
      return r;
    }
  }
  for (const size_t i : RootOrder(roots, package)) {
    if (!rels[i]) continue;
    const fs::path rel = rels[i]->lexically_normal();
    if (rel.empty() || *rel.begin() == ".." || rel.is_absolute()) {
      r.refused = "path " + Quote(recorded) + " (relative part " + Quote(rel.string()) +
                  ") escapes the configured asset roots";
      return r;
    }
    if (r.relative.empty()) r.relative = rel;
    const fs::path cand = (roots[i].lexical / rel).lexically_normal();
    if (!PathIsWithin(cand, roots[i].lexical) ||
        !PathIsWithin(ResolvedPath(cand), roots[i].canonical)) {
      r.refused = "path " + Quote(recorded) + " resolves to " + Quote(ResolvedPath(cand).string()) +
                  ", outside the asset root " + Quote(roots[i].lexical.string());
      return r;
    }
    r.tried.push_back(cand.string());
    std::error_code ec;
    if (!r.found && fs::is_regular_file(cand, ec)) {
      r.found = true;
      r.path = cand;
    }
  }
  return r;
}

// robosuite 1.0 wrote some attribute values with Python's list repr: pos="[0, 0, 0.005]".
// Returns the MJCF form ("0 0 0.005") of such a value: brackets around comma-separated numbers.
std::optional<std::string> MjcfFromPythonList(std::string_view value) {
  size_t b = 0;
  size_t e = value.size();
  while (b < e && std::isspace(static_cast<unsigned char>(value[b]))) ++b;
  while (e > b && std::isspace(static_cast<unsigned char>(value[e - 1]))) --e;
  if (e - b < 2 || value[b] != '[' || value[e - 1] != ']') return std::nullopt;
  std::string out;
  std::string_view inner = value.substr(b + 1, e - b - 2);
  size_t at = 0;
  while (at <= inner.size()) {
    size_t comma = inner.find(',', at);
    if (comma == std::string_view::npos) comma = inner.size();
    std::string item(inner.substr(at, comma - at));
    item.erase(0, item.find_first_not_of(" \t\n\r"));
    item.erase(item.find_last_not_of(" \t\n\r") + 1);
    char* end = nullptr;
    if (item.empty()) return std::nullopt;
    (void)std::strtod(item.c_str(), &end);
    if (end != item.c_str() + item.size()) return std::nullopt;
    out += (out.empty() ? "" : " ") + item;
    at = comma + 1;
  }
  return out;
}

// Rewrites every list-valued attribute; one warning per attribute name with a count and an
// example, since a robosuite 1.0 model has hundreds of them.
void ConvertPythonLists(const std::vector<XMLElement*>& all, std::vector<std::string>* warnings) {
  struct Seen {
    int count = 0;
    std::string example;
  };
  std::map<std::string, Seen> seen;
  for (XMLElement* el : all) {
    for (const tinyxml2::XMLAttribute* a = el->FirstAttribute(); a != nullptr; a = a->Next()) {
      std::optional<std::string> mjcf = MjcfFromPythonList(a->Value());
      if (!mjcf) continue;
      Seen& s = seen[std::string(el->Name()) + " " + a->Name()];
      if (s.count++ == 0) {
        s.example = ElementLabel(el) + " line " + std::to_string(el->GetLineNum()) + ": " +
                    a->Name() + "=" + Quote(a->Value()) + " -> " + Quote(*mjcf);
      }
      // SetAttribute keeps the attribute's place; the iteration goes on over the same node.
      const_cast<tinyxml2::XMLAttribute*>(a)->SetAttribute(mjcf->c_str());
    }
  }
  for (const auto& [what, s] : seen) {
    warnings->push_back("converted " + std::to_string(s.count) + " list-valued " + what +
                        " attribute(s) written as Python lists (robosuite 1.0) to MJCF numbers, "
                        "e.g. " +
                        s.example);
  }
}

// The recorded XML's line of every element of `doc`, in document order (0: an element giftprep
// added). Cheap: the nodes keep their parse lines.
std::vector<int> ElementLines(XMLDocument& doc) {
  std::vector<XMLElement*> elements;
  CollectElements(doc.RootElement(), &elements);
  std::vector<int> lines;
  lines.reserve(elements.size());
  for (const XMLElement* el : elements) lines.push_back(el->GetLineNum());
  return lines;
}

// Line of `printed` -> line of the recorded XML, pairing the elements of the printout (parsed
// again, only when an error needs it) with `element_lines` in document order.
std::vector<int> LineMap(const std::string& printed, const std::vector<int>& element_lines) {
  XMLDocument reparsed;
  std::vector<int> map;
  if (reparsed.Parse(printed.data(), printed.size()) != tinyxml2::XML_SUCCESS) return map;
  std::vector<XMLElement*> patched;
  CollectElements(reparsed.RootElement(), &patched);
  if (patched.size() != element_lines.size()) return map;
  for (size_t i = 0; i < patched.size(); ++i) {
    const int line = patched[i]->GetLineNum();
    if (line >= static_cast<int>(map.size())) map.resize(static_cast<size_t>(line) + 1, 0);
    map[static_cast<size_t>(line)] = element_lines[i];
  }
  return map;
}

// MuJoCo's message names lines of the XML it compiled; they are rewritten to the lines of the
// XML the source recorded.
std::string WithOriginalLines(const std::string& message, const std::vector<int>& line_map) {
  std::string out;
  size_t at = 0;
  for (size_t hit; (hit = message.find("line ", at)) != std::string::npos;) {
    size_t digits = hit + 5;
    size_t end = digits;
    while (end < message.size() && std::isdigit(static_cast<unsigned char>(message[end]))) ++end;
    out.append(message, at, digits - at);
    const bool word = hit == 0 || !std::isalpha(static_cast<unsigned char>(message[hit - 1]));
    if (end == digits || !word) {  // not "line N" ("spline 3", "line of")
      at = digits;
      continue;
    }
    const int64_t patched = std::strtoll(message.substr(digits, end - digits).c_str(), nullptr, 10);
    const int original = patched >= 0 && patched < static_cast<int64_t>(line_map.size())
                             ? line_map[static_cast<size_t>(patched)]
                             : -1;
    out += original > 0 ? std::to_string(original)
                        : message.substr(digits, end - digits) + " (of the rebased copy)";
    at = end;
  }
  out.append(message, at, std::string::npos);
  return out;
}

}  // namespace

Status ModelLoadOptions::Validate() const {
  if (asset_roots.empty()) {
    return InvalidInput("model.asset_roots: empty; at least one asset root folder is required");
  }
  for (size_t i = 0; i < asset_roots.size(); ++i) {
    if (asset_roots[i].empty()) {
      return InvalidInput("model.asset_roots[" + std::to_string(i) + "]: empty path");
    }
  }
  if (missing_assets != "error" && missing_assets != "drop_geoms") {
    return InvalidInput("model.missing_assets: " + Quote(missing_assets) +
                        " is not one of error | drop_geoms");
  }
  return Status::Ok();
}

namespace {

// The configured asset roots, absolute; `text` lists them for messages.
struct AssetRoots {
  std::vector<Root> roots;
  std::string text;
};

StatusOr<AssetRoots> ResolveRoots(const ModelLoadOptions& options,
                                  const std::string& source_label) {
  AssetRoots out;
  for (const std::string& r : options.asset_roots) {
    std::error_code ec;
    fs::path abs = fs::absolute(fs::path(r), ec).lexically_normal();
    if (ec) return InvalidInput(source_label + ": model.asset_roots: bad path " + Quote(r));
    if (!fs::is_directory(abs, ec)) {
      return NotFound(source_label + ": model.asset_roots: " + Quote(r) + " is not a folder");
    }
    out.roots.push_back({abs, ResolvedPath(abs)});
    out.text += (out.text.empty() ? "" : ", ") + abs.string();
  }
  return out;
}

// The <compiler> elements and the asset folders they set (the last one given wins, as in
// MuJoCo; assetdir stands in for an unset meshdir / texturedir).
struct CompilerDirs {
  std::vector<XMLElement*> compilers;
  std::string meshdir;
  std::string texturedir;
};

CompilerDirs ReadCompilerDirs(XMLElement* top) {
  CompilerDirs d;
  std::string assetdir;
  for (XMLElement* c = top->FirstChildElement("compiler"); c != nullptr;
       c = c->NextSiblingElement("compiler")) {
    d.compilers.push_back(c);
    if (const char* v = c->Attribute("meshdir")) d.meshdir = v;
    if (const char* v = c->Attribute("texturedir")) d.texturedir = v;
    if (const char* v = c->Attribute("assetdir")) assetdir = v;
  }
  if (d.meshdir.empty()) d.meshdir = assetdir;
  if (d.texturedir.empty()) d.texturedir = assetdir;
  return d;
}

// What rebasing the asset files found: paths refused, files missing, and the elements to drop.
struct AssetScan {
  std::vector<std::string> refused;
  std::vector<std::string> missing_lines;
  std::vector<fs::path> missing_relative;  // what was looked for under the roots
  std::vector<std::string> fatal_missing;  // kinds drop_geoms cannot fix
  std::set<std::string> missing_meshes;
  std::set<std::string> missing_textures;
  std::vector<XMLElement*> to_delete;
};

// Rebases the file attributes of one asset element; true when one of its files is missing.
bool RebaseElement(XMLElement* el, const std::string& dir, const std::vector<Root>& roots,
                   AssetScan& scan) {
  const bool is_texture = std::strcmp(el->Name(), "texture") == 0;
  bool missing = false;
  for (const char* attr : kFileAttrs) {
    const char* value = el->Attribute(attr);
    if (value == nullptr || (!is_texture && std::strcmp(attr, "file") != 0)) continue;
    Resolution r = Resolve(value, dir, roots);
    if (!r.refused.empty()) {
      scan.refused.push_back(ElementLabel(el) + " " + attr + ": " + r.refused);
      continue;
    }
    if (r.found) {
      el->SetAttribute(attr, r.path.string().c_str());
      continue;
    }
    std::string line = ElementLabel(el) + " " + attr + "=" + Quote(value) + " not found; tried:";
    for (const std::string& t : r.tried) line += " " + t;
    scan.missing_lines.push_back(line);
    if (!r.relative.empty()) scan.missing_relative.push_back(r.relative);
    missing = true;
  }
  return missing;
}

// Rebases every asset file under the roots, and records what is missing.
AssetScan RebaseAssets(const std::vector<XMLElement*>& all, const CompilerDirs& dirs,
                       const std::vector<Root>& roots) {
  AssetScan scan;
  for (XMLElement* el : all) {
    const std::string name = el->Name();
    const bool is_mesh = name == "mesh";
    const bool is_texture = name == "texture";
    if (!is_mesh && !is_texture && name != "hfield" && name != "skin" && name != "include") {
      continue;
    }
    const std::string& dir = (is_mesh || name == "skin")        ? dirs.meshdir
                             : (is_texture || name == "hfield") ? dirs.texturedir
                                                                : std::string();
    if (!RebaseElement(el, dir, roots, scan)) continue;
    std::string ref;
    if (const char* n = el->Attribute("name")) {
      ref = n;
    } else if (const char* f = el->Attribute("file")) {
      ref = fs::path(f).stem().string();  // MuJoCo's default asset name
    }
    if (is_mesh && !InsideDefault(el)) {
      scan.missing_meshes.insert(ref);
    } else if (is_texture && !InsideDefault(el)) {
      scan.missing_textures.insert(ref);
    } else {
      scan.fatal_missing.push_back(ElementLabel(el));
    }
    scan.to_delete.push_back(el);
  }
  return scan;
}

// Bounds on the search for a better asset root: folders this deep below a root, entries seen.
constexpr int kSuggestDepth = 6;
constexpr size_t kSuggestEntries = 50000;

// A folder below the roots under which the most of the `missing` relative paths exist (at least
// one): where an asset root should point. Empty when there is none within the search bounds.
std::string SuggestRoot(const std::vector<Root>& roots, const std::vector<fs::path>& missing) {
  // A sample of the missing files keeps the search to a few stats per folder.
  const std::vector<fs::path> sample(
      missing.begin(),
      missing.begin() + std::min<std::ptrdiff_t>(static_cast<std::ptrdiff_t>(missing.size()), 8));
  std::string best;
  size_t best_found = 0;
  size_t seen = 0;
  for (const Root& root : roots) {
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(root.lexical, ec);
         !ec && it != fs::end(it) && seen < kSuggestEntries; it.increment(ec), ++seen) {
      if (it.depth() >= kSuggestDepth) it.disable_recursion_pending();
      if (!it->is_directory(ec)) continue;
      size_t found = 0;
      for (const fs::path& rel : sample) found += fs::is_regular_file(it->path() / rel, ec);
      if (found > best_found) best_found = found, best = it->path().string();
      if (best_found == sample.size()) return best;
    }
  }
  return best;
}

// How to fix missing files: the keys to set, and a root that holds them when one is found.
std::string MissingAssetsFix(const AssetScan& scan, const std::vector<Root>& roots,
                             const std::string& field, bool drop) {
  const std::string suggested = SuggestRoot(roots, scan.missing_relative);
  std::string fix = "fix: ";
  if (!suggested.empty()) {
    fix += "they are under " + Quote(suggested) + ": set " + field + ".asset_roots to it";
  } else {
    fix += "set " + field +
           ".asset_roots to the folder that holds them (robosuite: a copy of "
           "robosuite/models/assets; LIBERO: the libero package folder)";
  }
  if (!drop) fix += ", or " + field + ".missing_assets: drop_geoms to replay without them (warned)";
  return fix;
}

// At most this many missing files are listed; a count stands for the rest.
constexpr size_t kListedMissing = 5;

// Refused paths always fail; missing files fail unless drop_geoms can drop them.
Status CheckAssets(const AssetScan& scan, const ModelLoadOptions& options,
                   const std::string& source_label, const AssetRoots& roots) {
  const bool drop = options.missing_assets == "drop_geoms";
  if (!scan.refused.empty()) {
    std::string msg = source_label + ": " + std::to_string(scan.refused.size()) +
                      " asset path(s) refused (asset roots: " + roots.text + "):";
    for (const std::string& l : scan.refused) msg += "\n  " + l;
    return InvalidInput(msg);
  }
  if (scan.missing_lines.empty() || (drop && scan.fatal_missing.empty())) return Status::Ok();
  std::string msg = source_label + ": " + std::to_string(scan.missing_lines.size()) +
                    " asset file(s) missing under the asset roots (" + roots.text + ")";
  if (drop) msg += "; missing_assets: drop_geoms cannot drop hfield / skin / include files";
  msg += ":";
  for (size_t i = 0; i < scan.missing_lines.size() && i < kListedMissing; ++i) {
    msg += "\n  " + scan.missing_lines[i];
  }
  if (scan.missing_lines.size() > kListedMissing) {
    msg += "\n  ... and " + std::to_string(scan.missing_lines.size() - kListedMissing) + " more";
  }
  // The files exist somewhere or are not needed: giftprep.yaml says which (asset_roots,
  // missing_assets), so this is a configuration mistake.
  return InvalidConfig(msg + "\n" +
                       MissingAssetsFix(scan, roots.roots, options.source_field, drop));
}

// The geoms and contact pairs that use a missing mesh (to delete), with the patches of defaults
// and materials made on the way.
std::vector<XMLElement*> GeomsUsingMissing(const std::vector<XMLElement*>& all,
                                           const AssetScan& scan, PatchedModelXml& out) {
  std::set<std::string> dropped_geom_set;
  std::vector<XMLElement*> geoms_to_delete;
  for (XMLElement* el : all) {
    const std::string name = el->Name();
    if (name == "geom") {
      const char* mesh = el->Attribute("mesh");
      if (mesh == nullptr || !scan.missing_meshes.contains(mesh)) continue;
      if (InsideDefault(el)) {
        out.warnings.push_back("default geom: removed mesh=" + Quote(mesh) + " (missing)");
        el->DeleteAttribute("mesh");
        continue;
      }
      std::string gname = el->Attribute("name") ? el->Attribute("name") : "";
      if (gname.empty()) {
        const XMLElement* body = el->Parent() ? el->Parent()->ToElement() : nullptr;
        gname = "(unnamed geom in " + (body ? ElementLabel(body) : std::string("?")) + ")";
      } else {
        dropped_geom_set.insert(gname);
      }
      out.dropped_geoms.push_back(gname);
      geoms_to_delete.push_back(el);
    } else if (name == "material") {
      const char* tex = el->Attribute("texture");
      if (tex != nullptr && scan.missing_textures.contains(tex)) {
        out.warnings.push_back(ElementLabel(el) + ": texture " + Quote(tex) +
                               " is missing; the material is kept untextured");
        el->DeleteAttribute("texture");
      }
    }
  }
  for (XMLElement* el : all) {
    if (std::strcmp(el->Name(), "pair") != 0) continue;
    const char* g1 = el->Attribute("geom1");
    const char* g2 = el->Attribute("geom2");
    if ((g1 && dropped_geom_set.contains(g1)) || (g2 && dropped_geom_set.contains(g2))) {
      out.warnings.push_back("dropped contact pair " + Quote(g1 ? g1 : "") + " / " +
                             Quote(g2 ? g2 : "") + " (names a dropped geom)");
      geoms_to_delete.push_back(el);
    }
  }
  return geoms_to_delete;
}

// missing_assets: drop_geoms: deletes the missing assets and what uses them, and says so in one
// warning first.
void DropMissingAssets(const std::vector<XMLElement*>& all, const AssetScan& scan,
                       PatchedModelXml& out) {
  const std::vector<XMLElement*> geoms_to_delete = GeomsUsingMissing(all, scan, out);
  for (XMLElement* el : scan.to_delete) {
    out.dropped_assets.push_back(std::string(el->Name()) + " " +
                                 (el->Attribute("name") ? el->Attribute("name") : "(unnamed)"));
  }
  std::string warning = "missing_assets: drop_geoms: dropped " +
                        std::to_string(scan.to_delete.size()) + " missing asset(s) [";
  for (size_t i = 0; i < out.dropped_assets.size(); ++i) {
    warning += (i ? ", " : "") + out.dropped_assets[i];
  }
  warning += "] and " + std::to_string(out.dropped_geoms.size()) + " geom(s) using them [";
  for (size_t i = 0; i < out.dropped_geoms.size(); ++i) {
    warning += (i ? ", " : "") + out.dropped_geoms[i];
  }
  out.warnings.insert(out.warnings.begin(), warning + "]");
  for (XMLElement* el : geoms_to_delete) el->Parent()->DeleteChild(el);
  for (XMLElement* el : scan.to_delete) el->Parent()->DeleteChild(el);
}

// <size> njmax / nconmax above `size_limit` are clamped; the declared values are kept.
void ClampSizes(const std::vector<XMLElement*>& all, int size_limit, PatchedModelXml& out) {
  if (size_limit <= 0) return;
  for (XMLElement* el : all) {
    if (std::strcmp(el->Name(), "size") != 0) continue;
    for (auto [attr, declared] :
         {std::pair{"njmax", &out.declared_njmax}, std::pair{"nconmax", &out.declared_nconmax}}) {
      const int value = el->IntAttribute(attr, -1);
      if (value < 0) continue;
      *declared = value;
      if (value > size_limit) el->SetAttribute(attr, size_limit);
    }
  }
}

// Text of a number list as MJCF writes it, each value in its shortest exact form.
template <size_t N>
std::string NumberList(const std::array<double, N>& values) {
  std::string out;
  char buf[32];
  for (size_t i = 0; i < N; ++i) {
    const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, values[i]);
    if (i > 0) out += ' ';
    out.append(buf, ec == std::errc() ? end : buf);
  }
  return out;
}

// The element `tag` named `name` in the subtree of `root` (root included); nullptr when none.
XMLElement* FindNamed(XMLElement* root, const char* tag, const std::string& name) {
  std::vector<XMLElement*> all;
  CollectElements(root, &all);
  for (XMLElement* el : all) {
    const char* n = el->Attribute("name");
    if (n != nullptr && name == n && std::strcmp(el->Name(), tag) == 0 && !InsideDefault(el)) {
      return el;
    }
  }
  return nullptr;
}

// Places each camera as the header says: under its parent body (or the worldbody), found by name
// or created, with pos, quat and its attributes set.
Status PlaceCameras(XMLElement* top, const std::vector<CameraPlacement>& cameras,
                    const std::string& source_label, std::vector<std::string>* warnings) {
  for (const CameraPlacement& cam : cameras) {
    XMLElement* parent = cam.parent_body.empty() ? top->FirstChildElement("worldbody")
                                                 : FindNamed(top, "body", cam.parent_body);
    if (parent == nullptr && cam.parent_body.empty()) {
      return InvalidInput(source_label + ": model XML has no <worldbody> to place camera " +
                          Quote(cam.name) + " in");
    }
    if (parent == nullptr) {
      warnings->push_back("camera " + Quote(cam.name) + ": parent body " + Quote(cam.parent_body) +
                          " is not in the model; camera not placed");
      continue;
    }
    XMLElement* el = FindNamed(parent, "camera", cam.name);
    if (el == nullptr && FindNamed(top, "camera", cam.name) != nullptr) {
      // RoboCasa keeps a camera that sits under another body (a second one would not compile).
      warnings->push_back("camera " + Quote(cam.name) + " is in the model, but not under " +
                          (cam.parent_body.empty() ? std::string("the worldbody")
                                                   : "body " + Quote(cam.parent_body)) +
                          ", where its camera config places it; kept where it is");
      continue;
    }
    if (el == nullptr) {
      el = parent->InsertNewChildElement("camera");
      el->SetAttribute("mode", "fixed");
      el->SetAttribute("name", cam.name.c_str());
    }
    el->SetAttribute("pos", NumberList(cam.pos).c_str());
    el->SetAttribute("quat", NumberList(cam.quat_wxyz).c_str());
    // A sensor size replaces the recorded field of view (MuJoCo refuses both), then the config's
    // attributes are set, as RoboCasa does.
    for (const auto& [key, value] : cam.attributes) {
      if (key == "sensorsize") el->DeleteAttribute("fovy");
    }
    for (const auto& [key, value] : cam.attributes) el->SetAttribute(key.c_str(), value.c_str());
  }
  return Status::Ok();
}

}  // namespace

StatusOr<PatchedModelXml> PatchModelXml(std::string_view xml, const ModelLoadOptions& options,
                                        const std::string& source_label) {
  GP_RETURN_IF_ERROR(options.Validate().WithContext(source_label));
  GP_ASSIGN_OR_RETURN(const AssetRoots roots, ResolveRoots(options, source_label));
  XMLDocument doc;
  if (doc.Parse(xml.data(), xml.size()) != tinyxml2::XML_SUCCESS) {
    return InvalidInput(source_label + ": model XML does not parse: " +
                        (doc.ErrorStr() ? doc.ErrorStr() : "unknown error"));
  }
  XMLElement* top = doc.RootElement();
  if (top == nullptr || std::strcmp(top->Name(), "mujoco") != 0) {
    return InvalidInput(source_label + ": model XML: the root element is not <mujoco>");
  }
  const CompilerDirs dirs = ReadCompilerDirs(top);
  std::vector<XMLElement*> all;
  CollectElements(top, &all);
  const AssetScan scan = RebaseAssets(all, dirs, roots.roots);
  GP_RETURN_IF_ERROR(CheckAssets(scan, options, source_label, roots));

  PatchedModelXml out;
  if (!scan.to_delete.empty()) {
    DropMissingAssets(all, scan, out);
    all.clear();  // it held deleted elements
    CollectElements(top, &all);
  }
  // Every rebased path is absolute: the compiler directories are no longer needed.
  for (XMLElement* c : dirs.compilers) {
    c->DeleteAttribute("meshdir");
    c->DeleteAttribute("texturedir");
    c->DeleteAttribute("assetdir");
  }
  ConvertPythonLists(all, &out.warnings);
  ClampSizes(all, options.size_limit, out);
  GP_RETURN_IF_ERROR(PlaceCameras(top, options.cameras, source_label, &out.warnings));

  tinyxml2::XMLPrinter printer;
  doc.Print(&printer);
  out.xml.assign(printer.CStr(), printer.CStrSize() > 0 ? printer.CStrSize() - 1 : 0);
  out.element_lines = ElementLines(doc);
  return out;
}

LoadedModel::LoadedModel(LoadedModel&& o) noexcept
    : model_(o.model_),
      warnings_(std::move(o.warnings_)),
      dropped_geoms_(std::move(o.dropped_geoms_)),
      patched_xml_(std::move(o.patched_xml_)),
      declared_njmax_(o.declared_njmax_),
      declared_nconmax_(o.declared_nconmax_) {
  o.model_ = nullptr;
}

LoadedModel& LoadedModel::operator=(LoadedModel&& o) noexcept {
  if (this != &o) {
    if (model_ != nullptr) mj_deleteModel(model_);
    model_ = o.model_;
    o.model_ = nullptr;
    warnings_ = std::move(o.warnings_);
    dropped_geoms_ = std::move(o.dropped_geoms_);
    patched_xml_ = std::move(o.patched_xml_);
    declared_njmax_ = o.declared_njmax_;
    declared_nconmax_ = o.declared_nconmax_;
  }
  return *this;
}

LoadedModel::~LoadedModel() {
  if (model_ != nullptr) mj_deleteModel(model_);
}

int LoadedModel::nq() const { return model_->nq; }
int LoadedModel::nv() const { return model_->nv; }
int LoadedModel::nu() const { return model_->nu; }
int LoadedModel::ngeom() const { return model_->ngeom; }
bool LoadedModel::HasBody(const std::string& name) const {
  return mj_name2id(model_, mjOBJ_BODY, name.c_str()) >= 0;
}
bool LoadedModel::HasSite(const std::string& name) const {
  return mj_name2id(model_, mjOBJ_SITE, name.c_str()) >= 0;
}
bool LoadedModel::HasJoint(const std::string& name) const {
  return mj_name2id(model_, mjOBJ_JOINT, name.c_str()) >= 0;
}
bool LoadedModel::HasGeom(const std::string& name) const {
  return mj_name2id(model_, mjOBJ_GEOM, name.c_str()) >= 0;
}
bool LoadedModel::HasCamera(const std::string& name) const {
  return mj_name2id(model_, mjOBJ_CAMERA, name.c_str()) >= 0;
}
std::vector<std::string> LoadedModel::CameraNames() const {
  std::vector<std::string> names;
  names.reserve(static_cast<size_t>(model_->ncam));
  for (int c = 0; c < model_->ncam; ++c) names.emplace_back(mj_id2name(model_, mjOBJ_CAMERA, c));
  return names;
}
std::optional<double> LoadedModel::CameraFovyDegrees(const std::string& name) const {
  const int id = mj_name2id(model_, mjOBJ_CAMERA, name.c_str());
  if (id < 0) return std::nullopt;
  return model_->cam_fovy[id];
}

StatusOr<LoadedModel> LoadModelFromPatchedXml(PatchedModelXml patched,
                                              const std::string& source_label) {
  // The XML goes to MuJoCo from memory through a VFS; asset paths are absolute, so MuJoCo reads
  // the assets from disk (names not in the VFS fall through to the filesystem).
  constexpr const char* kVfsName = "giftprep_rebased_model.xml";
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  if (mj_addBufferVFS(vfs.get(), kVfsName, patched.xml.data(),
                      static_cast<int>(patched.xml.size())) != 0) {
    mj_deleteVFS(vfs.get());
    return Internal(source_label + ": could not create the MuJoCo VFS file");
  }
  char error[2048] = "";
  // One model compiles at a time, as in the sample generator: MuJoCo's XML front end has shared
  // state (its error and warning handlers) across calls.
  static auto* parser_mutex = new std::mutex();
  std::unique_lock<std::mutex> parser_lock(*parser_mutex);
  mjModel* m = mj_loadXML(kVfsName, vfs.get(), error, sizeof error);
  parser_lock.unlock();
  mj_deleteVFS(vfs.get());
  if (m == nullptr) {
    std::string text = error;
    while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
    for (size_t at; (at = text.find(kVfsName)) != std::string::npos;) {
      text.replace(at, std::strlen(kVfsName), "the model XML");
    }
    for (char& c : text) {
      if (c == '\n') c = ' ';
    }
    return InvalidInput(source_label + ": MuJoCo " + mj_versionString() + " rejected the model: " +
                        WithOriginalLines(text, LineMap(patched.xml, patched.element_lines)));
  }
  LoadedModel out;
  out.model_ = m;
  out.warnings_ = std::move(patched.warnings);
  out.dropped_geoms_ = std::move(patched.dropped_geoms);
  out.declared_njmax_ = patched.declared_njmax;
  out.declared_nconmax_ = patched.declared_nconmax;
  out.patched_xml_ = std::move(patched.xml);
  return out;
}

StatusOr<LoadedModel> LoadModel(std::string_view xml, const ModelLoadOptions& options,
                                const std::string& source_label) {
  GP_ASSIGN_OR_RETURN(PatchedModelXml patched, PatchModelXml(xml, options, source_label));
  return LoadModelFromPatchedXml(std::move(patched), source_label);
}

}  // namespace giftprep::replay

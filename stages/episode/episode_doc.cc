#include "stages/episode/episode_doc.h"

#include <cmath>
#include <set>
#include <utility>

#include "pipeline/fs.h"
#include "pipeline/json_file.h"

namespace giftprep::episode {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The conventions every episode artifact follows, in words, whatever its source.
json Conventions() {
  return {{"units", "metres, radians, seconds"},
          {"quaternions", "wxyz (MuJoCo order)"},
          {"world_from_entity",
           "[T,E,7] x y z qw qx qy qz of the entity's pose in world; NaN when poses_from is "
           "object_poses (that stage estimates them)"},
          {"world_from_ee", "[T,A,7] grip site in world"},
          {"cam_from_world", "[T,V,3,4] [R|t], OpenCV camera axes (+z forward, y down, x right)"},
          {"intrinsics",
           "K per view; cameras[].pixel_centres says where pixel centres are: half-integer "
           "(MuJoCo: f = 0.5*H/tan(fovy*pi/360), cx = W/2, cy = H/2 for fovy cameras) or integer "
           "(OpenCV calibrations)"},
          {"images", "upright (row 0 = top); depth F32 z-depth in metres, NaN = hole"},
          {"frame_index", "row of the source's states / frames for each kept frame"},
          {"instance", "0 background, else entities[i] with instance_id i + 1"},
          {"closure", "0 open .. 1 closed: 1 - mean finger travel from the closed end"}};
}

const char* KindName(EntityKind k) {
  switch (k) {
    case EntityKind::kObject:
      return "object";
    case EntityKind::kFixture:
      return "fixture";
    case EntityKind::kEndEffector:
      return "end_effector";
  }
  return "object";
}

const char* PixelCentresName(PixelCentres p) {
  return p == PixelCentres::kInteger ? "integer (OpenCV)" : "half-integer (MuJoCo)";
}

const char* PosesFromName(PosesFrom p) {
  return p == PosesFrom::kObjectPoses ? "object_poses" : "simulation";
}

template <typename T>
json OrNull(const std::optional<T>& v) {
  return v ? json(*v) : json(nullptr);
}

json ContactJson(const ContactDoc& c) {
  return {{"frame", c.frame}, {"source_frame", c.source_frame}, {"end_effector", c.end_effector}};
}

json SymmetryJson(const SymmetryDoc& s) {
  json j = {{"type", s.type}};
  if (s.axis) j["axis"] = *s.axis;
  if (s.type == "discrete") j["order"] = s.order;
  return j;
}

json EntityJson(const EntityDoc& e) {
  return {{"name", e.name},
          {"kind", KindName(e.kind)},
          {"instance_id", e.instance_id},
          {"relevant", e.relevant},
          {"category", e.category},
          {"arm", e.arm.empty() ? json(nullptr) : json(e.arm)},
          {"mesh", OrNull(e.mesh)},
          {"mesh_digest", OrNull(e.mesh_digest)},
          {"symmetry", SymmetryJson(e.symmetry)},
          {"role_hints", e.role_hints},
          {"mask_id", OrNull(e.mask_id)},
          {"pose_body", OrNull(e.pose_body)},
          {"part_of", OrNull(e.part_of)},
          {"mask_rule", OrNull(e.mask_rule)},
          {"first_contact", e.first_contact ? ContactJson(*e.first_contact) : json(nullptr)},
          {"visible_frames", OrNull(e.visible_frames)}};
}

json EndEffectorJson(const EndEffectorDoc& a) {
  return {{"name", a.name},
          {"arm", a.arm},
          {"gripper", a.gripper},
          {"site", a.site},
          {"finger_joints", a.finger_joints},
          {"thumb_site", a.thumb_site},
          {"index_site", a.index_site},
          {"entity_index", a.entity_index}};
}

json CameraJson(const CameraDoc& c) {
  const auto& k = c.K;
  return {{"name", c.name},
          {"width", c.width},
          {"height", c.height},
          {"fovy_deg", OrNull(c.fovy_deg)},
          {"K", {{k[0], k[1], k[2]}, {k[3], k[4], k[5]}, {k[6], k[7], k[8]}}},
          {"distortion", c.distortion},
          {"pixel_centres", PixelCentresName(c.pixel_centres)},
          {"moves", c.moves},
          {"image_check", c.image_check}};
}

// ---- reading

std::optional<ContactDoc> ReadContact(JsonFields& parent, std::string_view key) {
  if (parent.Raw(key).is_null()) return std::nullopt;
  JsonFields f = parent.Object(key);
  ContactDoc c;
  c.frame = f.Get<int64_t>("frame");
  c.source_frame = f.Get<int64_t>("source_frame");
  c.end_effector = f.Get<std::string>("end_effector");
  return c;
}

SymmetryDoc ReadSymmetry(JsonFields& f) {
  SymmetryDoc s;
  s.type = f.Get<std::string>("type");
  if (auto axis = f.Optional<std::vector<double>>("axis")) {
    if (axis->size() != 3) {
      f.Fail("axis", "expected [x, y, z]");
    } else {
      s.axis = std::array<double, 3>{(*axis)[0], (*axis)[1], (*axis)[2]};
      if (!(std::hypot((*axis)[0], (*axis)[1], (*axis)[2]) > 0)) f.Fail("axis", "must not be zero");
    }
  }
  if (s.type == "discrete") {
    s.order = f.Get<int>("order");
    if (s.order < 2) f.Fail("order", std::to_string(s.order) + " must be >= 2");
  } else if (s.type != "none" && s.type != "unknown" && s.type != "continuous") {
    f.Fail("type", "'" + s.type + "' is not none, unknown, continuous or discrete");
  }
  return s;
}

EntityDoc ReadEntity(JsonFields& f) {
  EntityDoc e;
  e.name = f.Get<std::string>("name");
  const auto kind = f.Get<std::string>("kind");
  if (auto k = ParseEntityKind(kind)) {
    e.kind = *k;
  } else if (!kind.empty()) {
    f.Fail("kind", "'" + kind + "' is not object, fixture or end_effector");
  }
  e.instance_id = f.Get<int>("instance_id");
  e.relevant = f.Get<bool>("relevant");
  e.category = f.Get<std::string>("category");
  e.arm = f.Optional<std::string>("arm").value_or("");
  e.mesh = f.Optional<std::string>("mesh");
  e.mesh_digest = f.Optional<std::string>("mesh_digest");
  JsonFields sym = f.Object("symmetry");
  e.symmetry = ReadSymmetry(sym);
  e.role_hints = f.Get<std::vector<std::string>>("role_hints");
  e.mask_id = f.Optional<int>("mask_id");
  e.pose_body = f.Optional<std::string>("pose_body");
  e.part_of = f.Optional<std::string>("part_of");
  e.mask_rule = f.Optional<std::string>("mask_rule");
  e.first_contact = ReadContact(f, "first_contact");
  e.visible_frames = f.Optional<int64_t>("visible_frames");
  return e;
}

EndEffectorDoc ReadEndEffector(JsonFields& f) {
  EndEffectorDoc a;
  a.name = f.Get<std::string>("name");
  a.arm = f.Get<std::string>("arm");
  a.gripper = f.Get<std::string>("gripper");
  a.site = f.Get<std::string>("site");
  a.finger_joints = f.Get<std::vector<std::string>>("finger_joints");
  a.thumb_site = f.Get<std::string>("thumb_site");
  a.index_site = f.Get<std::string>("index_site");
  a.entity_index = f.Get<int>("entity_index");
  return a;
}

CameraDoc ReadCamera(JsonFields& f) {
  CameraDoc c;
  c.name = f.Get<std::string>("name");
  c.width = f.Get<int>("width");
  c.height = f.Get<int>("height");
  if (c.width <= 0 || c.height <= 0) f.Fail("width", "width and height must be > 0");
  c.fovy_deg = f.Optional<double>("fovy_deg");
  const json& k = f.Raw("K");
  bool k_ok = k.is_array() && k.size() == 3;
  for (size_t r = 0; k_ok && r < 3; ++r) {
    k_ok = k[r].is_array() && k[r].size() == 3;
    for (size_t col = 0; k_ok && col < 3; ++col) {
      k_ok = k[r][col].is_number();
      if (k_ok) c.K[r * 3 + col] = k[r][col].get<double>();
    }
  }
  if (!k_ok) f.Fail("K", "expected a 3x3 array of numbers");
  c.distortion = f.Get<std::vector<double>>("distortion");
  const auto centres = f.Get<std::string>("pixel_centres");
  if (centres == PixelCentresName(PixelCentres::kInteger)) {
    c.pixel_centres = PixelCentres::kInteger;
  } else if (centres == PixelCentresName(PixelCentres::kHalfInteger)) {
    c.pixel_centres = PixelCentres::kHalfInteger;
  } else if (!centres.empty()) {
    f.Fail("pixel_centres",
           "'" + centres + "' is not 'half-integer (MuJoCo)' or 'integer (OpenCV)'");
  }
  c.moves = f.Get<bool>("moves");
  c.image_check = f.Raw("image_check");
  return c;
}

SourceDoc ReadSource(JsonFields f) {
  SourceDoc s;
  s.path = f.Get<std::string>("path");
  s.digest = f.Get<std::string>("digest");
  s.layout = f.Get<std::string>("layout");
  s.demo = f.Get<std::string>("demo");
  s.env = f.Get<std::string>("env");
  s.frames = f.Get<int64_t>("frames");
  s.image_convention = f.Get<std::string>("image_convention");
  return s;
}

FiltersDoc ReadFilters(JsonFields f) {
  FiltersDoc d;
  d.drop_unsuccessful = f.Get<bool>("drop_unsuccessful");
  d.drop_noops = f.Get<bool>("drop_noops");
  d.noop_threshold = f.Optional<double>("noop_threshold");
  d.kept_frames = f.Get<int64_t>("kept_frames");
  d.source_frames = f.Get<int64_t>("source_frames");
  if (d.kept_frames < 0) f.Fail("kept_frames", "must be >= 0");
  return d;
}

// Rules between fields that every reader relies on.
Status CheckStructure(const EpisodeDoc& d, const std::string& where) {
  const size_t A = d.end_effectors.size();
  if (d.entities.size() < A) {
    return InvalidInput(where + ": entities: fewer entries than end_effectors (" +
                        std::to_string(d.entities.size()) + " < " + std::to_string(A) + ")");
  }
  for (size_t i = 0; i < d.entities.size(); ++i) {
    const EntityDoc& e = d.entities[i];
    const std::string field = where + ": entities[" + std::to_string(i) + "]";
    if (e.instance_id != static_cast<int>(i) + 1) {
      return InvalidInput(field + ".instance_id: " + std::to_string(e.instance_id) +
                          " must be the index + 1 (" + std::to_string(i + 1) + ")");
    }
    const bool is_ee_slot = i >= d.entities.size() - A;
    if (is_ee_slot != (e.kind == EntityKind::kEndEffector)) {
      return InvalidInput(field + ".kind: end effectors come last, one per end_effectors entry");
    }
  }
  for (size_t a = 0; a < A; ++a) {
    const size_t want = d.entities.size() - A + a;
    if (d.end_effectors[a].entity_index != static_cast<int>(want)) {
      return InvalidInput(where + ": end_effectors[" + std::to_string(a) +
                          "].entity_index: " + std::to_string(d.end_effectors[a].entity_index) +
                          " must be " + std::to_string(want));
    }
  }
  std::set<std::string> names;
  for (const CameraDoc& c : d.cameras) {
    if (!names.insert(c.name).second) {
      return InvalidInput(where + ": cameras: '" + c.name + "' appears twice");
    }
  }
  return Status::Ok();
}

}  // namespace

std::optional<EntityKind> ParseEntityKind(const std::string& name) {
  for (EntityKind k : {EntityKind::kObject, EntityKind::kFixture, EntityKind::kEndEffector}) {
    if (name == KindName(k)) return k;
  }
  return std::nullopt;
}

int EpisodeDoc::EntityIndex(const std::string& name) const {
  for (size_t i = 0; i < entities.size(); ++i) {
    if (entities[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

int EpisodeDoc::EndEffectorIndex(const std::string& name) const {
  for (size_t i = 0; i < end_effectors.size(); ++i) {
    if (end_effectors[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

int EpisodeDoc::CameraIndex(const std::string& name) const {
  for (size_t i = 0; i < cameras.size(); ++i) {
    if (cameras[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

json ToJson(const EpisodeDoc& d) {
  json entities = json::array();
  for (const EntityDoc& e : d.entities) entities.push_back(EntityJson(e));
  json end_effectors = json::array();
  for (const EndEffectorDoc& a : d.end_effectors) end_effectors.push_back(EndEffectorJson(a));
  json cameras = json::array();
  for (const CameraDoc& c : d.cameras) cameras.push_back(CameraJson(c));
  json first = nullptr;
  if (d.first_contact) {
    first = ContactJson(d.first_contact->contact);
    first["entity"] = d.first_contact->entity;
  }
  const SourceDoc& s = d.source;
  const FiltersDoc& f = d.filters;
  return {{"schema", kEpisodeSchema},
          {"schema_version", kEpisodeSchemaVersion},
          {"episode_id", d.episode_id},
          {"source",
           {{"path", s.path},
            {"digest", s.digest},
            {"layout", s.layout},
            {"demo", s.demo},
            {"env", s.env},
            {"frames", s.frames},
            {"image_convention", s.image_convention}}},
          {"fps", d.fps},
          {"success", OrNull(d.success)},
          {"success_from", d.success_from},
          {"excluded", OrNull(d.excluded)},
          {"filters",
           {{"drop_unsuccessful", f.drop_unsuccessful},
            {"drop_noops", f.drop_noops},
            {"noop_threshold", OrNull(f.noop_threshold)},
            {"kept_frames", f.kept_frames},
            {"source_frames", f.source_frames}}},
          {"instruction", d.instruction},
          {"entities_from", d.entities_from},
          {"entities", entities},
          {"end_effectors", end_effectors},
          {"first_contact", first},
          {"contacts_known", d.contacts_known},
          {"poses_from", PosesFromName(d.poses_from)},
          {"cameras", cameras},
          {"model", d.model},
          {"simulator", d.simulator},
          {"depth", d.depth},
          {"mask_overlaps", d.mask_overlaps},
          {"files", {{"frames", kFramesFile}, {"views", kViewsFile}}},
          {"conventions", Conventions()}};
}

StatusOr<EpisodeDoc> ParseEpisodeDoc(const json& j, const std::string& where) {
  GP_RETURN_IF_ERROR(CheckSchema(j, where, kEpisodeSchema, kEpisodeSchemaVersion));
  JsonFields f(j, where);
  EpisodeDoc d;
  d.episode_id = f.Get<std::string>("episode_id");
  d.source = ReadSource(f.Object("source"));
  d.fps = f.Get<double>("fps");
  d.success = f.Optional<bool>("success");
  d.success_from = f.Get<std::string>("success_from");
  d.excluded = f.Optional<std::string>("excluded");
  d.filters = ReadFilters(f.Object("filters"));
  d.instruction = f.Get<std::string>("instruction");
  d.entities_from = f.Get<std::string>("entities_from");
  for (JsonFields& e : f.Objects("entities")) d.entities.push_back(ReadEntity(e));
  for (JsonFields& a : f.Objects("end_effectors")) d.end_effectors.push_back(ReadEndEffector(a));
  if (!f.Raw("first_contact").is_null()) {
    JsonFields fc = f.Object("first_contact");
    d.first_contact = FirstContactDoc{fc.Get<std::string>("entity"), {}};
    d.first_contact->contact = *ReadContact(f, "first_contact");
  }
  d.contacts_known = f.Get<bool>("contacts_known");
  const auto poses_from = f.Get<std::string>("poses_from");
  if (poses_from == "object_poses") {
    d.poses_from = PosesFrom::kObjectPoses;
  } else if (poses_from != "simulation" && !poses_from.empty()) {
    f.Fail("poses_from", "'" + poses_from + "' is not simulation or object_poses");
  }
  for (JsonFields& c : f.Objects("cameras")) d.cameras.push_back(ReadCamera(c));
  d.model = f.Raw("model");
  d.simulator = f.Raw("simulator");
  d.depth = f.Raw("depth");
  d.mask_overlaps = f.Raw("mask_overlaps");
  GP_RETURN_IF_ERROR(f.status());
  GP_RETURN_IF_ERROR(CheckStructure(d, where));
  return d;
}

StatusOr<EpisodeDoc> ReadEpisodeDoc(const fs::path& path) {
  GP_ASSIGN_OR_RETURN(json j, ReadJsonFile(path));
  return ParseEpisodeDoc(j, path.string());
}

Status WriteEpisodeDoc(const EpisodeDoc& doc, const fs::path& path) {
  return WriteFileAtomic(path, ToJson(doc).dump(1) + "\n", path.parent_path());
}

StatusOr<SymmetryDoc> ParseSymmetry(const json& j, const std::string& field) {
  if (j.is_null()) return SymmetryDoc{};
  JsonFields f(j, field);
  SymmetryDoc s = ReadSymmetry(f);
  GP_RETURN_IF_ERROR(f.status());
  return s;
}

std::string WorkspaceRelative(const fs::path& path, const fs::path& workspace_root) {
  if (workspace_root.empty()) return path.string();
  const fs::path rel = path.lexically_relative(workspace_root);
  if (!rel.empty() && *rel.begin() != "..") return rel.generic_string();
  return path.string();
}

StatusOr<std::optional<EpisodeArtifact>> LoadEpisodeArtifact(
    const std::map<std::string, UpstreamOutputs>& upstream) {
  const UpstreamOutputs& root = RootArtifact(upstream);
  EpisodeArtifact a;
  a.doc_path = root.Find(kDocFile);
  if (a.doc_path.empty()) return std::optional<EpisodeArtifact>();
  a.frames_path = root.Find(kFramesFile);
  a.views_path = root.Find(kViewsFile);
  for (const auto& [path, name] :
       {std::pair{&a.frames_path, kFramesFile}, {&a.views_path, kViewsFile}}) {
    if (path->empty()) {
      return NotFound(a.doc_path.parent_path().string() + ": " + name +
                      " is missing beside episode.json");
    }
  }
  a.digest = root.digest;
  GP_ASSIGN_OR_RETURN(a.doc, ReadEpisodeDoc(a.doc_path));
  return std::optional<EpisodeArtifact>(std::move(a));
}

}  // namespace giftprep::episode

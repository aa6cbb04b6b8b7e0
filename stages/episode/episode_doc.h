// The episode artifact's document, episode.json (schemas/episode): the one typed contract between
// the stages that make an episode artifact (replay for simulation demos, ingest for RGB-D
// recordings, and every later source kind) and the stages that read it. Sources fill an
// EpisodeDoc and write it with WriteEpisodeDoc; readers get it from ReadEpisodeDoc or
// LoadEpisodeArtifact, which check every field and name the file and the key of the first bad
// one. This folder is not a stage.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/stage.h"
#include "pipeline/status.h"

namespace giftprep::episode {

inline constexpr char kEpisodeSchema[] = "giftprep.episode";
inline constexpr int kEpisodeSchemaVersion = 2;
// The tensor files beside episode.json.
inline constexpr char kDocFile[] = "episode.json";
inline constexpr char kFramesFile[] = "frames.safetensors";
inline constexpr char kViewsFile[] = "views.safetensors";

struct SourceDoc {
  std::string path;    // relative to the workspace when inside it
  std::string digest;  // XXH3-128 of the source file
  std::string layout;  // libero / robomimic / robosuite_raw / robosuite_legacy / rgbd_episode
  std::string demo;
  std::string env;  // the simulation environment's name; "" for recordings
  int64_t frames = 0;
  std::string image_convention;  // storage orientation of the source's images
};

struct FiltersDoc {
  bool drop_unsuccessful = false;
  bool drop_noops = false;
  std::optional<double> noop_threshold;  // null where the source kind has no no-op filter
  int64_t kept_frames = 0;
  int64_t source_frames = 0;
};

// An end effector's first contact with one entity.
struct ContactDoc {
  int64_t frame = 0;         // kept frame
  int64_t source_frame = 0;  // source row
  std::string end_effector;
};

// The first instruction-relevant entity an end effector touches.
struct FirstContactDoc {
  std::string entity;
  ContactDoc contact;
};

// How an object's pose is ambiguous. "unknown" (simulation: nothing says) is read as "none".
struct SymmetryDoc {
  std::string type = "none";                  // none / unknown / continuous / discrete
  std::optional<std::array<double, 3>> axis;  // object frame; unset: +z
  int order = 0;                              // discrete: rotations by 2*pi/order
};

enum class EntityKind { kObject, kFixture, kEndEffector };
// "object" / "fixture" / "end_effector"; nullopt for anything else.
std::optional<EntityKind> ParseEntityKind(const std::string& name);

struct EntityDoc {
  std::string name;
  EntityKind kind = EntityKind::kObject;
  int instance_id = 0;  // entity index + 1; the value in the views' instance images
  bool relevant = false;
  std::string category;             // BDDL type; "" when the source names none
  std::string arm;                  // designated arm (end effectors: their arm); "" when none
  std::optional<std::string> mesh;  // relative to the workspace when inside it
  std::optional<std::string> mesh_digest;  // so that a changed mesh changes the artifact
  SymmetryDoc symmetry;
  std::vector<std::string> role_hints;   // recordings: e.g. "anchor"
  std::optional<int> mask_id;            // recordings: the object's id in the source masks
  std::optional<std::string> pose_body;  // simulation scene entities: the body posed
  // A fixture region the instruction names: the fixture it is part of, and how its pixels were
  // chosen (the region rule and the site and body it used).
  std::optional<std::string> part_of;
  std::optional<std::string> mask_rule;
  std::optional<ContactDoc> first_contact;
  std::optional<int64_t> visible_frames;  // recordings: frames where the mask shows it
};

struct EndEffectorDoc {
  std::string name;
  std::string arm;      // right / left (a single arm is right)
  std::string gripper;  // parallel / dexterous
  std::string site;     // simulation: the grip site; "" for recordings
  std::vector<std::string> finger_joints;
  std::string thumb_site;  // dexterous hands; "" otherwise
  std::string index_site;
  int entity_index = 0;  // its entry in `entities`
};

enum class PixelCentres {
  kHalfInteger,  // pixel (i, j) covers [i, i+1) x [j, j+1): MuJoCo, OpenGL
  kInteger,      // pixel (i, j) is centred on (i, j): OpenCV calibrations
};

struct CameraDoc {
  std::string name;
  int width = 0;
  int height = 0;
  std::optional<double> fovy_deg;  // simulation cameras
  std::array<double, 9> K{};       // row-major 3x3
  std::vector<double> distortion;  // OpenCV coefficients; empty = none
  PixelCentres pixel_centres = PixelCentres::kHalfInteger;
  bool moves = false;
  nlohmann::json image_check;  // the stored-image comparison, or {"skipped": reason}
};

enum class PosesFrom {
  kSimulation,   // frames.safetensors world_from_entity: the simulator's poses
  kObjectPoses,  // NaN there: the object_poses stage estimates them
};

struct EpisodeDoc {
  std::string episode_id;
  SourceDoc source;
  double fps = 20.0;
  std::optional<bool> success;          // null: unknown
  std::string success_from;             // rewards / dones / none
  std::optional<std::string> excluded;  // why the episode keeps no frame
  FiltersDoc filters;
  std::string instruction;
  std::string entities_from;
  // Scene entities (objects of interest, other objects, fixtures), then one per end effector.
  std::vector<EntityDoc> entities;
  std::vector<EndEffectorDoc> end_effectors;
  std::optional<FirstContactDoc> first_contact;
  bool contacts_known = true;  // false: frames.safetensors contact is all zero, not measured
  PosesFrom poses_from = PosesFrom::kSimulation;
  std::vector<CameraDoc> cameras;
  // Source-specific diagnostics, kept as the source wrote them (schemas/episode): simulation
  // `model` and `simulator`; recordings `depth` and `mask_overlaps`. Null where not applicable.
  nlohmann::json model;
  nlohmann::json simulator;
  nlohmann::json depth;
  nlohmann::json mask_overlaps;

  size_t NumEndEffectors() const { return end_effectors.size(); }
  size_t NumSceneEntities() const { return entities.size() - end_effectors.size(); }
  int64_t NumFrames() const { return filters.kept_frames; }
  // Index of the entity / end effector / camera of that name, or -1.
  int EntityIndex(const std::string& name) const;
  int EndEffectorIndex(const std::string& name) const;
  int CameraIndex(const std::string& name) const;
};

// The document as written (schema, version, files and conventions added).
nlohmann::json ToJson(const EpisodeDoc& doc);
// Reads a document; `where` names it in errors. Checks types, the schema and its version, and
// the structure the readers rely on (end effectors after the scene entities, instance ids).
[[nodiscard]] StatusOr<EpisodeDoc> ParseEpisodeDoc(const nlohmann::json& json,
                                                   const std::string& where);
[[nodiscard]] StatusOr<EpisodeDoc> ReadEpisodeDoc(const std::filesystem::path& path);
[[nodiscard]] Status WriteEpisodeDoc(const EpisodeDoc& doc, const std::filesystem::path& path);

// Validates a symmetry given as JSON (a recording's declaration, or the document's); `field`
// names it in errors. Absent / null: none.
[[nodiscard]] StatusOr<SymmetryDoc> ParseSymmetry(const nlohmann::json& json,
                                                  const std::string& field);

// `path` relative to the workspace root when it lies inside it, else as given: artifacts do
// not depend on where the workspace lives, so two checkouts build identical bytes.
std::string WorkspaceRelative(const std::filesystem::path& path,
                              const std::filesystem::path& workspace_root);

// The episode artifact among a stage's upstream outputs: the document and its files.
struct EpisodeArtifact {
  EpisodeDoc doc;
  std::filesystem::path doc_path;
  std::filesystem::path frames_path;
  std::filesystem::path views_path;
  std::string digest;  // combined digest of the artifact's files, as committed
};
// nullopt when no upstream holds an episode document (the episode has no artifact).
[[nodiscard]] StatusOr<std::optional<EpisodeArtifact>> LoadEpisodeArtifact(
    const std::map<std::string, UpstreamOutputs>& upstream);

}  // namespace giftprep::episode

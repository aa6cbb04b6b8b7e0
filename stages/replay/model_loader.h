// Model loading for the replay stage: take the MJCF XML a demonstration recorded (robosuite /
// LIBERO `model_file`, written by MuJoCo 2.x or 3.x on the recording machine), rebase its asset
// paths onto configured asset roots, convert what real files hold that no MuJoCo parses, and load
// it with MuJoCo 3 (the version the build links; MuJoCo 3 reads 2.x XML natively). MuJoCo and
// tinyxml2 stay inside model_loader.cc.
//
// Asset path rebasing (elements mesh, texture, hfield, skin, include; attributes `file` and the
// cube-texture faces `fileright fileleft fileup filedown filefront fileback`):
//   1. The `<compiler>` directory is prefixed as MuJoCo would (meshdir for mesh and skin,
//   texturedir
//      for texture and hfield, else assetdir) unless the file path is absolute; the compiler's
//      meshdir / texturedir / assetdir are then removed, because every rebased path is absolute.
//   2. The path is normalised lexically (`a/../b` -> `b`). Its path relative to a root is then, in
//      order of preference:
//        a. what follows the LAST `models/assets` component pair (robosuite: a root is a folder
//           laid out as `robosuite/models/assets/`, e.g. ../shared/datasets/robosuite-lift/assets);
//        b. else what follows the LAST `robosuite`, `libero`, `chiliocosm` or `robocasa` component
//           (a root is then the python package folder, e.g. `.../libero/libero`, holding
//           `assets/...`; chiliocosm is LIBERO's first name, in the paths of files released from
//           it; RoboCasa's own assets lie under `robocasa/models/assets/`, which rule a. already
//           takes);
//        c. else, for a relative path, the path itself; for an absolute path, the path relative to
//           the root it already lies in (an absolute path outside every root is refused).
//   3. Each root is tried in order; the first `root/relative` that is a regular file wins. Under
//      rule a, the roots laid out as `<package>/models/assets` for the recorded path's package
//      (`.../robocasa/models/assets/...` -> a root ending in robocasa/models/assets) come first,
//      so robosuite's and RoboCasa's files of the same relative path are not confused.
//   4. A relative part that climbs out (`..` first after normalising), or a candidate whose
//      symlink-resolved location (weakly_canonical) is outside its root, is refused: kInvalidInput
//      naming the element and the path. This is checked for every candidate, before existence.
// Every missing asset is reported in ONE message (element, name, attribute, recorded path, the
// candidates tried). With `missing_assets: drop_geoms` a missing mesh is removed together with
// every geom using it (and contact pairs naming those geoms); a missing texture is removed and the
// materials using it lose their texture; the dropped items are listed in `warnings`. Missing
// hfield / skin / include files are always an error.
//
// Conversions, each needed by real files and warned about (one line per attribute kind):
//   robosuite 1.0 wrote Python lists as attribute values (`pos="[0, 0, 0.005]"`, on ~100 sites of
//   its Wipe model); they become MJCF number lists ("0 0 0.005").
// Cameras placed by the source (RoboCasa adds its robot-mounted cameras to the recorded model when
// it replays, from the episode's camera configs): each is found by name under its parent body (the
// worldbody when it names none) or created there with mode="fixed"; pos, quat and the listed
// attributes are set, a recorded `fovy` dropped first when they give `sensorsize` (MuJoCo
// refuses both). A parent body the model lacks skips the camera, and so does a camera of that
// name under another body (kept where it is), each with a warning, as RoboCasa does.
// Nothing else is rewritten: MuJoCo 3 reads autolimits, camera intrinsics (focal, focalpixel,
// principal, sensorsize, resolution), material layers, actuatorfrcrange and the rest natively.
// What MuJoCo rejects fails with MuJoCo's own message (it names the element or attribute and its
// line), prefixed with the source label; its line numbers are mapped back to the lines of the
// recorded XML, never those of the rebased copy MuJoCo compiled.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "pipeline/status.h"

struct mjModel_;  // MuJoCo's model struct (`mjModel`), defined in <mujoco/mjmodel.h>.

namespace giftprep::replay {

// A camera to place in the model (see above). Frames: `parent_from_camera` position and quaternion
// (w, x, y, z), relative to `parent_body` ("" = the worldbody).
struct CameraPlacement {
  std::string name;
  std::array<double, 3> pos = {0, 0, 0};
  std::array<double, 4> quat_wxyz = {1, 0, 0, 0};
  std::string parent_body;
  std::vector<std::pair<std::string, std::string>> attributes;  // e.g. {"fovy", "60"}
};

struct ModelLoadOptions {
  // Folders tried in order (see the rebasing rule above). Relative roots are taken relative to the
  // current directory. At least one is required.
  std::vector<std::string> asset_roots;
  // "error" | "drop_geoms".
  std::string missing_assets = "error";
  // > 0: `<size njmax/nconmax>` values above it are lowered to it (the declared values are kept in
  // the result). MuJoCo sizes mjData's arena as ~5·njmax² numbers when `memory` is not given, and
  // the compiler itself makes an mjData: robosuite's njmax = 5000 costs ~1 GB and over a second
  // per load. A replay that fills the lowered limits raises them back (replay_stage.cc).
  int size_limit = 0;
  // Cameras the source places (RoboCasa's camera configs); applied after the asset rebasing.
  std::vector<CameraPlacement> cameras;
  // The configuration entry these options come from ("sources.lift"): messages name its keys.
  std::string source_field = "the source";

  // Names the offending field, value and rule, e.g.
  // "model.missing_assets: \"skip\" is not one of error | drop_geoms".
  [[nodiscard]] Status Validate() const;
};

// The result of rebasing and patching, before MuJoCo sees it.
struct PatchedModelXml {
  std::string xml;                    // asset paths absolute, inside the configured roots
  std::vector<std::string> warnings;  // one line per dropped item or lossy patch
  std::vector<std::string> dropped_geoms;
  std::vector<std::string> dropped_assets;  // "mesh robot0_link5_vis_2", "texture texplane"
  int declared_njmax = -1;                  // <size> values before `size_limit` (-1: not given)
  int declared_nconmax = -1;
  // The recorded XML's line of each element of `xml`, in document order (0: added by giftprep):
  // compile errors are mapped back through it.
  std::vector<int> element_lines;
};

// Rebases and patches `xml` (no MuJoCo involved). `source_label` names the source in errors, e.g.
// "demo.hdf5 data/demo_1 model_file".
[[nodiscard]] StatusOr<PatchedModelXml> PatchModelXml(std::string_view xml,
                                                      const ModelLoadOptions& options,
                                                      const std::string& source_label);

// A compiled MuJoCo model; move-only, frees the mjModel on destruction.
class LoadedModel {
 public:
  LoadedModel(LoadedModel&&) noexcept;
  LoadedModel& operator=(LoadedModel&&) noexcept;
  LoadedModel(const LoadedModel&) = delete;
  LoadedModel& operator=(const LoadedModel&) = delete;
  ~LoadedModel();

  // The mjModel (for code inside giftprep_replay that includes <mujoco/mujoco.h>). Never null.
  const mjModel_* model() const { return model_; }
  mjModel_* mutable_model() { return model_; }

  int nq() const;
  int nv() const;
  int nu() const;
  int ngeom() const;
  bool HasBody(const std::string& name) const;
  bool HasSite(const std::string& name) const;
  bool HasJoint(const std::string& name) const;
  bool HasGeom(const std::string& name) const;
  bool HasCamera(const std::string& name) const;
  std::vector<std::string> CameraNames() const;  // in model order
  // The camera's vertical field of view in degrees, or nullopt for an unknown camera.
  std::optional<double> CameraFovyDegrees(const std::string& name) const;

  // Warnings from patching (dropped geoms, converted attribute values).
  const std::vector<std::string>& warnings() const { return warnings_; }
  const std::vector<std::string>& dropped_geoms() const { return dropped_geoms_; }
  // The XML MuJoCo compiled.
  const std::string& patched_xml() const { return patched_xml_; }
  // `<size njmax nconmax>` as the XML declared them (-1: not given), before `size_limit`.
  int declared_njmax() const { return declared_njmax_; }
  int declared_nconmax() const { return declared_nconmax_; }

 private:
  friend StatusOr<LoadedModel> LoadModelFromPatchedXml(PatchedModelXml patched,
                                                       const std::string& source_label);
  LoadedModel() = default;

  mjModel_* model_ = nullptr;
  std::vector<std::string> warnings_;
  std::vector<std::string> dropped_geoms_;
  std::string patched_xml_;
  int declared_njmax_ = -1;
  int declared_nconmax_ = -1;
};

// PatchModelXml + compile with MuJoCo (from memory, through a MuJoCo VFS). Errors carry
// `source_label` and, for compile errors, MuJoCo's message with the recorded XML's line numbers.
[[nodiscard]] StatusOr<LoadedModel> LoadModel(std::string_view xml, const ModelLoadOptions& options,
                                              const std::string& source_label);

// Compiles an already patched XML.
[[nodiscard]] StatusOr<LoadedModel> LoadModelFromPatchedXml(PatchedModelXml patched,
                                                            const std::string& source_label);

}  // namespace giftprep::replay

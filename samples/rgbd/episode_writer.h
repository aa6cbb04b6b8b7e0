// Writer for "real-robot" RGB-D episode folders (schemas/rgbd_episode/README.md), the input of the
// ingest stage. Inputs are plain buffers so that callers (the MuJoCo sample renderer,
// tests) need neither OpenCV nor Eigen.
//
// Usage: EpisodeWriter::Begin(out_dir, spec) -> AddFrame(...) per frame -> Finish(). Everything is
// written into a temp sibling folder that Finish() renames to out_dir; any error (or destroying
// the writer unfinished) removes the temp folder, so no partial episode is ever visible.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "samples/rgbd/depth_noise.h"
#include "samples/rgbd/mesh.h"

namespace giftprep::samples {

inline constexpr int kRgbdEpisodeSchemaVersion = 1;

// A rigid transform named by what it maps, e.g. world_from_ee: p_world = R p_ee + t.
struct RigidTransform {
  std::array<double, 3> translation_m{0, 0, 0};
  std::array<double, 4> rotation_wxyz{1, 0, 0, 0};  // unit quaternion, w first
};

struct CameraSpec {
  std::string name = "camera";
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  // OpenCV model and coefficient order: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]].
  std::string distortion_model = "opencv";
  std::vector<double> distortion_coeffs = {0, 0, 0, 0, 0};
  // Static extrinsics (OpenCV camera axes: +x right, +y down, +z forward). Leave unset and give
  // RgbdFrame::world_from_cam on every frame for a moving (wrist) camera.
  std::optional<RigidTransform> world_from_cam;
};

struct Symmetry {
  std::string type = "none";            // none | continuous | discrete
  std::array<double, 3> axis{0, 0, 1};  // object-frame axis (continuous / discrete)
  int order = 1;                        // discrete: rotations by 2 pi / order are symmetries
};

struct ObjectSpec {
  std::string name;                     // unique, [A-Za-z0-9_.-]+, also the mesh file stem
  int id = 0;                           // mask value, 1..255
  std::string kind = "object";          // object | fixture
  std::vector<std::string> role_hints;  // e.g. instruction_relevant, anchor, target, distractor
  std::string arm;                      // designated arm for bimanual tasks: left | right | ""
  std::optional<TriangleMesh> mesh;     // written to meshes/<name>.obj when given
  Symmetry symmetry;
};

struct EndEffectorSpec {
  std::string name;                  // e.g. "right", "left"
  std::string arm = "right";         // left | right (a single arm is "right")
  std::string gripper = "parallel";  // parallel | dexterous
};

struct EpisodeSpec {
  std::string episode_name;  // recorded in episode.json, free text
  std::string instruction;
  double fps = 20.0;
  CameraSpec camera;
  std::vector<ObjectSpec> objects;
  std::vector<EndEffectorSpec> end_effectors;
  // Metres per stored depth unit; must equal noise.depth_scale_m (kept separate so a caller
  // cannot forget it: 0 is rejected).
  double depth_scale_m = 0.001;
  DepthNoiseOptions noise;
  uint64_t seed = 0;  // frame f uses MixSeed(seed, f)
  // Instance ids not listed in `objects` become background (0) instead of an error; for renders
  // where the robot or the table also carry ids.
  bool unlisted_ids_to_background = false;
  // Erodes every object's mask by this many pixels (disc of that radius; 0 = off) before it is
  // written, as a SAM2-style tool under-segments: the object's outermost pixels, at its
  // silhouette and where it meets another object, become background. Out-of-image pixels do not
  // erode. Depth, RGB and ground truth are untouched; recorded as episode.json masks.erosion_px.
  int mask_erosion_px = 0;
  bool overwrite = false;  // replace an existing out_dir (otherwise an error)
};

struct EndEffectorFrame {
  std::string name;  // one of EpisodeSpec::end_effectors
  RigidTransform world_from_ee;
  double gripper_closure = 0;             // 0 open .. 1 closed
  std::optional<double> gripper_width_m;  // finger opening, when known
};

struct ObjectPoseTruth {
  std::string name;
  RigidTransform world_from_object;
};

struct RgbdFrame {
  std::optional<double> timestamp_s;            // default frame_index / fps
  std::vector<uint8_t> rgb;                     // H*W*3, R G B, row 0 = top
  std::vector<float> depth_m;                   // H*W, clean metric depth along +z (not ray length)
  std::vector<int32_t> instance_ids;            // H*W, 0 = background, else an object id
  std::vector<EndEffectorFrame> end_effectors;  // one per EpisodeSpec::end_effectors
  std::optional<RigidTransform> world_from_cam;  // required iff the camera has no static one
  // Optional ground truth (sample world only): written to ground_truth/, which ingest ignores.
  std::vector<ObjectPoseTruth> object_poses_truth;
};

class EpisodeWriter {
 public:
  [[nodiscard]] static StatusOr<std::unique_ptr<EpisodeWriter>> Begin(
      const std::filesystem::path& out_dir, const EpisodeSpec& spec);
  ~EpisodeWriter();
  EpisodeWriter(const EpisodeWriter&) = delete;
  EpisodeWriter& operator=(const EpisodeWriter&) = delete;

  // Validates and writes one frame; on error the temp folder is removed and the writer is dead.
  [[nodiscard]] Status AddFrame(const RgbdFrame& frame);
  // Writes the per-episode files and renames the folder into place.
  [[nodiscard]] Status Finish();

  int frames_written() const { return frame_count_; }

 private:
  EpisodeWriter(std::filesystem::path out_dir, std::filesystem::path tmp_dir, EpisodeSpec spec);
  Status AddFrameImpl(const RgbdFrame& frame);
  Status FinishImpl();
  void Abort();

  std::filesystem::path out_dir_, tmp_dir_;
  EpisodeSpec spec_;
  int frame_count_ = 0;
  bool dead_ = false;
  bool finished_ = false;
  std::string robot_jsonl_, extrinsics_jsonl_, truth_jsonl_;
};

// Convenience: Begin + AddFrame for each + Finish.
[[nodiscard]] Status WriteRgbdEpisode(const std::filesystem::path& out_dir, const EpisodeSpec& spec,
                                      const std::vector<RgbdFrame>& frames);

// Validation used by Begin (exposed for tests / callers that want to check early).
[[nodiscard]] Status ValidateEpisodeSpec(const EpisodeSpec& spec);

}  // namespace giftprep::samples

// Readers for simulation demonstration files in HDF5: LIBERO (released and raw
// collection layouts), robomimic, robosuite raw collection and the older robosuite layout whose
// `model_file` attribute names a file in a `models/` folder beside the HDF5.
//
// HDF5 stays inside hdf5_source.cc: this header only has plain structs. Every error names the file
// (the path as given) and the HDF5 path it is about, e.g.
//   "demo.hdf5: /data/demo_2/states: missing dataset".
//
// Decisions:
// - Each function opens the file, reads, and closes every handle before returning; nothing is
//   kept open between calls. Calls are serialised by one process-wide mutex, because Debian's
//   HDF5 is built without thread safety and the scheduler runs episodes in parallel.
// - OpenSource checks the structure of every demo (states 2-D float64, actions 2-D with the same
//   row count) and fails on the first bad one: a broken source file is reported before any work.
// - Every read runs first in a forked checking process, once per file (path, size, mtime) and
//   read per process: libhdf5 can crash or loop forever on a corrupt file, and that must cost the
//   file, not the process. A check past 30 s plus 1 s per 20 MB of file counts as a hang
//   (GIFTPREP_HDF5_CHECK_TIMEOUT_S replaces the limit).
// - Demo groups are the children of /data whose names start with "demo", in natural order
//   (demo_2 before demo_10).
// - `image_convention`: the file's `macros_image_convention` attribute where present; otherwise
//   "opengl" (bottom-up) for LIBERO and robosuite, "upright" for robomimic and RoboCasa.
// - RoboCasa's HDF5 files (v0.1 / v0.2) are robomimic files whose demos carry an `ep_meta`
//   attribute (JSON: instruction, objects, fixtures, camera configs; robocasa_meta.h): layout
//   "robocasa"; replay takes the episode's entities and cameras from it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/robocasa_meta.h"

namespace giftprep::replay {

struct SourceDemo {
  std::string name;        // e.g. "demo_1"
  size_t frames = 0;       // rows of `states`
  size_t state_width = 0;  // columns of `states` (1 + nq + nv for robosuite / LIBERO)
  size_t action_width = 0;
  bool has_dones = false;
  bool has_rewards = false;
  bool has_model_file = false;  // the demo carries a `model_file` attribute
};

// The MuJoCo that recorded a file, as far as the file says.
struct RecordedMujoco {
  std::string version;  // "2.3.7"; a major only ("2", "2.3", "3") when inferred; "" unknown
  std::string from;     // which attribute said so
};

struct SourceFile {
  std::string path;  // as given to OpenSource
  // "libero" | "robomimic" | "robocasa" | "robosuite_raw" | "robosuite_legacy"; sources other
  // than HDF5 name theirs ("robocasa_lerobot").
  std::string layout;
  std::string env_name;
  std::string instruction;  // LIBERO: problem_info.language_instruction, else the BDDL language
  std::string bddl_file_name;
  std::string bddl_content;  // empty when the file embeds no BDDL
  std::string image_convention;
  std::vector<SourceDemo> demos;
  // Cameras with stored observation images, from the first demo's obs/<cam>_rgb (LIBERO) or
  // obs/<cam>_image (robomimic) datasets; `camera_obs_keys[i]` is the dataset name for cameras[i].
  std::vector<std::string> cameras;
  std::vector<std::string> camera_obs_keys;
  RecordedMujoco recorded_mujoco;
  // RoboCasa: the first demo's ep_meta (JSON text), for descriptions; "" otherwise.
  std::string ep_meta;
  // Attributes of /data: strings as read (UTF-8), numeric scalars as decimal text.
  std::map<std::string, std::string> attributes;
};

// Row-major 2-D array of doubles.
struct Matrix {
  size_t rows = 0;
  size_t cols = 0;
  std::vector<double> data;
  double at(size_t r, size_t c) const { return data[r * cols + c]; }
};

// uint8 images [frames, height, width, channels], row-major, as stored (no flip applied).
struct ImageStack {
  size_t frames = 0;
  size_t height = 0;
  size_t width = 0;
  size_t channels = 0;
  std::vector<uint8_t> data;
};

// The demo's MJCF: the `model_file` attribute when it holds XML, otherwise (legacy robosuite) the
// file of that name in the `models/` folder beside the HDF5.
struct ModelXml {
  std::string xml;
  // Where the XML was read, for errors: "demo.hdf5: /data/demo_1 model_file", or the
  // models/*.xml file's path.
  std::string origin;
};

// Which stored cameras' images a demo reader reads: decoding a camera's images (a video, for
// RoboCasa365) costs time and memory, so only those of the cameras replay renders are read.
struct StoredImageRequest {
  bool read = false;  // false: none
  // The model cameras replay renders; empty: every stored camera.
  std::vector<std::string> rendered;

  // Whether the images of `stored` (a name from SourceFile::cameras) are wanted: it is rendered
  // under its own name or as LIBERO's robot0_<name>.
  [[nodiscard]] bool Wants(const std::string& stored) const;
};

// Everything replay reads of one demo, read while the file is open once: what the simulation
// source kind hands to replay.
struct DemoRecord {
  SourceFile source;  // the file's metadata (layout, env, instruction, BDDL, stored cameras)
  SourceDemo demo;
  Matrix states;   // [T, 1 + nq + nv]
  Matrix actions;  // [T, action width]
  // Where states and actions were read, for errors: "demo.hdf5: /data/demo_1/states".
  std::string states_origin;
  std::string actions_origin;
  // RoboCasa: the episode's ep_meta, parsed once by the reader, and where it was read; none for
  // other sources.
  std::optional<RoboCasaEpisodeMeta> ep_meta;
  std::string ep_meta_origin;
  ModelXml model;
  std::vector<double> rewards;  // empty when the demo stores none
  std::vector<double> dones;
  // Stored observation images by obs key (SourceFile::camera_obs_keys), as stored; only those
  // a StoredImageRequest asks for.
  std::map<std::string, ImageStack> stored_images;
};

// Detects the layout and reads the file's metadata and every demo's shape.
[[nodiscard]] StatusOr<SourceFile> OpenSource(const std::string& path);

// /data/<demo>/states as float64 [T, W].
[[nodiscard]] StatusOr<Matrix> ReadDemoStates(const std::string& path, const std::string& demo);
// /data/<demo>/actions [T, A]; its row count must equal that of states.
[[nodiscard]] StatusOr<Matrix> ReadDemoActions(const std::string& path, const std::string& demo);
[[nodiscard]] StatusOr<ModelXml> ReadDemoModel(const std::string& path, const std::string& demo);
// ReadDemoModel's XML alone.
[[nodiscard]] StatusOr<std::string> ReadModelXml(const std::string& path, const std::string& demo);
// /data/<demo>/dones and /rewards as doubles (any stored numeric type); NotFound when absent.
[[nodiscard]] StatusOr<std::vector<double>> ReadDones(const std::string& path,
                                                      const std::string& demo);
[[nodiscard]] StatusOr<std::vector<double>> ReadRewards(const std::string& path,
                                                        const std::string& demo);
// Stored observation images of `camera` (a name from SourceFile::cameras, or the obs key itself).
[[nodiscard]] StatusOr<ImageStack> ReadObsImages(const std::string& path, const std::string& demo,
                                                 const std::string& camera);

// The demo `demo` of the file with its states, actions, model, rewards and dones (when stored)
// and the stored images `stored_images` asks for. NotFound for an unknown demo.
[[nodiscard]] StatusOr<DemoRecord> ReadDemoRecord(const std::string& path, const std::string& demo,
                                                  const StoredImageRequest& stored_images);

// What `giftprep inspect PATH.hdf5 [--json]` shows: layout, env, instruction, image convention,
// demos [{name, frames, state_width, action_width}], cameras, and, when a BDDL is embedded, its
// objects, fixtures and objects of interest (or `bddl_error` when it does not parse).
nlohmann::json DescribeSource(const SourceFile& source);

// Natural order of names: digit runs compare by value ("demo_2" < "demo_10").
bool NaturalLess(const std::string& a, const std::string& b);

}  // namespace giftprep::replay

// Source kind `robocasa_lerobot`: RoboCasa365 datasets, LeRobot v2.1 folders with RoboCasa's
// simulator extras:
//   <dataset>/meta/info.json                  fps, data_path / video_path templates, features
//   <dataset>/data/chunk-000/episode_000000.parquet      `action` (and proprioception)
//   <dataset>/videos/chunk-000/observation.images.<camera>/episode_000000.mp4
//   <dataset>/extras/dataset_meta.json        the recording's env_args and versions
//   <dataset>/extras/episode_000000/{ep_meta.json, model.xml.gz, states.npz}
// Replay reads the extras (the recorded model, the states [T, 1 + nq + nv], the episode's
// metadata) and the parquet's actions; the videos are the stored images of the PSNR check
// (frame t shows states[t], upright).
//
// Decisions:
// - A dataset is a folder holding meta/info.json and extras/; the source path may be one, or a
//   folder above many (RoboCasa's <task>/<date>/lerobot tree), searched at most 8 levels deep.
// - Episodes are the extras/episode_NNNNNN folders (what replay needs), in index order; the
//   episode id is "<source>/<dataset path below the source path, without a last `lerobot`
//   component>/episode_NNNNNN" ("<source>/<folder name>/…" when the source path is the dataset).
// - The episode's source file is its states.npz; the other files it reads are its extra inputs,
//   so that editing any of them reruns replay.
// - codebase_version must be v2.x: LeRobot v3.0 folders pack many episodes per file and carry no
//   RoboCasa extras.
#pragma once

#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <vector>

#include "pipeline/registry.h"
#include "pipeline/status.h"
#include "stages/replay/hdf5_source.h"

namespace giftprep::replay {

std::unique_ptr<SourceAdapter> MakeRoboCasaLeRobotSourceAdapter();

// The episode `episode` (an EpisodeRef of this kind) with its states, actions, model, ep_meta
// and the video frames of the cameras `stored_images` asks for.
[[nodiscard]] StatusOr<DemoRecord> ReadRoboCasaEpisode(const EpisodeRef& episode,
                                                       const StoredImageRequest& stored_images);

// The files an episode's replay reads besides its states.npz (ep_meta.json, model.xml.gz,
// info.json, the parquet, and the videos that exist).
std::vector<std::filesystem::path> RoboCasaEpisodeInputs(const EpisodeRef& episode);

// What `giftprep inspect <dataset folder>` shows: episodes (index, frames), fps, cameras, robot,
// and the first episode's instruction, objects and fixtures.
[[nodiscard]] StatusOr<nlohmann::json> DescribeRoboCasaDataset(const std::filesystem::path& dir);

// Whether `dir` is a RoboCasa365 dataset folder (meta/info.json and extras/).
bool IsRoboCasaDataset(const std::filesystem::path& dir);

}  // namespace giftprep::replay

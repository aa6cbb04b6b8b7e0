// Real-robot path, part 1: the `rgbd_episode` source kind and the `ingest` stage. Every
// RGB-D episode folder (schemas/rgbd_episode) under a source's path is one episode, id
// "<source>/<folder relative to the source path>". Ingest reads the folder into the same episode
// artifact replay writes (schemas/episode: episode.json, frames.safetensors, views.safetensors),
// so goal_masks, affordance, teacher_features and the cache treat both alike. What a simulator
// knows and a recording does not is marked: world_from_entity is NaN until object_poses fills it
// (`poses_from: "object_poses"`), contacts are unknown (zero, `contacts_known: false`).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>

#include "pipeline/registry.h"
#include "pipeline/stage.h"

namespace giftprep::ingest {

// 2: episode.json version 2 (the typed EpisodeDoc).
inline constexpr int kIngestCodeVersion = 2;

std::unique_ptr<SourceAdapter> MakeRgbdSourceAdapter();
std::unique_ptr<Stage> MakeIngestStage();

}  // namespace giftprep::ingest

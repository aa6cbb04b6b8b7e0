// Steps of the replay stage that need no simulator: which cameras to render, which geom groups
// to draw, and the stored-image check's summary. Pure functions of plain inputs, so they are
// unit-tested directly; the stage feeds them what it read from the source and the model.
#pragma once

#include <array>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "pipeline/status.h"
#include "stages/replay/hdf5_source.h"

namespace giftprep::replay {

inline constexpr double kPsnrCapDb = 100.0;  // identical images: PSNR is infinite

// A rendered camera and the source's stored images of it, if any.
struct ViewLayout {
  std::string camera;
  std::string stored_key;  // obs dataset of the source's stored images, "" when none
};

// The cameras to render: the source entry's `cameras`, else replay.cameras, else those whose
// images the source stores (LIBERO's stored `eye_in_hand` is the model's `robot0_eye_in_hand`),
// else agentview. Each is paired with the source's stored images of it. `source_field` names the
// source entry and `label` the demo in errors.
[[nodiscard]] StatusOr<std::vector<ViewLayout>> ResolveViews(
    const std::vector<std::string>& model_cameras, const SourceFile& source,
    const std::vector<std::string>& source_cameras, const std::string& source_field,
    const std::vector<std::string>& replay_cameras, const std::string& label);

// Geom groups 0..5 to draw: `configured` (replay.geom_groups) when given; else robosuite's
// rule: a model with visual-only geoms in group 1 hides group 0 (its collision geoms), groups
// 1 and 2 are drawn.
std::array<bool, 6> GeomGroupsToDraw(const std::vector<int>& configured,
                                     bool has_visual_only_group1);

// The stored-image check of each camera. `psnr[o]` is [T, V]: PSNR of frame t (the render of
// states[r], r = frame_index[t]) against stored image r - o (NaN where nothing was compared):
// offset 1 is a source whose stored image k shows states[k+1], recorded after action k was
// stepped, as LIBERO's create_dataset.py records its obs. The offset with the higher mean wins
// per camera; `stored_image_shows` says it in words.
struct ImageCheck {
  nlohmann::json per_camera = nlohmann::json::object();  // camera name -> summary
  std::vector<float> psnr_best;                          // [T, V] at the chosen offset
};
ImageCheck SummarizeImageCheck(const std::array<std::vector<float>, 2>& psnr, size_t T,
                               const std::vector<ViewLayout>& views,
                               const std::vector<std::string>& stored_notes,
                               bool compare_stored_images);

// 10 log10(255^2 / MSE) of two equally sized byte arrays, capped at kPsnrCapDb.
double Psnr(const uint8_t* a, const uint8_t* b, size_t n);

}  // namespace giftprep::replay

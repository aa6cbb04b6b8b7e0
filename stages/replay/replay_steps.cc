#include "stages/replay/replay_steps.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace giftprep::replay {

using nlohmann::json;

namespace {

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const auto& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

bool Contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

// The model's camera showing a stored camera's images, or "".
std::string StoredCameraName(const std::vector<std::string>& model_cameras,
                             const std::string& stored) {
  if (Contains(model_cameras, stored)) return stored;
  if (Contains(model_cameras, "robot0_" + stored)) return "robot0_" + stored;  // LIBERO
  return "";
}

}  // namespace

StatusOr<std::vector<ViewLayout>> ResolveViews(const std::vector<std::string>& model_cameras,
                                               const SourceFile& source,
                                               const std::vector<std::string>& source_cameras,
                                               const std::string& source_field,
                                               const std::vector<std::string>& replay_cameras,
                                               const std::string& label) {
  std::vector<std::string> cameras = source_cameras;
  std::string cameras_field = source_field + ".cameras";
  if (cameras.empty()) {
    cameras = replay_cameras;
    cameras_field = "replay.cameras";
  }
  if (cameras.empty()) {
    for (const auto& c : source.cameras) {
      const std::string name = StoredCameraName(model_cameras, c);
      if (!name.empty()) cameras.push_back(name);
    }
    if (cameras.empty() && Contains(model_cameras, "agentview")) cameras.emplace_back("agentview");
    if (cameras.empty()) return InvalidInput(label + ": no camera to render: set replay.cameras");
  }
  std::vector<ViewLayout> views;
  for (const auto& c : cameras) {
    if (!Contains(model_cameras, c)) {
      return InvalidConfig(cameras_field + ": camera '" + c + "' is not in the model of " + label +
                           " (it has: " + Join(model_cameras) + ")");
    }
    ViewLayout v{c, ""};
    for (size_t k = 0; k < source.cameras.size(); ++k) {
      if (StoredCameraName(model_cameras, source.cameras[k]) == c) {
        v.stored_key = source.camera_obs_keys[k];
      }
    }
    views.push_back(v);
  }
  return views;
}

std::array<bool, 6> GeomGroupsToDraw(const std::vector<int>& configured,
                                     bool has_visual_only_group1) {
  if (configured.empty()) return {!has_visual_only_group1, true, true, false, false, false};
  std::array<bool, 6> groups{};
  for (int g : configured) groups[static_cast<size_t>(g)] = true;
  return groups;
}

ImageCheck SummarizeImageCheck(const std::array<std::vector<float>, 2>& psnr, size_t T,
                               const std::vector<ViewLayout>& views,
                               const std::vector<std::string>& stored_notes,
                               bool compare_stored_images) {
  const size_t V = views.size();
  ImageCheck out;
  out.psnr_best.assign(T * V, std::nanf(""));
  for (size_t v = 0; v < V; ++v) {
    json c;
    if (!stored_notes[v].empty()) c["skipped"] = stored_notes[v];
    if (views[v].stored_key.empty()) c["skipped"] = "the source stores no images of this camera";
    if (!compare_stored_images) c["skipped"] = "replay.compare_stored_images is false";
    double mean[2] = {0, 0};
    size_t n[2] = {0, 0};
    for (int o = 0; o < 2; ++o) {
      for (size_t t = 0; t < T; ++t) {
        const float p = psnr[o][t * V + v];
        if (!std::isnan(p)) mean[o] += p, ++n[o];
      }
      if (n[o]) mean[o] /= static_cast<double>(n[o]);
    }
    if (n[0] + n[1] > 0) {
      const int best = (n[1] > 0 && (n[0] == 0 || mean[1] > mean[0])) ? 1 : 0;
      float lo = std::numeric_limits<float>::infinity();
      for (size_t t = 0; t < T; ++t) {
        out.psnr_best[t * V + v] = psnr[best][t * V + v];
        if (!std::isnan(psnr[best][t * V + v])) lo = std::min(lo, psnr[best][t * V + v]);
      }
      c = {{"stored_key", views[v].stored_key},
           {"frame_offset", best},
           {"stored_image_shows", best == 1 ? "states[k+1]" : "states[k]"},
           {"mean_psnr_db", mean[best]},
           {"min_psnr_db", lo},
           {"frames_compared", n[best]},
           {"mean_psnr_db_other_offset", n[1 - best] ? json(mean[1 - best]) : json(nullptr)},
           {"psnr_cap_db", kPsnrCapDb}};
    }
    out.per_camera[views[v].camera] = c;
  }
  return out;
}

double Psnr(const uint8_t* a, const uint8_t* b, size_t n) {
  double se = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(a[i]) - static_cast<double>(b[i]);
    se += d * d;
  }
  if (se == 0) return kPsnrCapDb;
  const double mse = se / static_cast<double>(n);
  return std::min(kPsnrCapDb, 10.0 * std::log10(255.0 * 255.0 / mse));
}

}  // namespace giftprep::replay

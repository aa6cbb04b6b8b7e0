#include "stages/report/thumbnail.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "pipeline/tensor_file.h"

namespace giftprep::report {

namespace {

// Projects the anchor entity's position at the frame into the view and draws a marker there.
// Returns why nothing was drawn ("" when it was).
std::string DrawAnchor(const ThumbnailRequest& r, int W, int H, int scale, cv::Mat& bgr,
                       Thumbnail& out) {
  auto frames = SafetensorsFile::Open(r.frames);
  if (!frames.ok()) return frames.status().message();
  // The pose track the episode's checks use: the artifact's own, or object_poses' estimate.
  auto pose_file = r.poses.empty() || r.poses == r.frames ? StatusOr<SafetensorsFile>(NotFound(""))
                                                          : SafetensorsFile::Open(r.poses);
  const SafetensorsFile& pf = pose_file.ok() ? *pose_file : *frames;
  auto poses = pf.Read<double>("world_from_entity");
  auto cams = frames->Read<double>("cam_from_world");
  auto ks = frames->Read<double>("intrinsics");
  if (!poses.ok() || !cams.ok() || !ks.ok()) return "no world_from_entity / camera to project with";
  const auto& ps = pf.entries().at("world_from_entity").shape;
  const auto& cs = frames->entries().at("cam_from_world").shape;
  const int64_t E = ps.size() == 3 ? ps[1] : 0;
  const int64_t V = cs.size() == 4 ? cs[1] : 0;
  const auto pi = static_cast<size_t>((r.frame * E + r.anchor_entity) * 7);
  const auto ci = static_cast<size_t>((r.frame * V + r.view_index) * 12);
  const auto ki = static_cast<size_t>(r.view_index * 9);
  if (r.anchor_entity >= E || r.view_index >= V || pi + 3 > poses->size() ||
      ci + 12 > cams->size() || ki + 9 > ks->size()) {
    return "the pose or camera tensors do not cover this frame";
  }
  const double* x = poses->data() + pi;
  if (!std::isfinite(x[0]) || !std::isfinite(x[1]) || !std::isfinite(x[2])) {
    return "its pose is unknown at this frame";
  }
  const double* m = cams->data() + ci;  // [R | t], row-major
  const double* k = ks->data() + ki;
  double c[3];
  for (int i = 0; i < 3; ++i)
    c[i] = m[i * 4] * x[0] + m[i * 4 + 1] * x[1] + m[i * 4 + 2] * x[2] + m[i * 4 + 3];
  if (!(c[2] > 1e-6)) return "it is behind the camera";
  // u = fx x/z + cx, in coordinates whose pixel centres sit at +pixel_centre.
  const double u = k[0] * c[0] / c[2] + k[2] - r.pixel_centre;
  const double v = k[4] * c[1] / c[2] + k[5] - r.pixel_centre;
  if (!(u >= -0.5 && u < W - 0.5 && v >= -0.5 && v < H - 0.5)) return "it is outside this view";
  // Pixel (u, v) covers [u - 0.5, u + 0.5) at native size.
  const cv::Point p(static_cast<int>(std::lround((u + 0.5) * scale - 0.5)),
                    static_cast<int>(std::lround((v + 0.5) * scale - 0.5)));
  const int s = std::max(4, W * scale / 40);
  const cv::Scalar magenta(255, 0, 255);
  cv::circle(bgr, p, s + 1, cv::Scalar(0, 0, 0), 2, cv::LINE_AA);
  cv::circle(bgr, p, s, magenta, 1, cv::LINE_AA);
  cv::line(bgr, {p.x - 2 * s, p.y}, {p.x - s, p.y}, magenta, 1);
  cv::line(bgr, {p.x + s, p.y}, {p.x + 2 * s, p.y}, magenta, 1);
  cv::line(bgr, {p.x, p.y - 2 * s}, {p.x, p.y - s}, magenta, 1);
  cv::line(bgr, {p.x, p.y + s}, {p.x, p.y + 2 * s}, magenta, 1);
  out.anchor_drawn = true;
  out.anchor_u = u;
  out.anchor_v = v;
  return "";
}

}  // namespace

StatusOr<Thumbnail> RenderThumbnail(const ThumbnailRequest& r) {
  GP_ASSIGN_OR_RETURN(SafetensorsFile views, SafetensorsFile::Open(r.views));
  const std::string rgb_name = r.camera + "/rgb";
  if (!views.Has(rgb_name)) return NotFound(r.views.string() + ": no tensor '" + rgb_name + "'");
  const auto& shape = views.entries().at(rgb_name).shape;
  if (shape.size() != 4 || shape[3] != 3 || r.frame < 0 || r.frame >= shape[0]) {
    return InvalidInput(r.views.string() + ": '" + rgb_name + "' has shape " + ShapeString(shape) +
                        ", frame " + std::to_string(r.frame) + " is not in it");
  }
  const int H = static_cast<int>(shape[1]), W = static_cast<int>(shape[2]);
  GP_ASSIGN_OR_RETURN(auto rgb, views.Bytes(rgb_name, DType::kU8));
  const size_t plane = static_cast<size_t>(H) * static_cast<size_t>(W);
  cv::Mat image(H, W, CV_8UC3,
                const_cast<std::byte*>(rgb.data() + static_cast<size_t>(r.frame) * plane * 3));
  cv::Mat bgr;
  cv::cvtColor(image, bgr, cv::COLOR_RGB2BGR);

  // Small renders are enlarged (nearest neighbour) so the outline and the anchor marker stay
  // legible; they compress to a few kB either way.
  const int scale = std::max(1, (256 + std::max(H, W) - 1) / std::max(H, W));
  if (scale > 1) {
    cv::resize(bgr, bgr, cv::Size(W * scale, H * scale), 0, 0, cv::INTER_NEAREST);
  }

  if (!r.goal_masks.empty()) {
    GP_ASSIGN_OR_RETURN(SafetensorsFile goal, SafetensorsFile::Open(r.goal_masks));
    auto full = goal.Bytes(r.camera + "/full", DType::kU8, {-1, H, W});
    if (full.ok() && r.frame < static_cast<int64_t>(full->size() / plane)) {
      cv::Mat mask(H, W, CV_8UC1,
                   const_cast<std::byte*>(full->data() + static_cast<size_t>(r.frame) * plane));
      cv::Mat on = mask != 0;
      if (scale > 1) cv::resize(on, on, bgr.size(), 0, 0, cv::INTER_NEAREST);
      // Tint the goal pixels green, then outline them so a small mask stays visible.
      cv::Mat tinted = bgr.clone();
      tinted.setTo(cv::Scalar(60, 220, 60), on);
      cv::addWeighted(bgr, 0.45, tinted, 0.55, 0, tinted);
      tinted.copyTo(bgr, on);
      std::vector<std::vector<cv::Point>> contours;
      cv::findContours(on, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
      cv::drawContours(bgr, contours, -1, cv::Scalar(0, 255, 0), 1, cv::LINE_8);
    }
  }

  Thumbnail out;
  if (r.anchor_entity >= 0) {
    out.anchor_note = DrawAnchor(r, W, H, scale, bgr, out);
  }
  std::vector<uchar> png;
  if (!cv::imencode(".png", bgr, png, {cv::IMWRITE_PNG_COMPRESSION, 9})) {
    return Internal("thumbnail of " + r.views.string() + ": PNG encoding failed");
  }
  out.png.assign(png.begin(), png.end());
  out.width = bgr.cols;
  out.height = bgr.rows;
  return out;
}

std::string Base64(std::string_view in) {
  static constexpr char kAlphabet[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const uint32_t n = (static_cast<uint8_t>(in[i]) << 16) |
                       (static_cast<uint8_t>(in[i + 1]) << 8) | static_cast<uint8_t>(in[i + 2]);
    out += kAlphabet[(n >> 18) & 63];
    out += kAlphabet[(n >> 12) & 63];
    out += kAlphabet[(n >> 6) & 63];
    out += kAlphabet[n & 63];
  }
  if (i < in.size()) {
    uint32_t n = static_cast<uint8_t>(in[i]) << 16;
    if (i + 1 < in.size()) n |= static_cast<uint8_t>(in[i + 1]) << 8;
    out += kAlphabet[(n >> 18) & 63];
    out += kAlphabet[(n >> 12) & 63];
    out += i + 1 < in.size() ? kAlphabet[(n >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

}  // namespace giftprep::report

#include "stages/ingest/masks.h"

#include <png.h>

#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <opencv2/imgcodecs.hpp>

#include "pipeline/fs.h"
#include "stages/ingest/folder_paths.h"

namespace giftprep::ingest {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Characters of one count in a COCO RLE string: 7 x 5 bits hold any uint32 run (and its delta).
constexpr int kMaxCocoRleCharsPerCount = 7;

std::string FrameName(int64_t frame, const std::string& ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06lld", static_cast<long long>(frame));
  return buf + ext;
}

struct PngError {
  char message[256] = {};
};

void OnPngError(png_structp png, png_const_charp message) {
  auto* e = static_cast<PngError*>(png_get_error_ptr(png));
  std::snprintf(e->message, sizeof(e->message), "%s", message);
  png_longjmp(png, 1);
}
void OnPngWarning(png_structp, png_const_charp) {}

// The raw 8-bit indices of a palette or greyscale PNG: OpenCV would expand a palette to colours,
// and a mask's pixel is its index, whatever colour the palette gives it.
Status ReadIndexPng(const fs::path& path, int width, int height, std::vector<uint16_t>& out) {
  FILE* file = std::fopen(path.c_str(), "rb");
  if (file == nullptr) return NotFound(path.string() + ": mask file is missing");
  PngError err;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &err, OnPngError, OnPngWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  std::vector<uint8_t> pixels;
  std::vector<png_bytep> rows;
  std::string problem;
  if (png == nullptr || info == nullptr) {
    problem = "cannot allocate a PNG reader";
  } else if (setjmp(png_jmpbuf(png)) != 0) {
    problem = std::string("not a readable PNG: ") + err.message;
  } else {
    png_init_io(png, file);
    png_read_info(png, info);
    const int type = png_get_color_type(png, info);
    const int depth = png_get_bit_depth(png, info);
    const auto w = static_cast<int>(png_get_image_width(png, info));
    const auto h = static_cast<int>(png_get_image_height(png, info));
    if (type != PNG_COLOR_TYPE_PALETTE && type != PNG_COLOR_TYPE_GRAY) {
      problem = "colour type " + std::to_string(type) +
                " is not a palette or greyscale mask (pixel value = object id)";
    } else if (depth > 8) {
      problem = "bit depth " + std::to_string(depth) + " (use the npy format for ids above 255)";
    } else if (w != width || h != height) {
      problem = "size " + std::to_string(w) + "x" + std::to_string(h) +
                " differs from the camera's " + std::to_string(width) + "x" +
                std::to_string(height);
    } else {
      if (depth < 8) png_set_packing(png);  // 1/2/4-bit indices to one byte each
      png_set_interlace_handling(png);
      png_read_update_info(png, info);
      pixels.resize(static_cast<size_t>(w) * static_cast<size_t>(h));
      rows.resize(static_cast<size_t>(h));
      for (int y = 0; y < h; ++y)
        rows[static_cast<size_t>(y)] = pixels.data() + static_cast<size_t>(y) * w;
      png_read_image(png, rows.data());
    }
  }
  png_destroy_read_struct(png ? &png : nullptr, info ? &info : nullptr, nullptr);
  std::fclose(file);
  if (!problem.empty()) return InvalidInput(path.string() + ": " + problem);
  out.assign(pixels.begin(), pixels.end());
  return Status::Ok();
}

class PalettePngReader : public MaskReader {
 public:
  PalettePngReader(fs::path dir, int64_t frames, int w, int h, std::vector<int> known_ids)
      : dir_(std::move(dir)), frames_(frames), w_(w), h_(h), known_(65536, 0) {
    for (int id : known_ids) known_[static_cast<size_t>(id)] = 1;
  }
  Status Read(int64_t frame, std::vector<uint16_t>& ids) override {
    const fs::path p = dir_ / FrameName(frame, ".png");
    GP_RETURN_IF_ERROR(ReadIndexPng(p, w_, h_, ids));
    for (uint16_t v : ids) {
      if (v != 0 && !known_[v]) {
        return InvalidInput(p.string() + ": mask value " + std::to_string(v) +
                            " is not an object id in labels.json / episode.json objects");
      }
    }
    return Status::Ok();
  }
  std::vector<fs::path> Files() const override {
    std::vector<fs::path> f;
    for (int64_t t = 0; t < frames_; ++t) f.push_back(dir_ / FrameName(t, ".png"));
    return f;
  }

 private:
  fs::path dir_;
  int64_t frames_;
  int w_, h_;
  std::vector<uint8_t> known_;
};

class PerObjectPngReader : public MaskReader {
 public:
  PerObjectPngReader(fs::path dir, std::vector<MaskObject> objects, int64_t frames, int w, int h)
      : dir_(std::move(dir)), objects_(std::move(objects)), frames_(frames), w_(w), h_(h) {}
  Status Read(int64_t frame, std::vector<uint16_t>& ids) override {
    ids.assign(static_cast<size_t>(w_) * static_cast<size_t>(h_), 0);
    for (const MaskObject& o : objects_) {
      const fs::path p = dir_ / o.name / FrameName(frame, ".png");
      if (!fs::exists(p)) continue;  // not visible in this frame
      if (!fs::is_regular_file(p)) return InvalidInput(p.string() + ": not a regular file");
      const cv::Mat m = cv::imread(p.string(), cv::IMREAD_GRAYSCALE);
      if (m.empty()) return InvalidInput(p.string() + ": not a readable PNG");
      if (m.cols != w_ || m.rows != h_) {
        return InvalidInput(p.string() + ": size " + std::to_string(m.cols) + "x" +
                            std::to_string(m.rows) + " differs from the camera's " +
                            std::to_string(w_) + "x" + std::to_string(h_));
      }
      for (int y = 0; y < h_; ++y) {
        const uint8_t* row = m.ptr<uint8_t>(y);
        for (int x = 0; x < w_; ++x) {
          if (row[x] == 0) continue;
          uint16_t& id = ids[static_cast<size_t>(y) * w_ + x];
          if (id != 0) ++overlaps_;
          id = static_cast<uint16_t>(o.id);
        }
      }
    }
    return Status::Ok();
  }
  int64_t overlaps() const override { return overlaps_; }
  std::vector<fs::path> Files() const override {
    std::vector<fs::path> f;
    for (const MaskObject& o : objects_) {
      for (int64_t t = 0; t < frames_; ++t) {
        const fs::path p = dir_ / o.name / FrameName(t, ".png");
        if (fs::exists(p)) f.push_back(p);
      }
    }
    return f;
  }

 private:
  fs::path dir_;
  std::vector<MaskObject> objects_;
  int64_t frames_;
  int w_, h_;
  int64_t overlaps_ = 0;
};

class NpyReader : public MaskReader {
 public:
  NpyReader(fs::path dir, int64_t frames, int w, int h, const std::vector<int>& known_ids)
      : dir_(std::move(dir)), frames_(frames), w_(w), h_(h), known_(65536, 0) {
    for (int id : known_ids) known_[static_cast<size_t>(id)] = 1;
  }
  Status Read(int64_t frame, std::vector<uint16_t>& ids) override {
    const fs::path p = dir_ / FrameName(frame, ".npy");
    GP_ASSIGN_OR_RETURN(std::string bytes, ReadFile(p));
    if (bytes.size() < 10 || bytes.compare(0, 6, "\x93NUMPY") != 0) {
      return InvalidInput(p.string() + ": not a .npy file");
    }
    const int major = static_cast<uint8_t>(bytes[6]);
    size_t header_len = 0, start = 0;
    if (major == 1) {
      header_len = static_cast<uint8_t>(bytes[8]) |
                   (static_cast<size_t>(static_cast<uint8_t>(bytes[9])) << 8);
      start = 10;
    } else {
      if (bytes.size() < 12) return InvalidInput(p.string() + ": truncated .npy header");
      header_len = 0;
      for (int i = 0; i < 4; ++i)
        header_len |= static_cast<size_t>(static_cast<uint8_t>(bytes[8 + i])) << (8 * i);
      start = 12;
    }
    if (start + header_len > bytes.size())
      return InvalidInput(p.string() + ": truncated .npy header");
    const std::string header = bytes.substr(start, header_len);
    auto has = [&](const std::string& s) { return header.find(s) != std::string::npos; };
    if (!has("'descr': '<u2'") && !has("'descr': '|u2'")) {
      return InvalidInput(p.string() + ": dtype must be uint16 ('<u2'), header " + header);
    }
    if (has("'fortran_order': True"))
      return InvalidInput(p.string() + ": fortran_order arrays are not accepted");
    const std::string shape = "(" + std::to_string(h_) + ", " + std::to_string(w_) + ")";
    if (!has("'shape': " + shape)) {
      return InvalidInput(p.string() + ": shape must be " + shape + " (height, width), header " +
                          header);
    }
    const size_t pixels = static_cast<size_t>(w_) * static_cast<size_t>(h_);
    if (bytes.size() - start - header_len != pixels * 2) {
      return InvalidInput(p.string() + ": " + std::to_string(bytes.size() - start - header_len) +
                          " data bytes, expected " + std::to_string(pixels * 2));
    }
    ids.resize(pixels);
    std::memcpy(ids.data(), bytes.data() + start + header_len, pixels * 2);
    // An id no object carries would otherwise pass as a real object or as background.
    for (uint16_t v : ids) {
      if (v != 0 && !known_[v]) {
        return InvalidInput(p.string() + ": mask value " + std::to_string(v) +
                            " is not an object id in episode.json objects");
      }
    }
    return Status::Ok();
  }
  std::vector<fs::path> Files() const override {
    std::vector<fs::path> f;
    for (int64_t t = 0; t < frames_; ++t) f.push_back(dir_ / FrameName(t, ".npy"));
    return f;
  }

 private:
  fs::path dir_;
  int64_t frames_;
  int w_, h_;
  std::vector<uint8_t> known_;
};

class CocoRleReader : public MaskReader {
 public:
  CocoRleReader(fs::path file, std::map<int64_t, json> frames, int w, int h,
                const std::vector<int>& known_ids)
      : file_(std::move(file)), frames_(std::move(frames)), w_(w), h_(h), known_(65536, 0) {
    for (int id : known_ids) known_[static_cast<size_t>(id)] = 1;
  }
  Status Read(int64_t frame, std::vector<uint16_t>& ids) override {
    const size_t pixels = static_cast<size_t>(w_) * static_cast<size_t>(h_);
    ids.assign(pixels, 0);
    auto it = frames_.find(frame);
    if (it == frames_.end()) return Status::Ok();  // nothing visible in this frame
    const std::string where = file_.string() + ": frame " + std::to_string(frame);
    for (const json& o : it->second.value("objects", json::array())) {
      if (!o.is_object() || !o.contains("id") || !o["id"].is_number_integer() ||
          !o.contains("segmentation") || !o["segmentation"].is_object()) {
        return InvalidInput(where + ": an object entry needs an integer id and a segmentation");
      }
      // An id above 65535 would wrap onto another object; one no object carries would pass.
      const int64_t raw_id = o["id"].get<int64_t>();
      if (raw_id < 1 || raw_id > 65535 || !known_[static_cast<size_t>(raw_id)]) {
        return InvalidInput(where + ": id " + std::to_string(raw_id) +
                            " is not an object id in episode.json objects");
      }
      const json& seg = o["segmentation"];
      const json size = seg.value("size", json::array());
      if (size != json({h_, w_})) {
        return InvalidInput(where + " object " + o["id"].dump() + ": segmentation.size " +
                            size.dump() + " is not [" + std::to_string(h_) + ", " +
                            std::to_string(w_) + "]");
      }
      std::vector<uint32_t> counts;
      if (!seg.contains("counts")) {
        return InvalidInput(where + ": segmentation.counts is missing");
      } else if (seg["counts"].is_string()) {
        auto decoded = DecodeCocoRleString(seg["counts"].get<std::string>());
        if (!decoded.ok()) return decoded.status().WithContext(where);
        counts = std::move(*decoded);
      } else if (seg["counts"].is_array()) {
        for (const json& c : seg["counts"]) {
          if (!c.is_number_unsigned() || c.get<uint64_t>() > std::numeric_limits<uint32_t>::max()) {
            return InvalidInput(where + ": segmentation.counts must hold run lengths >= 0");
          }
          counts.push_back(c.get<uint32_t>());
        }
      } else {
        return InvalidInput(where + ": segmentation.counts must be a string or a list");
      }
      // Column-major runs, starting with background.
      size_t pos = 0;
      bool on = false;
      const auto id = static_cast<uint16_t>(raw_id);
      for (uint32_t run : counts) {
        if (pos + run > pixels)
          return InvalidInput(where + ": RLE runs exceed " + std::to_string(pixels) + " pixels");
        if (on) {
          for (size_t k = pos; k < pos + run; ++k) {
            const size_t x = k / static_cast<size_t>(h_), y = k % static_cast<size_t>(h_);
            ids[y * static_cast<size_t>(w_) + x] = id;
          }
        }
        pos += run;
        on = !on;
      }
      if (pos != pixels) {
        return InvalidInput(where + ": RLE runs cover " + std::to_string(pos) + " of " +
                            std::to_string(pixels) + " pixels");
      }
    }
    return Status::Ok();
  }
  std::vector<fs::path> Files() const override { return {file_}; }

 private:
  fs::path file_;
  std::map<int64_t, json> frames_;
  int w_, h_;
  std::vector<uint8_t> known_;
};

}  // namespace

StatusOr<std::vector<uint32_t>> DecodeCocoRleString(const std::string& s) {
  // pycocotools rleFrString: 5 bits per char (+48), 0x20 = more, sign from 0x10 of the last;
  // from the third count on, values are deltas against the count two back.
  std::vector<int64_t> counts;
  size_t p = 0;
  while (p < s.size()) {
    int64_t x = 0;
    int k = 0;
    bool more = true;
    while (more) {
      if (p >= s.size()) return InvalidInput("COCO RLE string ends inside a count");
      // A run is below 2^32 (a uint32 in pycocotools), so its delta needs at most 7 characters of
      // 5 bits; more is corruption, and would shift past the 64 bits of `x`.
      if (k == kMaxCocoRleCharsPerCount) {
        return InvalidInput("COCO RLE string has a count of more than " +
                            std::to_string(kMaxCocoRleCharsPerCount) + " characters at offset " +
                            std::to_string(p));
      }
      const int c = static_cast<int>(s[p]) - 48;
      if (c < 0 || c > 63) return InvalidInput("COCO RLE string has a character outside '0'..'o'");
      x |= static_cast<int64_t>(c & 0x1f) << (5 * k);
      more = (c & 0x20) != 0;
      ++p;
      ++k;
      if (!more && (c & 0x10)) x |= -(int64_t{1} << (5 * k));
    }
    if (counts.size() > 2) x += counts[counts.size() - 2];
    counts.push_back(x);
  }
  std::vector<uint32_t> out;
  for (int64_t c : counts) {
    if (c < 0) return InvalidInput("COCO RLE string decodes to a negative run");
    if (c > std::numeric_limits<uint32_t>::max()) {
      return InvalidInput("COCO RLE string decodes to a run of " + std::to_string(c) +
                          ", above 2^32 - 1");
    }
    out.push_back(static_cast<uint32_t>(c));
  }
  return out;
}

StatusOr<std::unique_ptr<MaskReader>> OpenMaskReader(const fs::path& folder, const json& masks,
                                                     const std::vector<MaskObject>& objects,
                                                     int64_t frames, int width, int height,
                                                     const std::string& field) {
  if (!masks.is_object()) {
    return InvalidInput(field + ": expected an object such as {\"format\": \"palette_png\"}, got " +
                        masks.type_name());
  }
  if (masks.contains("format") && !masks["format"].is_string()) {
    return InvalidInput(field + ".format: expected a string, got " + masks["format"].type_name());
  }
  const std::string format = masks.value("format", "palette_png");
  if (masks.contains("dir") && !masks["dir"].is_string()) {
    return InvalidInput(field + ".dir: expected a string");
  }
  GP_ASSIGN_OR_RETURN(const fs::path dir,
                      PathInFolder(folder, masks.value("dir", "masks"), field + ".dir"));
  std::vector<int> ids;
  for (const MaskObject& o : objects) ids.push_back(o.id);
  if (format == "palette_png") {
    if (masks.contains("labels")) {
      if (!masks["labels"].is_string()) return InvalidInput(field + ".labels: expected a string");
      GP_ASSIGN_OR_RETURN(
          const fs::path labels_path,
          FileInFolder(folder, masks["labels"].get<std::string>(), field + ".labels"));
      GP_ASSIGN_OR_RETURN(std::string text, ReadFile(labels_path));
      const json labels = json::parse(text, nullptr, false);
      if (labels.is_discarded() || !labels.contains("labels") || !labels["labels"].is_object()) {
        return InvalidInput(labels_path.string() + ": labels: expected an object id -> name");
      }
      for (const auto& [key, name] : labels["labels"].items()) {
        bool listed = false;
        for (const MaskObject& o : objects) listed |= std::to_string(o.id) == key && name == o.name;
        if (!listed) {
          return InvalidInput(labels_path.string() + ": labels." + key + " = " + name.dump() +
                              " does not match episode.json objects (id and name)");
        }
      }
    }
    auto reader = std::make_unique<PalettePngReader>(dir, frames, width, height, ids);
    for (const fs::path& f : reader->Files()) {
      if (!fs::is_regular_file(f)) {  // a device would hang the reader
        return InvalidInput(field + ": " + f.string() +
                            " is missing: masks must have one file per frame (" +
                            std::to_string(frames) + " frames)");
      }
    }
    std::error_code ec;
    int64_t count = 0;
    for (const auto& e : fs::directory_iterator(dir, ec)) count += e.path().extension() == ".png";
    if (count > frames) {
      return InvalidInput(field + ": " + dir.string() + " holds " + std::to_string(count) +
                          " mask PNGs for " + std::to_string(frames) + " frames (num_frames)");
    }
    return std::unique_ptr<MaskReader>(std::move(reader));
  }
  if (format == "per_object_png") {
    for (const MaskObject& o : objects) {
      // Each object's masks are in a folder of its name.
      GP_RETURN_IF_ERROR(CheckComponentName(o.name, field + ": object name"));
      if (!fs::is_directory(dir / o.name)) {
        return InvalidInput(field + ": " + (dir / o.name).string() +
                            " is missing (per_object_png: one folder per object)");
      }
    }
    return std::unique_ptr<MaskReader>(
        std::make_unique<PerObjectPngReader>(dir, objects, frames, width, height));
  }
  if (format == "npy") {
    auto reader = std::make_unique<NpyReader>(dir, frames, width, height, ids);
    for (const fs::path& f : reader->Files()) {
      if (!fs::is_regular_file(f)) {  // a device would hang the reader
        return InvalidInput(field + ": " + f.string() +
                            " is missing: masks must have one file per frame (" +
                            std::to_string(frames) + " frames)");
      }
    }
    return std::unique_ptr<MaskReader>(std::move(reader));
  }
  if (format == "coco_rle") {
    if (masks.contains("file") && !masks["file"].is_string()) {
      return InvalidInput(field + ".file: expected a string");
    }
    GP_ASSIGN_OR_RETURN(
        const fs::path file,
        FileInFolder(
            folder,
            masks.value("file", (fs::path(masks.value("dir", "masks")) / "masks.json").string()),
            field + ".file"));
    GP_ASSIGN_OR_RETURN(std::string text, ReadFile(file));
    const json doc = json::parse(text, nullptr, false);
    if (doc.is_discarded() || !doc.contains("frames") || !doc["frames"].is_array()) {
      return InvalidInput(file.string() + ": frames: expected a list of {frame, objects}");
    }
    std::map<int64_t, json> by_frame;
    for (const json& f : doc["frames"]) {
      if (!f.contains("frame") || !f["frame"].is_number_integer()) {
        return InvalidInput(file.string() + ": frames[]: every entry needs an integer frame");
      }
      const auto t = f["frame"].get<int64_t>();
      if (t < 0 || t >= frames) {
        return InvalidInput(file.string() + ": frame " + std::to_string(t) + " is outside 0.." +
                            std::to_string(frames - 1) + " (num_frames " + std::to_string(frames) +
                            ")");
      }
      by_frame[t] = f;
    }
    return std::unique_ptr<MaskReader>(
        std::make_unique<CocoRleReader>(file, std::move(by_frame), width, height, ids));
  }
  return InvalidInput(field + ".format: '" + format +
                      "' is not one of palette_png, per_object_png, coco_rle, npy");
}

}  // namespace giftprep::ingest

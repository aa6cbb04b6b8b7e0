#include "samples/rgbd/indexed_png.h"

#include <zlib.h>

#include <cstdlib>
#include <cstring>

namespace giftprep::samples {
namespace {

constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};

void PutU32(std::string& s, uint32_t v) {
  s.push_back(static_cast<char>(v >> 24));
  s.push_back(static_cast<char>(v >> 16));
  s.push_back(static_cast<char>(v >> 8));
  s.push_back(static_cast<char>(v));
}

uint32_t GetU32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | p[3];
}

void PutChunk(std::string& out, const char type[5], const std::string& data) {
  PutU32(out, static_cast<uint32_t>(data.size()));
  std::string body(type, 4);
  body += data;
  uLong crc =
      crc32(0L, reinterpret_cast<const Bytef*>(body.data()), static_cast<uInt>(body.size()));
  out += body;
  PutU32(out, static_cast<uint32_t>(crc));
}

}  // namespace

Palette DavisPalette() {
  Palette p(256);
  for (int i = 0; i < 256; ++i) {
    int r = 0, g = 0, b = 0, c = i;
    for (int j = 0; j < 8; ++j) {
      r |= ((c >> 0) & 1) << (7 - j);
      g |= ((c >> 1) & 1) << (7 - j);
      b |= ((c >> 2) & 1) << (7 - j);
      c >>= 3;
    }
    p[i] = {static_cast<uint8_t>(r), static_cast<uint8_t>(g), static_cast<uint8_t>(b)};
  }
  return p;
}

StatusOr<std::string> EncodeIndexedPng(const IndexedImage& im) {
  if (im.width <= 0 || im.height <= 0)
    return InvalidInput("indexed png: size " + std::to_string(im.width) + "x" +
                        std::to_string(im.height) + " must be positive");
  const size_t w = static_cast<size_t>(im.width), h = static_cast<size_t>(im.height);
  if (im.indices.size() != w * h)
    return InvalidInput("indexed png: " + std::to_string(im.indices.size()) +
                        " indices, expected " + std::to_string(w * h));
  if (im.palette.empty() || im.palette.size() > 256)
    return InvalidInput("indexed png: palette has " + std::to_string(im.palette.size()) +
                        " entries, must be 1..256");
  for (uint8_t v : im.indices) {
    if (v >= im.palette.size())
      return InvalidInput("indexed png: index " + std::to_string(v) + " has no palette entry");
  }
  std::string out(reinterpret_cast<const char*>(kSignature), 8);
  std::string ihdr;
  PutU32(ihdr, static_cast<uint32_t>(w));
  PutU32(ihdr, static_cast<uint32_t>(h));
  ihdr +=
      std::string{8, 3, 0, 0, 0};  // bit depth 8, colour type 3, deflate, filter 0, no interlace
  PutChunk(out, "IHDR", ihdr);
  std::string plte;
  for (const auto& c : im.palette) plte.append(reinterpret_cast<const char*>(c.data()), 3);
  PutChunk(out, "PLTE", plte);

  std::string raw;
  raw.reserve(h * (w + 1));
  for (size_t y = 0; y < h; ++y) {
    raw.push_back(0);  // filter type None
    raw.append(reinterpret_cast<const char*>(im.indices.data() + y * w), w);
  }
  uLongf zlen = compressBound(static_cast<uLong>(raw.size()));
  std::string z(zlen, '\0');
  if (compress2(reinterpret_cast<Bytef*>(z.data()), &zlen,
                reinterpret_cast<const Bytef*>(raw.data()), static_cast<uLong>(raw.size()),
                6) != Z_OK)
    return Internal("indexed png: zlib compress failed");
  z.resize(zlen);
  PutChunk(out, "IDAT", z);
  PutChunk(out, "IEND", "");
  return out;
}

StatusOr<IndexedImage> DecodeIndexedPng(std::string_view bytes, const std::string& what) {
  auto bad = [&](const std::string& m) { return InvalidInput(what + ": " + m); };
  if (bytes.size() < 8 || std::memcmp(bytes.data(), kSignature, 8) != 0)
    return bad("not a PNG file (bad signature)");
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  size_t pos = 8;
  IndexedImage im;
  int color_type = -1;
  std::string idat;
  bool seen_end = false;
  while (pos + 12 <= bytes.size()) {
    const uint32_t len = GetU32(p + pos);
    if (pos + 12 + static_cast<size_t>(len) > bytes.size()) return bad("truncated chunk");
    const std::string type(bytes.data() + pos + 4, 4);
    const unsigned char* data = p + pos + 8;
    const uLong crc = crc32(0L, p + pos + 4, len + 4);
    if (crc != GetU32(data + len)) return bad("CRC mismatch in chunk " + type);
    if (type == "IHDR") {
      if (len != 13) return bad("IHDR length " + std::to_string(len));
      im.width = static_cast<int>(GetU32(data));
      im.height = static_cast<int>(GetU32(data + 4));
      const int depth = data[8];
      color_type = data[9];
      if (depth != 8) return bad("bit depth " + std::to_string(depth) + " (need 8)");
      if (color_type != 3 && color_type != 0)
        return bad("PNG colour type " + std::to_string(color_type) +
                   " (need 3 = palette or 0 = greyscale)");
      if (data[12] != 0) return bad("interlaced PNG not supported");
    } else if (type == "PLTE") {
      if (len % 3 != 0 || len > 768) return bad("PLTE length " + std::to_string(len));
      for (uint32_t i = 0; i < len; i += 3)
        im.palette.push_back({data[i], data[i + 1], data[i + 2]});
    } else if (type == "IDAT") {
      idat.append(reinterpret_cast<const char*>(data), len);
    } else if (type == "IEND") {
      seen_end = true;
      break;
    }
    pos += 12 + len;
  }
  if (color_type < 0) return bad("missing IHDR");
  if (!seen_end) return bad("missing IEND");
  if (im.width <= 0 || im.height <= 0) return bad("bad image size");
  const size_t w = static_cast<size_t>(im.width), h = static_cast<size_t>(im.height);
  std::string raw(h * (w + 1), '\0');
  uLongf rawlen = static_cast<uLongf>(raw.size());
  if (uncompress(reinterpret_cast<Bytef*>(raw.data()), &rawlen,
                 reinterpret_cast<const Bytef*>(idat.data()),
                 static_cast<uLong>(idat.size())) != Z_OK ||
      rawlen != raw.size())
    return bad("image data does not inflate to " + std::to_string(raw.size()) + " bytes");
  im.indices.assign(w * h, 0);
  std::vector<uint8_t> prev(w, 0), cur(w);
  for (size_t y = 0; y < h; ++y) {
    const auto* row = reinterpret_cast<const uint8_t*>(raw.data() + y * (w + 1));
    const int filter = row[0];
    for (size_t x = 0; x < w; ++x) {
      const int a = x > 0 ? cur[x - 1] : 0, b = prev[x], c = x > 0 ? prev[x - 1] : 0;
      int pred = 0;
      switch (filter) {
        case 0:
          pred = 0;
          break;
        case 1:
          pred = a;
          break;
        case 2:
          pred = b;
          break;
        case 3:
          pred = (a + b) / 2;
          break;
        case 4: {
          const int pp = a + b - c, pa = std::abs(pp - a), pb = std::abs(pp - b),
                    pc = std::abs(pp - c);
          pred = (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c);
          break;
        }
        default:
          return bad("row " + std::to_string(y) + " has unknown filter " + std::to_string(filter));
      }
      cur[x] = static_cast<uint8_t>(row[1 + x] + pred);
    }
    std::memcpy(im.indices.data() + y * w, cur.data(), w);
    std::swap(prev, cur);
  }
  if (color_type == 3 && im.palette.empty()) return bad("palette PNG without PLTE chunk");
  return im;
}

}  // namespace giftprep::samples

#include "samples/rgbd/mesh.h"

#include <cmath>
#include <cstdio>
#include <numbers>
#include <sstream>

#include "pipeline/fs.h"

namespace giftprep::samples {

TriangleMesh BoxMesh(double hx, double hy, double hz) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    m.vertices.push_back({(i & 1) ? hx : -hx, (i & 2) ? hy : -hy, (i & 4) ? hz : -hz});
  }
  // Two triangles per face, wound counter-clockwise seen from outside.
  m.triangles = {{0, 2, 3}, {0, 3, 1},   // -z
                 {4, 5, 7}, {4, 7, 6},   // +z
                 {0, 1, 5}, {0, 5, 4},   // -y
                 {2, 6, 7}, {2, 7, 3},   // +y
                 {0, 4, 6}, {0, 6, 2},   // -x
                 {1, 3, 7}, {1, 7, 5}};  // +x
  return m;
}

TriangleMesh CylinderMesh(double radius, double half_height, int segments) {
  if (segments < 3) segments = 3;
  TriangleMesh m;
  for (int i = 0; i < segments; ++i) {
    const double a = 2.0 * std::numbers::pi * i / segments;
    m.vertices.push_back({radius * std::cos(a), radius * std::sin(a), -half_height});
    m.vertices.push_back({radius * std::cos(a), radius * std::sin(a), half_height});
  }
  const int bottom = 2 * segments, top = 2 * segments + 1;
  m.vertices.push_back({0, 0, -half_height});
  m.vertices.push_back({0, 0, half_height});
  for (int i = 0; i < segments; ++i) {
    const int j = (i + 1) % segments;
    const int b0 = 2 * i, t0 = 2 * i + 1, b1 = 2 * j, t1 = 2 * j + 1;
    m.triangles.push_back({b0, b1, t1});
    m.triangles.push_back({b0, t1, t0});
    m.triangles.push_back({bottom, b1, b0});
    m.triangles.push_back({top, t0, t1});
  }
  return m;
}

Status ValidateMesh(const TriangleMesh& mesh, const std::string& what) {
  if (mesh.vertices.empty() || mesh.triangles.empty())
    return InvalidInput(what + ": mesh needs at least one vertex and one triangle (has " +
                        std::to_string(mesh.vertices.size()) + " vertices, " +
                        std::to_string(mesh.triangles.size()) + " triangles)");
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    for (double c : mesh.vertices[i]) {
      if (!std::isfinite(c))
        return InvalidInput(what + ": vertex " + std::to_string(i) + " is not finite");
    }
  }
  const int nv = static_cast<int>(mesh.vertices.size());
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    for (int c : mesh.triangles[i]) {
      if (c < 0 || c >= nv)
        return InvalidInput(what + ": triangle " + std::to_string(i) + " index " +
                            std::to_string(c) + " outside [0, " + std::to_string(nv) + ")");
    }
  }
  return Status::Ok();
}

std::string ObjMeshText(const TriangleMesh& mesh, const std::string& comment) {
  std::string out = "# giftprep rgbd_episode mesh: object frame, metres\n";
  if (!comment.empty()) {
    std::istringstream lines(comment);
    for (std::string line; std::getline(lines, line);) out += "# " + line + "\n";
  }
  out += "# vertices " + std::to_string(mesh.vertices.size()) + " triangles " +
         std::to_string(mesh.triangles.size()) + "\n";
  char buf[128];
  for (const auto& v : mesh.vertices) {
    std::snprintf(buf, sizeof buf, "v %.9g %.9g %.9g\n", v[0], v[1], v[2]);
    out += buf;
  }
  for (const auto& t : mesh.triangles) {
    std::snprintf(buf, sizeof buf, "f %d %d %d\n", t[0] + 1, t[1] + 1, t[2] + 1);
    out += buf;
  }
  return out;
}

Status WriteObjMesh(const std::filesystem::path& path, const TriangleMesh& mesh,
                    const std::string& comment) {
  GP_RETURN_IF_ERROR(ValidateMesh(mesh, path.string()));
  return WriteFileAtomic(path, ObjMeshText(mesh, comment));
}

StatusOr<TriangleMesh> ReadObjMesh(const std::filesystem::path& path) {
  GP_ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  TriangleMesh mesh;
  std::istringstream in(text);
  int line_no = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_no;
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    const std::string where = path.string() + ":" + std::to_string(line_no);
    if (tag == "v") {
      std::array<double, 3> v{};
      if (!(ls >> v[0] >> v[1] >> v[2])) return InvalidInput(where + ": bad vertex record");
      mesh.vertices.push_back(v);
    } else if (tag == "f") {
      std::vector<int> poly;
      for (std::string tok; ls >> tok;) {
        int i = 0;
        try {
          i = std::stoi(tok.substr(0, tok.find('/')));
        } catch (...) {
          return InvalidInput(where + ": bad face index '" + tok + "'");
        }
        if (i < 0) i = static_cast<int>(mesh.vertices.size()) + 1 + i;
        poly.push_back(i - 1);
      }
      if (poly.size() < 3) return InvalidInput(where + ": face with fewer than 3 vertices");
      for (size_t k = 1; k + 1 < poly.size(); ++k)
        mesh.triangles.push_back({poly[0], poly[k], poly[k + 1]});
    }
  }
  GP_RETURN_IF_ERROR(ValidateMesh(mesh, path.string()));
  return mesh;
}

double SignedVolume(const TriangleMesh& mesh) {
  double v = 0;
  for (const auto& t : mesh.triangles) {
    const auto& a = mesh.vertices[t[0]];
    const auto& b = mesh.vertices[t[1]];
    const auto& c = mesh.vertices[t[2]];
    v += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
          a[2] * (b[0] * c[1] - b[1] * c[0])) /
         6.0;
  }
  return v;
}

}  // namespace giftprep::samples

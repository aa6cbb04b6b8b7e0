// Triangle meshes for the sample objects and their Wavefront OBJ export (rgbd_episode meshes/).
// Vertices are in the object frame, metres; `world_from_object` places them in the world.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace giftprep::samples {

struct TriangleMesh {
  std::vector<std::array<double, 3>> vertices;
  std::vector<std::array<int, 3>> triangles;  // 0-based vertex indices, counter-clockwise seen
                                              // from outside (outward normals)
};

// Axis-aligned box centred at the object origin with the given half extents (metres):
// 8 vertices, 12 triangles.
TriangleMesh BoxMesh(double half_x, double half_y, double half_z);

// Cylinder along the object z axis, centred at the origin, capped: 2 * segments rim vertices
// + 2 cap centres, 4 * segments triangles. segments >= 3.
TriangleMesh CylinderMesh(double radius, double half_height, int segments = 32);

// Signed volume by the divergence theorem (cubic metres): positive iff the triangles wind
// outward.
double SignedVolume(const TriangleMesh& mesh);

// Checks indices are in range and coordinates finite; `what` names the mesh in the error.
[[nodiscard]] Status ValidateMesh(const TriangleMesh& mesh, const std::string& what);

// OBJ text: a comment header, "v x y z" lines (%.9g), "f a b c" lines (1-based).
std::string ObjMeshText(const TriangleMesh& mesh, const std::string& comment = {});

// Validates and writes `path` atomically.
[[nodiscard]] Status WriteObjMesh(const std::filesystem::path& path, const TriangleMesh& mesh,
                                  const std::string& comment = {});

// Minimal OBJ reader (v and f records; polygons are fan-triangulated; "f a/b/c" forms and
// negative indices accepted). For tests and tools; the ingest stage reads meshes with assimp.
[[nodiscard]] StatusOr<TriangleMesh> ReadObjMesh(const std::filesystem::path& path);

}  // namespace giftprep::samples

// Mesh loading (assimp stays inside this file) and area-weighted surface sampling.
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <algorithm>
#include <assimp/Importer.hpp>
#include <cmath>
#include <limits>
#include <random>
#include <system_error>

#include "stages/object_poses/estimator.h"

namespace giftprep::object_poses {
namespace {

void AppendNode(const aiScene& scene, const aiNode& node, const aiMatrix4x4& parent,
                MeshModel& out) {
  const aiMatrix4x4 world = parent * node.mTransformation;
  for (unsigned m = 0; m < node.mNumMeshes; ++m) {
    const aiMesh& mesh = *scene.mMeshes[node.mMeshes[m]];
    const int base = static_cast<int>(out.vertices.size());
    for (unsigned v = 0; v < mesh.mNumVertices; ++v) {
      const aiVector3D p = world * mesh.mVertices[v];
      out.vertices.emplace_back(p.x, p.y, p.z);
    }
    for (unsigned f = 0; f < mesh.mNumFaces; ++f) {
      const aiFace& face = mesh.mFaces[f];
      if (face.mNumIndices != 3) continue;  // points and lines carry no surface
      out.triangles.emplace_back(base + static_cast<int>(face.mIndices[0]),
                                 base + static_cast<int>(face.mIndices[1]),
                                 base + static_cast<int>(face.mIndices[2]));
    }
  }
  for (unsigned c = 0; c < node.mNumChildren; ++c)
    AppendNode(scene, *node.mChildren[c], world, out);
}

// Our own uniform mapping of the 64-bit engine, so samples do not depend on the standard
// library's distribution implementation.
double Uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

}  // namespace

StatusOr<MeshModel> LoadMeshModel(const std::filesystem::path& path) {
  const std::string what = "mesh fails to load: " + path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return NotFound(what + ": no such file");
  Assimp::Importer importer;
  // Triangulate polygons; the scene graph's transforms are applied by AppendNode.
  const aiScene* scene =
      importer.ReadFile(path.string(), aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                           aiProcess_SortByPType | aiProcess_FindDegenerates);
  if (scene == nullptr || scene->mRootNode == nullptr ||
      (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE) != 0) {
    return InvalidInput(what + ": " + importer.GetErrorString());
  }
  MeshModel model;
  model.path = path;
  AppendNode(*scene, *scene->mRootNode, aiMatrix4x4(), model);
  if (model.triangles.empty()) return InvalidInput(what + ": it has no triangles");
  for (const auto& v : model.vertices) {
    if (!v.allFinite()) return InvalidInput(what + ": a vertex is not finite");
  }
  double area = 0;
  for (const auto& t : model.triangles) {
    const Eigen::Vector3f a = model.vertices[t[0]], b = model.vertices[t[1]],
                          c = model.vertices[t[2]];
    area += 0.5 * (b - a).cross(c - a).norm();
  }
  if (!(area > 0)) return InvalidInput(what + ": its triangles have zero area");
  return model;
}

PointCloud SampleMeshSurface(const MeshModel& mesh, double spacing_m, int max_points,
                             uint64_t seed) {
  std::vector<double> cumulative;
  cumulative.reserve(mesh.triangles.size());
  double area = 0;
  for (const auto& t : mesh.triangles) {
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(),
                          b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    area += 0.5 * (b - a).cross(c - a).norm();
    cumulative.push_back(area);
  }
  const double wanted = area / (spacing_m * spacing_m);
  const int count = static_cast<int>(std::clamp(wanted, 200.0, static_cast<double>(max_points)));
  PointCloud cloud;
  cloud.points.reserve(count);
  cloud.normals.reserve(count);
  std::mt19937_64 rng(seed);
  for (int i = 0; i < count; ++i) {
    // Stratified in area (one sample per equal-area slot) so coverage is even at low counts.
    const double target = (i + Uniform01(rng)) / count * area;
    const size_t k = std::min<size_t>(
        std::lower_bound(cumulative.begin(), cumulative.end(), target) - cumulative.begin(),
        cumulative.size() - 1);
    const auto& t = mesh.triangles[k];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(),
                          b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    double u = Uniform01(rng), v = Uniform01(rng);
    if (u + v > 1) {
      u = 1 - u;
      v = 1 - v;
    }
    const Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.squaredNorm() == 0) continue;
    cloud.points.push_back((a + u * (b - a) + v * (c - a)).cast<float>());
    cloud.normals.push_back(n.normalized().cast<float>());
  }
  return cloud;
}

}  // namespace giftprep::object_poses

namespace giftprep::object_poses {

PointCloud KeepExteriorPoints(const PointCloud& cloud, double spacing_m, int directions) {
  if (cloud.points.empty()) return cloud;
  Eigen::AlignedBox3f box;
  for (const auto& p : cloud.points) box.extend(p);
  const Eigen::Vector3f center = box.center();
  const float radius = std::max(0.5f * box.diagonal().norm(), 1e-4f);
  // Cells a bit larger than the sample spacing so a surface seen face-on has no holes; a
  // surface counts as seen when within `tolerance` of the front-most point of its cell.
  const float cell = static_cast<float>(1.5 * spacing_m);
  const float tolerance = static_cast<float>(std::max(0.25 * spacing_m, 0.0005));
  const int cells = std::max(1, static_cast<int>(std::ceil(2 * radius / cell)));
  std::vector<float> depth(static_cast<size_t>(cells) * cells);
  std::vector<uint8_t> seen(cloud.points.size(), 0);
  for (int k = 0; k < directions; ++k) {
    // Fibonacci sphere of viewing directions.
    const double z = 1 - (2.0 * k + 1) / directions;
    const double r = std::sqrt(std::max(0.0, 1 - z * z));
    const double phi = k * 2.399963229728653;  // golden angle
    const Eigen::Vector3f d(static_cast<float>(r * std::cos(phi)),
                            static_cast<float>(r * std::sin(phi)), static_cast<float>(z));
    const Eigen::Vector3f u = d.unitOrthogonal(), v = d.cross(u);
    std::fill(depth.begin(), depth.end(), std::numeric_limits<float>::infinity());
    const auto cell_of = [&](const Eigen::Vector3f& p) {
      const Eigen::Vector3f q = p - center;
      const int a = std::clamp(static_cast<int>((q.dot(u) + radius) / cell), 0, cells - 1);
      const int b = std::clamp(static_cast<int>((q.dot(v) + radius) / cell), 0, cells - 1);
      return static_cast<size_t>(a) * cells + b;
    };
    for (size_t i = 0; i < cloud.points.size(); ++i) {
      if (cloud.normals[i].dot(d) >= 0) continue;  // faces away from this viewer
      float& zb = depth[cell_of(cloud.points[i])];
      zb = std::min(zb, (cloud.points[i] - center).dot(d));
    }
    for (size_t i = 0; i < cloud.points.size(); ++i) {
      if (seen[i] || cloud.normals[i].dot(d) >= 0) continue;
      if ((cloud.points[i] - center).dot(d) <= depth[cell_of(cloud.points[i])] + tolerance)
        seen[i] = 1;
    }
  }
  PointCloud out;
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    if (!seen[i]) continue;
    out.points.push_back(cloud.points[i]);
    out.normals.push_back(cloud.normals[i]);
  }
  return out;
}

PointCloud BuildModelCloud(const MeshModel& mesh, const EstimatorOptions::Model& options) {
  // Dense samples, the exterior ones kept, then an even stride down to the cap.
  const PointCloud dense = SampleMeshSurface(mesh, options.sample_spacing_m,
                                             4 * options.max_sample_points, options.seed);
  double area = 0;
  for (const auto& t : mesh.triangles) {
    area += 0.5 * (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                      .cast<double>()
                      .cross((mesh.vertices[t[2]] - mesh.vertices[t[0]]).cast<double>())
                      .norm();
  }
  const double spacing = std::sqrt(area / std::max<size_t>(1, dense.points.size()));
  PointCloud exterior = KeepExteriorPoints(dense, spacing, 64);
  if (static_cast<int>(exterior.points.size()) <= options.max_sample_points) return exterior;
  PointCloud out;
  const double stride = static_cast<double>(exterior.points.size()) / options.max_sample_points;
  for (int k = 0; k < options.max_sample_points; ++k) {
    const size_t i = static_cast<size_t>(k * stride);
    out.points.push_back(exterior.points[i]);
    out.normals.push_back(exterior.normals[i]);
  }
  return out;
}

}  // namespace giftprep::object_poses

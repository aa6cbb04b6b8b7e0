// OBJ export of the sample objects' meshes: counts round-trip, winding is outward.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <numbers>

#include "pipeline/fs.h"
#include "samples/rgbd/mesh.h"

namespace giftprep::samples {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  fs::path p =
      fs::temp_directory_path() / ("giftprep_rgbd_mesh_" + std::to_string(getpid()) + "_" + name);
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

TEST(RgbdMesh, BoxAndCylinderShapes) {
  const TriangleMesh box = BoxMesh(0.02, 0.03, 0.04);
  EXPECT_EQ(box.vertices.size(), 8u);
  EXPECT_EQ(box.triangles.size(), 12u);
  EXPECT_NEAR(SignedVolume(box), 0.04 * 0.06 * 0.08, 1e-12);
  const TriangleMesh cyl = CylinderMesh(0.01, 0.05, 64);
  EXPECT_EQ(cyl.vertices.size(), 2u * 64 + 2);
  EXPECT_EQ(cyl.triangles.size(), 4u * 64);
  // Inscribed 64-gon prism: area 0.5 n r^2 sin(2 pi / n) times height.
  const double area = 0.5 * 64 * 0.01 * 0.01 * std::sin(2 * std::numbers::pi / 64);
  EXPECT_NEAR(SignedVolume(cyl), area * 0.1, 1e-12);
}

TEST(RgbdMesh, ObjRoundTripsCountsAndCoordinates) {
  const fs::path dir = TempDir("roundtrip");
  for (const TriangleMesh& m : {BoxMesh(0.02, 0.03, 0.04), CylinderMesh(0.015, 0.06, 24)}) {
    const fs::path p = dir / "m.obj";
    ASSERT_TRUE(WriteObjMesh(p, m, "test mesh").ok());
    auto back = ReadObjMesh(p);
    ASSERT_TRUE(back.ok()) << back.status().message();
    ASSERT_EQ(back->vertices.size(), m.vertices.size());
    ASSERT_EQ(back->triangles.size(), m.triangles.size());
    EXPECT_EQ(back->triangles, m.triangles);
    for (size_t i = 0; i < m.vertices.size(); ++i)
      for (int k = 0; k < 3; ++k) EXPECT_NEAR(back->vertices[i][k], m.vertices[i][k], 1e-9);
    // Plain OBJ: one "v" line per vertex, one "f" line per triangle, 1-based indices.
    auto text = ReadFile(p);
    ASSERT_TRUE(text.ok());
    size_t v = 0, f = 0;
    for (size_t pos = 0; pos < text->size();) {
      const size_t end = text->find('\n', pos);
      const std::string line = text->substr(pos, end - pos);
      v += line.rfind("v ", 0) == 0;
      f += line.rfind("f ", 0) == 0;
      if (line.rfind("f ", 0) == 0) {
        EXPECT_EQ(line.find(" 0"), std::string::npos) << line;
      }
      pos = end == std::string::npos ? text->size() : end + 1;
    }
    EXPECT_EQ(v, m.vertices.size());
    EXPECT_EQ(f, m.triangles.size());
  }
  fs::remove_all(dir);
}

TEST(RgbdMesh, BadMeshIsRejectedAndNotWritten) {
  const fs::path dir = TempDir("bad");
  TriangleMesh m = BoxMesh(1, 1, 1);
  m.triangles.push_back({0, 1, 8});
  Status s = WriteObjMesh(dir / "bad.obj", m);
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_NE(s.message().find("triangle 12 index 8 outside [0, 8)"), std::string::npos)
      << s.message();
  EXPECT_FALSE(fs::exists(dir / "bad.obj"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace giftprep::samples

#include "stages/replay/model_loader.h"

#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;

constexpr double kPi = 3.14159265358979323846;

fs::path LiftDir() {
  const char* src = std::getenv("GIFTPREP_SOURCE_DIR");
  return fs::path(src ? src : ".") / ".." / "shared" / "datasets" / "robosuite-lift";
}

// The variable-length UTF-8 string attribute `attr` of `object` in an HDF5 file, read with the C
// API independently of the replay stage's reader.
std::string ReadStringAttribute(const fs::path& file, const std::string& object,
                                const std::string& attr) {
  std::string out;
  hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  hid_t a = H5Aopen_by_name(f, object.c_str(), attr.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  if (a >= 0) {
    hid_t ftype = H5Aget_type(a);
    hid_t mtype = H5Tcopy(H5T_C_S1);
    H5Tset_size(mtype, H5T_VARIABLE);
    H5Tset_cset(mtype, H5Tget_cset(ftype));
    char* text = nullptr;
    if (H5Aread(a, mtype, &text) >= 0 && text != nullptr) {
      out = text;
      H5free_memory(text);
    }
    H5Tclose(mtype);
    H5Tclose(ftype);
    H5Aclose(a);
  }
  H5Fclose(f);
  return out;
}

const std::string& LiftModelXml() {
  static const std::string xml =
      ReadStringAttribute(LiftDir() / "demo.hdf5", "data/demo_1", "model_file");
  return xml;
}

ModelLoadOptions LiftOptions(const std::string& policy) {
  ModelLoadOptions o;
  o.asset_roots = {(LiftDir() / "assets").string()};
  o.missing_assets = policy;
  return o;
}

// A scratch folder: `root/` is the asset root, holding meshes/tet.obj (a small tetrahedron);
// `secret.obj` lies beside the root, outside it.
class ScratchRoot : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("giftprep_model_loader_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "root" / "meshes");
    std::ofstream(dir_ / "root" / "meshes" / "tet.obj")
        << "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
    std::ofstream(dir_ / "secret.obj") << "v 0 0 0\n";
  }
  void TearDown() override { fs::remove_all(dir_); }
  ModelLoadOptions Options() const {
    ModelLoadOptions o;
    o.asset_roots = {(dir_ / "root").string()};
    return o;
  }
  fs::path dir_;
};

std::string WithBody(const std::string& asset, const std::string& body,
                     const std::string& compiler = "") {
  return "<mujoco model=\"t\">" + compiler + "<asset>" + asset + "</asset><worldbody>" + body +
         "</worldbody></mujoco>";
}

TEST(ModelLoadOptionsTest, ValidateNamesFieldValueAndRule) {
  ModelLoadOptions o;
  Status s = o.Validate();
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("model.asset_roots"), std::string::npos) << s.message();
  o.asset_roots = {"/tmp"};
  EXPECT_TRUE(o.Validate().ok());
  o.missing_assets = "skip";
  s = o.Validate();
  EXPECT_EQ(s.code(), StatusCode::kInvalidInput);
  EXPECT_NE(s.message().find("model.missing_assets"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("\"skip\""), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("error | drop_geoms"), std::string::npos) << s.message();
}

TEST(LiftModelTest, MissingAssetsErrorListsBothFilesInOneMessage) {
  ASSERT_FALSE(LiftModelXml().empty()) << "cannot read model_file from " << LiftDir();
  StatusOr<LoadedModel> m = LoadModel(LiftModelXml(), LiftOptions("error"), "demo.hdf5 demo_1");
  ASSERT_FALSE(m.ok());
  const std::string msg = m.status().message();
  EXPECT_EQ(m.status().code(), StatusCode::kInvalidConfig);
  EXPECT_NE(msg.find("demo.hdf5 demo_1"), std::string::npos) << msg;
  EXPECT_NE(msg.find("2 asset file(s) missing"), std::string::npos) << msg;
  EXPECT_NE(msg.find("robots/panda/obj_meshes/link5_vis/link5_vis_2.obj"), std::string::npos)
      << msg;
  EXPECT_NE(msg.find("robots/panda/obj_meshes/link6_vis/link6_vis_16.obj"), std::string::npos)
      << msg;
  // The candidate tried lies in the configured root.
  EXPECT_NE(msg.find("robosuite-lift/assets/robots/panda/obj_meshes/link5_vis/link5_vis_2.obj"),
            std::string::npos)
      << msg;
}

TEST(LiftModelTest, MissingAssetsNameTheKeysThatFixThem) {
  ASSERT_FALSE(LiftModelXml().empty());
  ModelLoadOptions o = LiftOptions("error");
  o.source_field = "sources.lift";
  StatusOr<LoadedModel> m = LoadModel(LiftModelXml(), o, "demo.hdf5 demo_1");
  ASSERT_FALSE(m.ok());
  const std::string msg = m.status().message();
  EXPECT_NE(msg.find("\nfix: set sources.lift.asset_roots to the folder that holds them"),
            std::string::npos)
      << msg;
  EXPECT_NE(msg.find("or sources.lift.missing_assets: drop_geoms"), std::string::npos) << msg;
}

TEST(LiftModelTest, DropGeomsLoadsInMujoco3) {
  ASSERT_FALSE(LiftModelXml().empty());
  StatusOr<LoadedModel> m =
      LoadModel(LiftModelXml(), LiftOptions("drop_geoms"), "demo.hdf5 demo_1");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->nq(), 16);
  EXPECT_EQ(m->nv(), 15);
  EXPECT_EQ(1 + m->nq() + m->nv(), 32);  // the demo's state width
  EXPECT_TRUE(m->HasBody("cube_main"));
  EXPECT_TRUE(m->HasJoint("cube_joint0"));
  EXPECT_TRUE(m->HasSite("gripper0_grip_site"));
  EXPECT_TRUE(m->HasJoint("gripper0_finger_joint1"));
  EXPECT_TRUE(m->HasJoint("gripper0_finger_joint2"));
  for (const char* cam : {"frontview", "birdview", "agentview", "sideview", "robot0_robotview",
                          "robot0_eye_in_hand"}) {
    EXPECT_TRUE(m->HasCamera(cam)) << cam;
  }
  EXPECT_FALSE(m->HasGeom("robot0_g24_vis"));
  EXPECT_FALSE(m->HasGeom("robot0_g41_vis"));
  EXPECT_TRUE(m->HasGeom("robot0_g23_vis"));
  EXPECT_EQ(m->dropped_geoms(), (std::vector<std::string>{"robot0_g24_vis", "robot0_g41_vis"}));
  ASSERT_FALSE(m->warnings().empty());
  const std::string& w = m->warnings().front();
  EXPECT_NE(w.find("robot0_g24_vis"), std::string::npos) << w;
  EXPECT_NE(w.find("robot0_g41_vis"), std::string::npos) << w;
  EXPECT_NE(w.find("mesh robot0_link5_vis_2"), std::string::npos) << w;
  EXPECT_NE(w.find("mesh robot0_link6_vis_16"), std::string::npos) << w;
  // Every asset now points into the configured root.
  const std::string root = fs::absolute(LiftDir() / "assets").lexically_normal().string();
  EXPECT_EQ(m->patched_xml().find("/Users/"), std::string::npos);
  EXPECT_NE(m->patched_xml().find(root + "/textures/wood-tiles.png"), std::string::npos);
}

TEST(LiftModelTest, AllThreeDemosLoadWithDropGeoms) {
  for (const char* demo : {"data/demo_1", "data/demo_2", "data/demo_3"}) {
    const std::string xml = ReadStringAttribute(LiftDir() / "demo.hdf5", demo, "model_file");
    ASSERT_FALSE(xml.empty()) << demo;
    StatusOr<LoadedModel> m = LoadModel(xml, LiftOptions("drop_geoms"), demo);
    ASSERT_TRUE(m.ok()) << m.status().message();
    EXPECT_EQ(1 + m->nq() + m->nv(), 32) << demo;
    EXPECT_EQ(m->dropped_geoms().size(), 2u) << demo;
  }
}

TEST_F(ScratchRoot, CubeTextureFacesAreRebasedAndMissingHfieldIsAlwaysAnError) {
  fs::create_directories(dir_ / "root" / "textures");
  {
    // A 1x1 RGB PNG.
    static const unsigned char kPng[] = {
        0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48,
        0x44, 0x52, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x08, 0x02, 0x00, 0x00,
        0x00, 0x90, 0x77, 0x53, 0xde, 0x00, 0x00, 0x00, 0x0c, 0x49, 0x44, 0x41, 0x54, 0x08,
        0xd7, 0x63, 0xf8, 0xcf, 0xc0, 0x00, 0x00, 0x03, 0x01, 0x01, 0x00, 0x18, 0xdd, 0x8d,
        0xb0, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82};
    std::ofstream(dir_ / "root" / "textures" / "px.png", std::ios::binary)
        .write(reinterpret_cast<const char*>(kPng), sizeof kPng);
  }
  std::string faces;
  for (const char* a : {"fileright", "fileleft", "fileup", "filedown", "filefront", "fileback"}) {
    faces += std::string(" ") + a + "=\"/u/robosuite/models/assets/textures/px.png\"";
  }
  const std::string xml = WithBody(R"(<texture name="sky" type="cube")" + faces + "/>", "");
  StatusOr<LoadedModel> m = LoadModel(xml, Options(), "cube.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->patched_xml().find("/u/robosuite"), std::string::npos) << m->patched_xml();

  ModelLoadOptions o = Options();
  o.missing_assets = "drop_geoms";
  StatusOr<LoadedModel> h = LoadModel(
      WithBody(R"(<hfield name="h" file="terrain.png"/>)", R"(<geom type="hfield" hfield="h"/>)"),
      o, "hfield.xml");
  ASSERT_FALSE(h.ok());
  EXPECT_EQ(h.status().code(), StatusCode::kInvalidConfig);
  EXPECT_NE(h.status().message().find("<hfield name=\"h\">"), std::string::npos)
      << h.status().message();
  EXPECT_NE(h.status().message().find("terrain.png"), std::string::npos) << h.status().message();
}

TEST_F(ScratchRoot, RebasesRobosuiteLiberoAndChiliocosmPaths) {
  const std::string xml = WithBody(
      "<mesh name=\"a\" file=\"/home/x/robosuite/robosuite/models/assets/meshes/tet.obj\"/>"
      "<mesh name=\"b\" file=\"/opt/LIBERO/libero/libero/meshes/tet.obj\"/>"
      "<mesh name=\"c\" file=\"tet.obj\"/>"
      // LIBERO's first name: files released from it hold .../chiliocosm/assets/... paths.
      "<mesh name=\"d\" file=\"/home/y/code/chiliocosm/chiliocosm/meshes/tet.obj\"/>",
      "<body><freejoint/><geom type=\"mesh\" mesh=\"a\"/><geom type=\"mesh\" mesh=\"b\"/>"
      "<geom type=\"mesh\" mesh=\"c\"/><geom type=\"mesh\" mesh=\"d\"/></body>",
      "<compiler meshdir=\"meshes\"/>");
  StatusOr<PatchedModelXml> p = PatchModelXml(xml, Options(), "t.xml");
  ASSERT_TRUE(p.ok()) << p.status().message();
  const std::string want = (fs::absolute(dir_ / "root") / "meshes" / "tet.obj").string();
  size_t count = 0;
  for (size_t pos = p->xml.find(want); pos != std::string::npos; pos = p->xml.find(want, pos + 1)) {
    ++count;
  }
  EXPECT_EQ(count, 4u) << p->xml;
  EXPECT_EQ(p->xml.find("meshdir"), std::string::npos) << p->xml;
  StatusOr<LoadedModel> m = LoadModelFromPatchedXml(*p, "t.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->nq(), 7);
}

TEST_F(ScratchRoot, PathEscapingTheRootsIsRefused) {
  for (const std::string& file :
       {std::string("../../etc/passwd"), std::string("meshes/../../secret.obj"),
        (dir_ / "secret.obj").string(), std::string("/etc/passwd")}) {
    const std::string xml =
        WithBody(R"(<mesh name="a" file=")" + file + "\"/>", R"(<geom type="mesh" mesh="a"/>)");
    for (const char* policy : {"error", "drop_geoms"}) {
      ModelLoadOptions o = Options();
      o.missing_assets = policy;
      StatusOr<LoadedModel> m = LoadModel(xml, o, "escape.xml");
      ASSERT_FALSE(m.ok()) << file;
      EXPECT_EQ(m.status().code(), StatusCode::kInvalidInput) << m.status().message();
      EXPECT_NE(m.status().message().find("escape.xml"), std::string::npos);
      EXPECT_NE(m.status().message().find("refused"), std::string::npos) << m.status().message();
      EXPECT_NE(m.status().message().find("<mesh name=\"a\">"), std::string::npos)
          << m.status().message();
    }
  }
}

TEST_F(ScratchRoot, SymlinkOutOfTheRootIsRefused) {
  fs::create_symlink(dir_ / "secret.obj", dir_ / "root" / "meshes" / "link.obj");
  const std::string xml =
      WithBody(R"(<mesh name="a" file="meshes/link.obj"/>)", R"(<geom type="mesh" mesh="a"/>)");
  StatusOr<PatchedModelXml> p = PatchModelXml(xml, Options(), "sym.xml");
  ASSERT_FALSE(p.ok());
  EXPECT_NE(p.status().message().find("outside the asset root"), std::string::npos)
      << p.status().message();
}

TEST_F(ScratchRoot, SecondRootIsTried) {
  fs::create_directories(dir_ / "empty");
  ModelLoadOptions o = Options();
  o.asset_roots.insert(o.asset_roots.begin(), (dir_ / "empty").string());
  const std::string xml =
      WithBody(R"(<mesh name="a" file="/x/robosuite/models/assets/meshes/tet.obj"/>)",
               R"(<geom type="mesh" mesh="a"/>)");
  StatusOr<LoadedModel> m = LoadModel(xml, o, "two.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
}

// robosuite and RoboCasa both keep meshes and textures under models/assets: with both roots
// configured, a recorded path finds the file of its own package, whichever root comes first.
TEST_F(ScratchRoot, AModelsAssetsPathPrefersTheRootOfItsPackage) {
  for (const std::string package : {"robosuite", "robocasa"}) {
    fs::create_directories(dir_ / package / "models" / "assets" / "meshes");
    fs::copy_file(dir_ / "root" / "meshes" / "tet.obj",
                  dir_ / package / "models" / "assets" / "meshes" / "tet.obj");
  }
  ModelLoadOptions o = Options();
  o.asset_roots = {(dir_ / "robosuite" / "models" / "assets").string(),
                   (dir_ / "robocasa" / "models" / "assets").string() + "/",
                   (dir_ / "root").string()};
  const std::string xml = WithBody(
      R"(<mesh name="a" file="/home/x/robocasa/robocasa/models/assets/meshes/tet.obj"/>)"
      R"(<mesh name="b" file="/home/x/robosuite/robosuite/models/assets/meshes/tet.obj"/>)"
      R"(<mesh name="c" file="/home/x/other/models/assets/meshes/tet.obj"/>)",
      R"(<geom type="mesh" mesh="a"/><geom type="mesh" mesh="b"/><geom type="mesh" mesh="c"/>)");
  StatusOr<PatchedModelXml> p = PatchModelXml(xml, o, "both.xml");
  ASSERT_TRUE(p.ok()) << p.status().message();
  const auto file_of = [&](const std::string& mesh) {
    const size_t at = p->xml.find("name=\"" + mesh + "\"");
    const size_t file = p->xml.rfind("<mesh", at);
    const size_t open = p->xml.find("file=\"", file) + 6;
    return fs::path(p->xml.substr(open, p->xml.find('"', open) - open));
  };
  const fs::path robocasa = fs::absolute(dir_ / "robocasa" / "models" / "assets" / "meshes");
  const fs::path robosuite = fs::absolute(dir_ / "robosuite" / "models" / "assets" / "meshes");
  EXPECT_EQ(file_of("a"), robocasa / "tet.obj") << p->xml;
  EXPECT_EQ(file_of("b"), robosuite / "tet.obj") << p->xml;
  // Of no package a root is laid out for: the roots in the configured order.
  EXPECT_EQ(file_of("c"), robosuite / "tet.obj") << p->xml;

  std::swap(o.asset_roots[0], o.asset_roots[1]);
  p = PatchModelXml(xml, o, "both.xml");
  ASSERT_TRUE(p.ok()) << p.status().message();
  EXPECT_EQ(file_of("a"), robocasa / "tet.obj") << p->xml;
  EXPECT_EQ(file_of("b"), robosuite / "tet.obj") << p->xml;
  EXPECT_EQ(file_of("c"), robocasa / "tet.obj") << p->xml;
}

TEST_F(ScratchRoot, DropGeomsAlsoDropsContactPairsAndTextures) {
  const std::string xml =
      "<mujoco><asset><mesh name=\"gone\" file=\"meshes/gone.obj\"/>"
      "<texture name=\"t\" type=\"2d\" file=\"textures/gone.png\"/>"
      "<material name=\"m\" texture=\"t\"/></asset><worldbody>"
      "<body><freejoint/><geom name=\"keep\" size=\"0.1\" material=\"m\"/>"
      "<geom name=\"g\" type=\"mesh\" mesh=\"gone\"/></body>"
      "<geom name=\"floor\" type=\"plane\" size=\"1 1 1\"/></worldbody>"
      "<contact><pair geom1=\"g\" geom2=\"floor\"/><pair geom1=\"keep\" geom2=\"floor\"/>"
      "</contact></mujoco>";
  ModelLoadOptions o = Options();
  StatusOr<LoadedModel> err = LoadModel(xml, o, "p.xml");
  ASSERT_FALSE(err.ok());
  EXPECT_NE(err.status().message().find("meshes/gone.obj"), std::string::npos);
  EXPECT_NE(err.status().message().find("textures/gone.png"), std::string::npos);
  o.missing_assets = "drop_geoms";
  StatusOr<LoadedModel> m = LoadModel(xml, o, "p.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_FALSE(m->HasGeom("g"));
  EXPECT_TRUE(m->HasGeom("keep"));
  EXPECT_EQ(m->dropped_geoms(), std::vector<std::string>{"g"});
  EXPECT_EQ(m->patched_xml().find("geom1=\"g\""), std::string::npos);
  EXPECT_NE(m->patched_xml().find("geom1=\"keep\""), std::string::npos);
}

// Features RoboCasa's models use that MuJoCo 2.2.2 refused: joint actuatorfrcrange, body
// gravcomp, material <layer>, mesh maxhullvert, camera intrinsics; all load as written.
TEST(ModelPatchTest, MujocoThreeOnlyFeaturesLoadWithoutAnyPatch) {
  const std::string xml =
      "<mujoco>\n"
      "  <asset>\n"
      "    <texture name=\"t\" type=\"2d\" builtin=\"checker\" width=\"8\" height=\"8\"/>\n"
      "    <material name=\"m\"><layer texture=\"t\" role=\"rgb\"/></material>\n"
      "    <mesh name=\"tet\" vertex=\"0 0 0 1 0 0 0 1 0 0 0 1\" maxhullvert=\"4\"/>\n"
      "  </asset>\n"
      "  <worldbody>\n"
      "    <camera name=\"c1\" focal=\"0.02 0.025\" sensorsize=\"0.036 0.024\"\n"
      "            resolution=\"640 480\" principal=\"0.001 0\"/>\n"
      "    <camera name=\"c2\" focalpixel=\"500 400\" sensorsize=\"0.01 0.01\" resolution=\"640 "
      "480\"/>\n"
      "    <body gravcomp=\"1\">\n"
      "      <joint type=\"hinge\" range=\"-1 1\" actuatorfrcrange=\"-5 5\"/>\n"
      "      <geom type=\"mesh\" mesh=\"tet\" material=\"m\"/>\n"
      "    </body>\n"
      "  </worldbody>\n"
      "</mujoco>\n";
  ModelLoadOptions o;
  o.asset_roots = {fs::temp_directory_path().string()};
  StatusOr<PatchedModelXml> p = PatchModelXml(xml, o, "robocasa.xml");
  ASSERT_TRUE(p.ok()) << p.status().message();
  EXPECT_TRUE(p->warnings.empty());
  for (const char* a : {"focal=", "focalpixel=", "sensorsize=", "resolution=", "principal=",
                        "actuatorfrcrange=", "gravcomp=", "maxhullvert=", "<layer"}) {
    EXPECT_NE(p->xml.find(a), std::string::npos) << a << " was rewritten:\n" << p->xml;
  }
  EXPECT_EQ(p->xml.find("autolimits"), std::string::npos) << "MuJoCo 3 defaults it to true";
  StatusOr<LoadedModel> m = LoadModelFromPatchedXml(*p, "robocasa.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
  EXPECT_EQ(m->nq(), 1);
  // MuJoCo's fovy for intrinsics cameras (principal point ignored): atan2(sensor_y / 2, focal_y).
  EXPECT_NEAR(*m->CameraFovyDegrees("c1"), 2.0 * std::atan(0.012 / 0.025) * 180.0 / kPi, 1e-4);
  EXPECT_NEAR(*m->CameraFovyDegrees("c2"), 2.0 * std::atan(240.0 / 400.0) * 180.0 / kPi, 1e-4);
}

// robosuite 1.0 wrote Python lists as attribute values; they become MJCF numbers, with one
// warning per attribute kind that counts them.
TEST(ModelPatchTest, PythonListAttributesAreConvertedAndCounted) {
  const std::string xml =
      "<mujoco><worldbody>"
      "<site name=\"s1\" pos=\"[0, 0, 0.005]\"/>"
      "<site name=\"s2\" pos=\"[0.1, -2e-3, 1]\" size=\"[0.01]\"/>"
      "<site name=\"s3\" pos=\"0 0 1\"/>"
      "<body name=\"b\"><geom size=\"0.1\" rgba=\"[1, 0, 0, 1]\"/></body>"
      "</worldbody></mujoco>";
  ModelLoadOptions o;
  o.asset_roots = {fs::temp_directory_path().string()};
  StatusOr<PatchedModelXml> p = PatchModelXml(xml, o, "wipe.xml");
  ASSERT_TRUE(p.ok()) << p.status().message();
  EXPECT_NE(p->xml.find("pos=\"0 0 0.005\""), std::string::npos) << p->xml;
  EXPECT_NE(p->xml.find("pos=\"0.1 -2e-3 1\""), std::string::npos) << p->xml;
  EXPECT_NE(p->xml.find("rgba=\"1 0 0 1\""), std::string::npos) << p->xml;
  EXPECT_EQ(p->xml.find('['), std::string::npos) << p->xml;
  ASSERT_EQ(p->warnings.size(), 3u);  // geom rgba, site pos, site size
  std::string all;
  for (const auto& w : p->warnings) all += w + "\n";
  EXPECT_NE(all.find("converted 2 list-valued site pos"), std::string::npos) << all;
  EXPECT_NE(all.find("converted 1 list-valued site size"), std::string::npos) << all;
  EXPECT_NE(all.find("robosuite 1.0"), std::string::npos) << all;
  StatusOr<LoadedModel> m = LoadModelFromPatchedXml(*p, "wipe.xml");
  ASSERT_TRUE(m.ok()) << m.status().message();
  // Control: MuJoCo itself rejects the list form.
  EXPECT_FALSE(LoadModelFromPatchedXml({xml, {}, {}, {}, {}, {}}, "wipe.xml").ok());
  // Not a list of numbers: left alone (MuJoCo's error then names it).
  StatusOr<PatchedModelXml> q = PatchModelXml(
      "<mujoco><worldbody><site name=\"s\" pos=\"[a, b]\"/></worldbody></mujoco>", o, "q.xml");
  ASSERT_TRUE(q.ok());
  EXPECT_NE(q->xml.find("[a, b]"), std::string::npos);
}

// MuJoCo compiles a rebased printout of the XML; its line numbers are mapped back.
TEST(ModelPatchTest, CompileErrorsNameTheLineOfTheRecordedXml) {
  const std::string xml =
      "<mujoco>\n"
      "  <compiler angle=\"radian\"\n"
      "            meshdir=\"meshes/\"/>\n"
      "\n"
      "  <worldbody>\n"
      "    <!-- a comment -->\n"
      "    <body name=\"b\">\n"
      "      <geom size=\"0.1\"\n"
      "            frobnicate=\"1\"/>\n"
      "    </body>\n"
      "  </worldbody>\n"
      "</mujoco>\n";
  ModelLoadOptions o;
  o.asset_roots = {fs::temp_directory_path().string()};
  StatusOr<LoadedModel> m = LoadModel(xml, o, "demo.hdf5: /data/demo_2 model_file");
  ASSERT_FALSE(m.ok());
  const std::string msg = m.status().message();
  EXPECT_NE(msg.find("demo.hdf5: /data/demo_2 model_file"), std::string::npos) << msg;
  EXPECT_NE(msg.find("frobnicate"), std::string::npos) << msg;
  EXPECT_NE(msg.find("line 8"), std::string::npos) << msg;  // the <geom> element starts there
  EXPECT_EQ(msg.find("giftprep_rebased_model"), std::string::npos) << msg;
}

TEST(ModelPatchTest, UnknownElementIsNamedByMujocosError) {
  ModelLoadOptions o;
  o.asset_roots = {fs::temp_directory_path().string()};
  StatusOr<LoadedModel> m = LoadModel(
      "<mujoco><worldbody><frobcomp name=\"f\"/></worldbody></mujoco>", o, "demo.hdf5 demo_7");
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("demo.hdf5 demo_7"), std::string::npos);
  EXPECT_NE(m.status().message().find("frobcomp"), std::string::npos) << m.status().message();
}

TEST(ModelPatchTest, MalformedXmlIsAnError) {
  ModelLoadOptions o;
  o.asset_roots = {fs::temp_directory_path().string()};
  StatusOr<PatchedModelXml> p = PatchModelXml("<mujoco><worldbody>", o, "bad.xml");
  ASSERT_FALSE(p.ok());
  EXPECT_NE(p.status().message().find("bad.xml"), std::string::npos);
}

// Many missing files: five are listed, with a count of the rest; a folder below the root that
// holds them is suggested as the root.
TEST_F(ScratchRoot, MissingAssetsAreListedBrieflyWithTheRootThatHoldsThem) {
  const fs::path copy = dir_ / "root" / "downloads" / "robosuite" / "models" / "assets";
  std::string asset;
  for (int i = 0; i < 7; ++i) {
    const std::string name = "part" + std::to_string(i);
    fs::create_directories(copy / "meshes");
    fs::copy_file(dir_ / "root" / "meshes" / "tet.obj", copy / "meshes" / (name + ".obj"));
    asset += "<mesh name=\"" + name + "\" file=\"/home/collector/robosuite/models/assets/meshes/" +
             name + ".obj\"/>";
  }
  ModelLoadOptions o = Options();
  o.source_field = "sources.demos";
  StatusOr<PatchedModelXml> p = PatchModelXml(WithBody(asset, ""), o, "x.hdf5 demo_0");
  ASSERT_FALSE(p.ok());
  const std::string msg = p.status().message();
  EXPECT_NE(msg.find("7 asset file(s) missing"), std::string::npos) << msg;
  EXPECT_NE(msg.find("part4.obj"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("part5"), std::string::npos) << msg;  // beyond the five listed
  EXPECT_NE(msg.find("... and 2 more"), std::string::npos) << msg;
  EXPECT_NE(msg.find("fix: they are under \"" + copy.string() +
                     "\": set sources.demos.asset_roots to it"),
            std::string::npos)
      << msg;
  // With that root, the files resolve.
  o.asset_roots = {copy.string()};
  EXPECT_TRUE(PatchModelXml(WithBody(asset, ""), o, "x.hdf5 demo_0").ok());
}

}  // namespace
}  // namespace giftprep::replay

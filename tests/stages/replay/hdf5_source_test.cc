// HDF5 source readers: the real robosuite Lift demo, small files in each layout
// written here with the HDF5 C API, and bad inputs.
#include "stages/replay/hdf5_source.h"

#include <gtest/gtest.h>

// The test writes its fixtures with the HDF5 C API (it links hdf5::hdf5 itself).
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tests/support/h5_writer.h"

namespace giftprep::replay {
namespace {

namespace fs = std::filesystem;

// ---- fixture writers -------------------------------------------------------------------------
using giftprep::testing::H5Writer;

std::vector<double> Ramp(size_t n, double start = 0) {
  std::vector<double> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = start + static_cast<double>(i);
  return v;
}

// A demo with states [T, W] and actions [T, A] (values encode row/col for checking).
void WriteDemo(H5Writer& w, const std::string& demo, size_t t, size_t width, size_t actions,
               const std::string& model = "<mujoco model=\"m\"><worldbody/></mujoco>") {
  const std::string g = "/data/" + demo;
  w.Group(g);
  std::vector<double> states(t * width);
  for (size_t r = 0; r < t; ++r) {
    for (size_t c = 0; c < width; ++c) states[r * width + c] = static_cast<double>(r) + 0.01 * c;
  }
  w.F64(g + "/states", {t, width}, states);
  w.F64(g + "/actions", {t, actions}, Ramp(t * actions));
  if (!model.empty()) w.StrAttr(g, "model_file", model);
}

constexpr char kBddl[] = R"((define (problem LIBERO_Tabletop_Manipulation)
  (:domain robosuite)
  (:language put the bowl on the plate)
  (:regions
    (plate_region (:target main_table) (:ranges ((0.0 0.0 0.1 0.1))))
  )
  (:fixtures
    main_table - table
  )
  (:objects
    akita_black_bowl_1 - akita_black_bowl
    plate_1 - plate
  )
  (:obj_of_interest
    akita_black_bowl_1
    plate_1
  )
  (:init
    (On plate_1 main_table_plate_region)
  )
  (:goal
    (And (On akita_black_bowl_1 plate_1))
  )
)
)";

class Hdf5SourceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("giftprep_hdf5_source_" + std::to_string(getpid()) + "_" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static std::string LiftPath() {
    const char* root = std::getenv("GIFTPREP_SOURCE_DIR");
    fs::path base = root != nullptr ? fs::path(root) : fs::current_path();
    return (base / ".." / "shared" / "datasets" / "robosuite-lift" / "demo.hdf5").string();
  }

  std::string P(const std::string& name) const { return (dir_ / name).string(); }

  fs::path dir_;
};

// Every reader closes what it opens: no HDF5 file stays open after a call returns.
void ExpectNoOpenHdf5Objects() { EXPECT_EQ(H5Fget_obj_count(H5F_OBJ_ALL, H5F_OBJ_ALL), 0); }

// ---- the real robosuite Lift demo ------------------------------------------------------------

TEST_F(Hdf5SourceTest, RealRobosuiteLiftDemo) {
  const std::string path = LiftPath();
  ASSERT_TRUE(fs::exists(path)) << path;
  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_EQ(src->layout, "robosuite_raw");
  EXPECT_EQ(src->env_name, "Lift");
  EXPECT_EQ(src->image_convention, "opengl");
  EXPECT_TRUE(src->cameras.empty());
  ASSERT_EQ(src->demos.size(), 3u);
  const std::vector<std::string> names = {"demo_1", "demo_2", "demo_3"};
  const std::vector<size_t> frames = {482, 510, 392};
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(src->demos[i].name, names[i]);
    EXPECT_EQ(src->demos[i].frames, frames[i]);
    EXPECT_EQ(src->demos[i].state_width, 32u);  // 1 + nq(16) + nv(15)
    EXPECT_EQ(src->demos[i].action_width, 7u);
    EXPECT_TRUE(src->demos[i].has_model_file);
    EXPECT_FALSE(src->demos[i].has_dones);
  }
  ASSERT_TRUE(src->attributes.count("env_info"));
  EXPECT_FALSE(
      nlohmann::json::parse(src->attributes.at("env_info"), nullptr, false).is_discarded());
  EXPECT_TRUE(src->attributes.count("repository_version"));

  auto xml = ReadModelXml(path, "demo_1");
  ASSERT_TRUE(xml.ok()) << xml.status().message();
  EXPECT_EQ(xml->rfind("<mujoco", 0), 0u) << xml->substr(0, 40);
  EXPECT_NE(xml->find("cube_main"), std::string::npos);

  auto states = ReadDemoStates(path, "demo_2");
  ASSERT_TRUE(states.ok()) << states.status().message();
  EXPECT_EQ(states->rows, 510u);
  EXPECT_EQ(states->cols, 32u);
  EXPECT_LT(states->at(0, 0), states->at(509, 0));  // column 0 is simulation time
  auto actions = ReadDemoActions(path, "demo_3");
  ASSERT_TRUE(actions.ok()) << actions.status().message();
  EXPECT_EQ(actions->rows, 392u);
  EXPECT_EQ(actions->cols, 7u);

  auto dones = ReadDones(path, "demo_1");
  ASSERT_FALSE(dones.ok());
  EXPECT_EQ(dones.status().code(), StatusCode::kNotFound);
  EXPECT_NE(dones.status().message().find("/data/demo_1/dones"), std::string::npos);

  nlohmann::json d = DescribeSource(*src);
  EXPECT_EQ(d["layout"], "robosuite_raw");
  EXPECT_EQ(d["env"], "Lift");
  ASSERT_EQ(d["demos"].size(), 3u);
  EXPECT_EQ(d["demos"][1]["name"], "demo_2");
  EXPECT_EQ(d["demos"][1]["frames"], 510);
  EXPECT_EQ(d["demos"][1]["state_width"], 32);
  EXPECT_EQ(d["demos"][1]["action_width"], 7);
  EXPECT_EQ(d["total_frames"], 482 + 510 + 392);
  ExpectNoOpenHdf5Objects();
}

// ---- layouts ---------------------------------------------------------------------------------

TEST_F(Hdf5SourceTest, LiberoReleasedLayout) {
  const std::string path = P("libero.hdf5");
  {
    H5Writer w(path);
    // demo_10 written first: the reader must order demo_2 before demo_10.
    for (const std::string demo : {"demo_10", "demo_2"}) {
      const size_t t = demo == "demo_2" ? 3 : 4;
      WriteDemo(w, demo, t, 10, 7);
      std::vector<uint8_t> rgb(t * 4 * 5 * 3);
      for (size_t i = 0; i < rgb.size(); ++i) rgb[i] = static_cast<uint8_t>(i % 251);
      w.U8("/data/" + demo + "/obs/agentview_rgb", {t, 4, 5, 3}, rgb);
      w.F64("/data/" + demo + "/obs/joint_states", {t, 7}, Ramp(t * 7));
      std::vector<uint8_t> dones(t, 0);
      dones.back() = 1;
      w.U8("/data/" + demo + "/dones", {t}, dones);
      w.F64("/data/" + demo + "/rewards", {t}, std::vector<double>(t, 0.5));
    }
    w.StrAttr("/data", "env_name", "Libero_Tabletop_Manipulation");
    w.StrAttr("/data", "problem_info",
              R"({"problem_name": "libero_tabletop_manipulation", "domain_name": "robosuite", )"
              R"("language_instruction": "put the bowl on the plate )"
              "\xc3\xa9\"}");  // raw UTF-8 bytes in the attribute
    w.StrAttr("/data", "bddl_file_name", "put_the_bowl_on_the_plate.bddl");
    w.StrAttr("/data", "bddl_file_content", kBddl);
    w.StrAttr("/data", "macros_image_convention", "opengl");
    w.StrAttr("/data", "env_args", R"({"env_name": "Libero_Tabletop_Manipulation", "type": 1})");
    w.IntAttr("/data", "num_demos", 2);
  }
  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_EQ(src->layout, "libero");
  EXPECT_EQ(src->env_name, "Libero_Tabletop_Manipulation");
  EXPECT_EQ(src->instruction, "put the bowl on the plate \xc3\xa9");  // UTF-8 survives
  EXPECT_EQ(src->bddl_file_name, "put_the_bowl_on_the_plate.bddl");
  EXPECT_EQ(src->bddl_content, kBddl);
  EXPECT_EQ(src->image_convention, "opengl");
  EXPECT_EQ(src->cameras, std::vector<std::string>{"agentview"});
  EXPECT_EQ(src->camera_obs_keys, std::vector<std::string>{"agentview_rgb"});
  EXPECT_EQ(src->attributes.at("num_demos"), "2");
  ASSERT_EQ(src->demos.size(), 2u);
  EXPECT_EQ(src->demos[0].name, "demo_2");
  EXPECT_EQ(src->demos[0].frames, 3u);
  EXPECT_EQ(src->demos[1].name, "demo_10");
  EXPECT_EQ(src->demos[1].frames, 4u);
  EXPECT_TRUE(src->demos[0].has_dones);
  EXPECT_TRUE(src->demos[0].has_rewards);

  auto img = ReadObsImages(path, "demo_10", "agentview");
  ASSERT_TRUE(img.ok()) << img.status().message();
  EXPECT_EQ(img->frames, 4u);
  EXPECT_EQ(img->height, 4u);
  EXPECT_EQ(img->width, 5u);
  EXPECT_EQ(img->channels, 3u);
  ASSERT_EQ(img->data.size(), 4u * 4 * 5 * 3);
  EXPECT_EQ(img->data[200], 200);

  auto dones = ReadDones(path, "demo_2");
  ASSERT_TRUE(dones.ok()) << dones.status().message();
  EXPECT_EQ(*dones, (std::vector<double>{0, 0, 1}));
  auto rewards = ReadRewards(path, "demo_2");
  ASSERT_TRUE(rewards.ok()) << rewards.status().message();
  EXPECT_EQ(*rewards, (std::vector<double>{0.5, 0.5, 0.5}));

  auto states = ReadDemoStates(path, "demo_2");
  ASSERT_TRUE(states.ok()) << states.status().message();
  EXPECT_DOUBLE_EQ(states->at(2, 3), 2.03);

  auto unknown = ReadObsImages(path, "demo_2", "frontview");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("frontview"), std::string::npos);
  EXPECT_NE(unknown.status().message().find("agentview_rgb"), std::string::npos);
  EXPECT_NE(unknown.status().message().find("/data/demo_2/obs"), std::string::npos);

  nlohmann::json d = DescribeSource(*src);
  EXPECT_EQ(d["layout"], "libero");
  EXPECT_EQ(d["cameras"], nlohmann::json::array({"agentview"}));
  EXPECT_EQ(d["image_convention"], "opengl");
  ASSERT_TRUE(d.contains("objects_of_interest")) << d.dump(2);
  ASSERT_EQ(d["objects_of_interest"].size(), 2u);
  EXPECT_EQ(d["objects_of_interest"][0]["name"], "akita_black_bowl_1");
  EXPECT_EQ(d["objects_of_interest"][1]["entity"], "plate_1");
  EXPECT_EQ(d["objects"].size(), 2u);
  EXPECT_EQ(d["fixtures"][0]["name"], "main_table");
  ExpectNoOpenHdf5Objects();
}

TEST_F(Hdf5SourceTest, LiberoRawLayoutWithoutObsTakesInstructionFromBddl) {
  const std::string path = P("libero_raw.hdf5");
  {
    H5Writer w(path);
    WriteDemo(w, "demo_1", 5, 10, 7);
    w.StrAttr("/data", "env", "Libero_Tabletop_Manipulation");
    w.StrAttr("/data", "bddl_file_content", kBddl);
  }
  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_EQ(src->layout, "libero");
  EXPECT_EQ(src->env_name, "Libero_Tabletop_Manipulation");
  EXPECT_EQ(src->instruction, "put the bowl on the plate");
  EXPECT_EQ(src->image_convention, "opengl");
  EXPECT_TRUE(src->cameras.empty());
}

TEST_F(Hdf5SourceTest, RobomimicLayoutWithFixedLengthAsciiAttributes) {
  const std::string path = P("robomimic.hdf5");
  {
    H5Writer w(path);
    for (const std::string demo : {"demo_0", "demo_1"}) {
      WriteDemo(w, demo, 2, 71, 7);
      w.U8("/data/" + demo + "/obs/agentview_image", {2, 2, 2, 3}, std::vector<uint8_t>(24, 7));
      w.U8("/data/" + demo + "/obs/robot0_eye_in_hand_image", {2, 2, 2, 3},
           std::vector<uint8_t>(24, 9));
      w.F64("/data/" + demo + "/obs/robot0_eef_pos", {2, 3}, Ramp(6));
      w.I64("/data/" + demo + "/dones", {2}, {0, 1});
    }
    w.StrAttr("/data", "env_args",
              R"({"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {"has_renderer": false}})",
              /*vlen=*/false);
    w.IntAttr("/data", "total", 4);
    w.Group("/mask");
  }
  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_EQ(src->layout, "robomimic");
  EXPECT_EQ(src->env_name, "PickPlaceCan");
  EXPECT_EQ(src->image_convention, "upright");
  EXPECT_EQ(src->cameras, (std::vector<std::string>{"agentview", "robot0_eye_in_hand"}));
  EXPECT_EQ(src->demos.size(), 2u);
  EXPECT_EQ(src->demos[0].name, "demo_0");
  EXPECT_EQ(src->demos[0].state_width, 71u);
  EXPECT_EQ(src->attributes.at("total"), "4");
  auto img = ReadObsImages(path, "demo_1", "robot0_eye_in_hand");
  ASSERT_TRUE(img.ok()) << img.status().message();
  EXPECT_EQ(img->data, std::vector<uint8_t>(24, 9));

  // A record reads the stored images of the rendered cameras only, every camera's when none is
  // named, and none when not asked.
  auto one = ReadDemoRecord(path, "demo_1", {.read = true, .rendered = {"robot0_eye_in_hand"}});
  ASSERT_TRUE(one.ok()) << one.status().message();
  ASSERT_EQ(one->stored_images.size(), 1u);
  EXPECT_EQ(one->stored_images.at("robot0_eye_in_hand_image").data, std::vector<uint8_t>(24, 9));
  auto all = ReadDemoRecord(path, "demo_1", {.read = true});
  ASSERT_TRUE(all.ok()) << all.status().message();
  EXPECT_EQ(all->stored_images.size(), 2u);
  auto none = ReadDemoRecord(path, "demo_1", {.read = false, .rendered = {"agentview"}});
  ASSERT_TRUE(none.ok()) << none.status().message();
  EXPECT_TRUE(none->stored_images.empty());

  auto dones = ReadDones(path, "demo_0");
  ASSERT_TRUE(dones.ok()) << dones.status().message();
  EXPECT_EQ(*dones, (std::vector<double>{0, 1}));
}

TEST_F(Hdf5SourceTest, LegacyRobosuiteLayoutReadsModelFromModelsFolder) {
  const std::string path = P("demo.hdf5");
  {
    H5Writer w(path);
    WriteDemo(w, "demo_1", 3, 20, 8, "model_1.xml");
    WriteDemo(w, "demo_2", 4, 20, 8, "model_2.xml");
    w.StrAttr("/data", "env", "SawyerLift", /*vlen=*/false);
    w.StrAttr("/data", "repository_version", "0.3.0");
  }
  fs::create_directories(dir_ / "models");
  const std::string xml = "<mujoco model=\"legacy\"><worldbody/></mujoco>\n";
  std::ofstream(dir_ / "models" / "model_1.xml") << xml;

  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_EQ(src->layout, "robosuite_legacy");
  EXPECT_EQ(src->env_name, "SawyerLift");
  auto got = ReadModelXml(path, "demo_1");
  ASSERT_TRUE(got.ok()) << got.status().message();
  EXPECT_EQ(*got, xml);

  auto missing = ReadModelXml(path, "demo_2");
  ASSERT_FALSE(missing.ok());
  const std::string m = missing.status().message();
  EXPECT_NE(m.find(path), std::string::npos) << m;
  EXPECT_NE(m.find("/data/demo_2"), std::string::npos) << m;
  EXPECT_NE(m.find((dir_ / "models" / "model_2.xml").string()), std::string::npos) << m;
}

TEST_F(Hdf5SourceTest, LegacyModelFileNameMayNotEscapeModelsFolder) {
  const std::string path = P("escape.hdf5");
  {
    H5Writer w(path);
    WriteDemo(w, "demo_1", 3, 20, 8, "../../etc/passwd");
    w.StrAttr("/data", "env", "SawyerLift");
  }
  auto got = ReadModelXml(path, "demo_1");
  ASSERT_FALSE(got.ok());
  EXPECT_NE(got.status().message().find("not a plain file name"), std::string::npos)
      << got.status().message();
}

// ---- bad inputs ------------------------------------------------------------------------------

void ExpectError(const Status& s, const std::vector<std::string>& parts) {
  ASSERT_FALSE(s.ok());
  for (const std::string& p : parts) {
    EXPECT_NE(s.message().find(p), std::string::npos) << "'" << p << "' not in: " << s.message();
  }
}

// A 6 KB file (found by the fuzz target) on which libhdf5 loops forever: the checking process is
// killed at the timeout and the read is an error naming the file.
TEST_F(Hdf5SourceTest, FileThatHangsTheLibraryIsAnErrorNotAHang) {
  const char* root = std::getenv("GIFTPREP_SOURCE_DIR");
  const fs::path base = root != nullptr ? fs::path(root) : fs::current_path();
  const std::string path = (base / "tests" / "data" / "hangs_libhdf5.hdf5").string();
  ASSERT_TRUE(fs::exists(path)) << path;
  ::setenv("GIFTPREP_HDF5_CHECK_TIMEOUT_S", "2", 1);
  const Status s = OpenSource(path).status();
  ::unsetenv("GIFTPREP_HDF5_CHECK_TIMEOUT_S");
  ExpectError(s, {path, "did not finish in 2 s in a checking process"});
  ExpectNoOpenHdf5Objects();
}

TEST_F(Hdf5SourceTest, TruncatedFileIsNotReadable) {
  const std::string path = P("truncated.hdf5");
  {
    std::ifstream in(LiftPath(), std::ios::binary);
    ASSERT_TRUE(in);
    std::vector<char> buf(4096);
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    std::ofstream(path, std::ios::binary).write(buf.data(), in.gcount());
  }
  ExpectError(OpenSource(path).status(), {path, "not a readable HDF5 file"});
  ExpectError(ReadDemoStates(path, "demo_1").status(), {path, "not a readable HDF5 file"});
  ExpectError(ReadModelXml(path, "demo_1").status(), {path, "not a readable HDF5 file"});

  const std::string text = P("text.hdf5");
  std::ofstream(text) << "not hdf5 at all\n";
  ExpectError(OpenSource(text).status(), {text, "not a readable HDF5 file"});

  // Cut at other lengths too (past the superblock, mid-data, one byte short): an error, no crash.
  const auto full = fs::file_size(LiftPath());
  for (uintmax_t size : {uintmax_t{0}, uintmax_t{512}, uintmax_t{100000}, full / 2, full - 1}) {
    std::ifstream in(LiftPath(), std::ios::binary);
    std::vector<char> buf(size);
    in.read(buf.data(), static_cast<std::streamsize>(size));
    std::ofstream(path, std::ios::binary | std::ios::trunc).write(buf.data(), in.gcount());
    ExpectError(OpenSource(path).status(), {path, "not a readable HDF5 file"});
    ExpectError(ReadDemoActions(path, "demo_3").status(), {path, "not a readable HDF5 file"});
  }

  auto none = OpenSource(P("absent.hdf5"));
  ExpectError(none.status(), {"absent.hdf5", "no such file"});
  EXPECT_EQ(none.status().code(), StatusCode::kNotFound);
  ExpectNoOpenHdf5Objects();
}

// A file on which libhdf5 itself crashes (one byte of the Lift demo changed, found by mutating it:
// H5Aread of model_file copies from a garbage global-heap address): every reader returns an
// error naming the file, and this process lives on.
TEST_F(Hdf5SourceTest, FileThatCrashesTheLibraryIsAnErrorNotACrash) {
  const std::string path = P("crashes_libhdf5.hdf5");
  {
    std::ifstream in(LiftPath(), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    ASSERT_GT(bytes.size(), 2995u);
    bytes[2995] = 4;
    std::ofstream(path, std::ios::binary) << bytes;
  }
  // libhdf5 reads past a buffer there: a segfault (signal 11), or, under AddressSanitizer, whose
  // memcpy interceptor sees the overflow first, an abort or an exit with its error code.
  const std::vector<std::string> crashed = {
      path, "the library ", "in a checking process: the file is corrupt or truncated"};
  ExpectError(OpenSource(path).status(), crashed);
  ExpectError(ReadModelXml(path, "demo_1").status(), crashed);
  ExpectError(ReadDemoRecord(path, "demo_1", {}).status(), crashed);
  // The intact file still reads in the same process.
  auto lift = OpenSource(LiftPath());
  ASSERT_TRUE(lift.ok()) << lift.status().message();
  EXPECT_EQ(lift->demos.size(), 3u);
  ExpectNoOpenHdf5Objects();
}

TEST_F(Hdf5SourceTest, MissingStatesDataset) {
  const std::string path = P("nostates.hdf5");
  {
    H5Writer w(path);
    WriteDemo(w, "demo_1", 3, 10, 7);
    w.Group("/data/demo_2");
    w.F64("/data/demo_2/actions", {3, 7}, Ramp(21));
    w.StrAttr("/data", "env", "Lift");
  }
  ExpectError(OpenSource(path).status(), {path + ": /data/demo_2/states: missing dataset"});
  ExpectError(ReadDemoStates(path, "demo_2").status(),
              {path + ": /data/demo_2/states: missing dataset"});
  ExpectError(ReadDemoStates(path, "demo_9").status(), {path + ": /data/demo_9: missing group"});
  ExpectNoOpenHdf5Objects();
}

TEST_F(Hdf5SourceTest, WrongStateRankOrType) {
  const std::string path = P("rank.hdf5");
  {
    H5Writer w(path);
    w.F64("/data/demo_1/states", {30}, Ramp(30));
    w.F64("/data/demo_1/actions", {30, 7}, Ramp(210));
    w.F32("/data/demo_2/states", {3, 10}, std::vector<float>(30, 1.f));
    w.F64("/data/demo_2/actions", {3, 7}, Ramp(21));
    w.StrAttr("/data", "env", "Lift");
  }
  ExpectError(OpenSource(path).status(),
              {path + ": /data/demo_1/states", "2-D float64", "found 1-D float64 [30]"});
  ExpectError(ReadDemoStates(path, "demo_2").status(),
              {path + ": /data/demo_2/states", "2-D float64", "found 2-D float32 [3, 10]"});
}

// A shape that claims more than a read may allocate (chunked, never written: the file is tiny) is
// refused before any buffer is made.
TEST_F(Hdf5SourceTest, HugeClaimedShapeIsRefusedBeforeAllocating) {
  const std::string path = P("huge.hdf5");
  {
    H5Writer w(path);
    w.F64("/data/demo_1/actions", {3, 7}, Ramp(21));
    w.StrAttr("/data", "env", "Lift");
  }
  {
    hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    const hsize_t dims[2] = {hsize_t{1} << 40, 32};
    const hsize_t chunk[2] = {1, 32};
    hid_t space = H5Screate_simple(2, dims, nullptr);
    hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(dcpl, 2, chunk);
    hid_t dset = H5Dcreate2(file, "/data/demo_1/states", H5T_IEEE_F64LE, space, H5P_DEFAULT, dcpl,
                            H5P_DEFAULT);
    ASSERT_GE(dset, 0);
    H5Dclose(dset);
    H5Pclose(dcpl);
    H5Sclose(space);
    H5Fclose(file);
  }
  EXPECT_LT(fs::file_size(path), 1u << 20);
  ExpectError(ReadDemoStates(path, "demo_1").status(),
              {path + ": /data/demo_1/states", "2-D float64 [1099511627776, 32]",
               "more than the 4 GiB one read may use"});
  ExpectNoOpenHdf5Objects();
}

TEST_F(Hdf5SourceTest, ActionRowCountMismatch) {
  const std::string path = P("mismatch.hdf5");
  {
    H5Writer w(path);
    w.F64("/data/demo_1/states", {5, 10}, Ramp(50));
    w.F64("/data/demo_1/actions", {4, 7}, Ramp(28));
    w.StrAttr("/data", "env", "Lift");
  }
  const std::vector<std::string> parts = {path, "/data/demo_1/actions", "4 rows",
                                          "/data/demo_1/states has 5"};
  ExpectError(OpenSource(path).status(), parts);
  ExpectError(ReadDemoActions(path, "demo_1").status(), parts);
}

TEST_F(Hdf5SourceTest, MissingModelFileAttribute) {
  const std::string path = P("nomodel.hdf5");
  {
    H5Writer w(path);
    WriteDemo(w, "demo_1", 3, 10, 7, /*model=*/"");
    w.StrAttr("/data", "env", "Lift");
  }
  auto src = OpenSource(path);
  ASSERT_TRUE(src.ok()) << src.status().message();
  EXPECT_FALSE(src->demos[0].has_model_file);
  ExpectError(ReadModelXml(path, "demo_1").status(),
              {path + ": /data/demo_1: missing attribute model_file"});
}

TEST_F(Hdf5SourceTest, UnrecognisedLayoutAndNoDemos) {
  const std::string a = P("nolayout.hdf5");
  {
    H5Writer w(a);
    WriteDemo(w, "demo_1", 3, 10, 7);
  }
  ExpectError(OpenSource(a).status(), {a + ": /data: unrecognised layout"});
  const std::string b = P("nodata.hdf5");
  {
    H5Writer w(b);
    w.Group("/other");
  }
  ExpectError(OpenSource(b).status(), {b + ": /data: missing group"});
  const std::string c = P("nodemos.hdf5");
  {
    H5Writer w(c);
    w.StrAttr("/data", "env", "Lift");
  }
  ExpectError(OpenSource(c).status(), {c + ": /data: no demo groups"});
}

// OpenVLA's regenerate_libero_dataset.py keeps states, actions, obs and robot_states but drops
// every /data attribute and each demo's model_file and init_state.
TEST_F(Hdf5SourceTest, LiberoRegeneratedByOpenVlaIsRecognisedAndRefused) {
  const std::string path = P("openvla_no_noops.hdf5");
  {
    H5Writer w(path);
    for (const char* demo : {"demo_0", "demo_2"}) {
      WriteDemo(w, demo, 3, 79, 7, /*model=*/"");
      const std::string g = std::string("/data/") + demo;
      w.F64(g + "/robot_states", {3, 9}, Ramp(27));
      w.Group(g + "/obs");
      w.U8(g + "/obs/agentview_rgb", {3, 2, 2, 3}, std::vector<uint8_t>(36, 7));
    }
  }
  const Status st = OpenSource(path).status();
  ExpectError(st, {path + ": /data: a LIBERO file regenerated by OpenVLA", "model_file",
                   "init_state", "where the fixtures stand", "original LIBERO release file"});
  EXPECT_EQ(st.code(), StatusCode::kInvalidInput);
}

TEST(StoredImageRequestTest, WantsRenderedCamerasUnderTheirNameOrLiberosRobot0Name) {
  const StoredImageRequest request{.read = true, .rendered = {"robot0_agentview", "frontview"}};
  EXPECT_TRUE(request.Wants("agentview"));  // rendered as robot0_<stored name>
  EXPECT_TRUE(request.Wants("frontview"));
  EXPECT_FALSE(request.Wants("robot0_eye_in_hand"));
  EXPECT_TRUE(StoredImageRequest{.read = true}.Wants("robot0_eye_in_hand"));
  EXPECT_FALSE(StoredImageRequest{}.Wants("frontview"));
}

TEST(NaturalLessTest, OrdersDigitRunsByValue) {
  std::vector<std::string> v = {"demo_10", "demo_2", "demo_1", "demo_100", "demo_02", "demo"};
  std::sort(v.begin(), v.end(), NaturalLess);
  EXPECT_EQ(
      v, (std::vector<std::string>{"demo", "demo_1", "demo_2", "demo_02", "demo_10", "demo_100"}));
  EXPECT_FALSE(NaturalLess("demo_2", "demo_2"));
}

}  // namespace
}  // namespace giftprep::replay

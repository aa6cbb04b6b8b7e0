// A generated reduced sample set read back through the HDF5 C API: LIBERO / robomimic /
// robosuite layouts, UTF-8 string attributes, image orientation; the LIBERO model_file reloads
// in MuJoCo and reproduces the recorded states and the ground-truth poses; goal objects
// rendered from the ground-truth state are where the truth says.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "samples/sim/demo.h"
#include "samples/sim/generator.h"
#include "stages/replay/render.h"

namespace giftprep::samples {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string OutDir() { return testing::TempDir() + "/giftprep_sim_hdf5_test"; }

class SimHdf5 : public testing::Test {
 protected:
  static void SetUpTestSuite() {
    fs::remove_all(OutDir());
    GeneratorOptions options;
    options.out_dir = OutDir();
    options.seed = 42;
    options.tasks = {"pick_place", "bimanual_insert"};
    options.demos_per_task = 2;  // one successful, one scripted failure
    options.rgbd = false;        // RGB-D episodes are tested in samples/sim_rgbd
    auto out = Generate(options);
    ASSERT_TRUE(out.ok()) << out.status().message();
  }
  static void TearDownTestSuite() { fs::remove_all(OutDir()); }
};

struct H5 {
  hid_t id;
  herr_t (*close)(hid_t);
  ~H5() {
    if (id >= 0) close(id);
  }
};

// Reads a string attribute; `vlen_utf8_scalar` tells whether it is stored as h5py does.
std::string StrAttr(hid_t obj, const char* name, bool* vlen_utf8_scalar) {
  H5 attr{H5Aopen(obj, name, H5P_DEFAULT), H5Aclose};
  if (attr.id < 0) {
    ADD_FAILURE() << "missing attribute " << name;
    return "";
  }
  H5 ftype{H5Aget_type(attr.id), H5Tclose};
  H5 space{H5Aget_space(attr.id), H5Sclose};
  *vlen_utf8_scalar = H5Tget_class(ftype.id) == H5T_STRING && H5Tis_variable_str(ftype.id) > 0 &&
                      H5Tget_cset(ftype.id) == H5T_CSET_UTF8 &&
                      H5Sget_simple_extent_type(space.id) == H5S_SCALAR;
  H5 mtype{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(mtype.id, H5T_VARIABLE);
  H5Tset_cset(mtype.id, H5T_CSET_UTF8);
  char* s = nullptr;
  if (H5Aread(attr.id, mtype.id, &s) < 0 || s == nullptr) return "";
  std::string out(s);
  H5free_memory(s);
  return out;
}

std::string Utf8Attr(hid_t obj, const char* name) {
  bool ok = false;
  std::string v = StrAttr(obj, name, &ok);
  EXPECT_TRUE(ok) << name << " is not a scalar variable-length UTF-8 string";
  return v;
}

std::vector<hsize_t> Dims(hid_t loc, const std::string& name) {
  H5 ds{H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) return {};
  H5 space{H5Dget_space(ds.id), H5Sclose};
  std::vector<hsize_t> dims(H5Sget_simple_extent_ndims(space.id));
  H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  return dims;
}

template <typename T>
std::vector<T> Read(hid_t loc, const std::string& name, hid_t mem_type) {
  H5 ds{H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose};
  EXPECT_GE(ds.id, 0) << name;
  if (ds.id < 0) return {};
  hsize_t n = 1;
  for (hsize_t d : Dims(loc, name)) n *= d;
  std::vector<T> out(n);
  EXPECT_GE(H5Dread(ds.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()), 0);
  return out;
}

json GroundTruth(const std::string& task) {
  std::ifstream f(OutDir() + "/ground_truth/" + task + ".json");
  return json::parse(f);
}

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};

std::unique_ptr<mjModel, ModelDeleter> LoadModelFile(const std::string& xml) {
  const std::string path = OutDir() + "/model_file.xml";
  std::ofstream(path) << xml;
  char err[500] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof(err));
  EXPECT_NE(m, nullptr) << err;
  return std::unique_ptr<mjModel, ModelDeleter>(m);
}

TEST_F(SimHdf5, LiberoLayoutReadsBack) {
  H5 file{H5Fopen((OutDir() + "/libero/pick_place_demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
          H5Fclose};
  ASSERT_GE(file.id, 0);
  H5 data{H5Gopen2(file.id, "data", H5P_DEFAULT), H5Gclose};
  ASSERT_GE(data.id, 0);
  const json info = json::parse(Utf8Attr(data.id, "problem_info"));
  EXPECT_EQ(info["language_instruction"], "put the red cube in the basket");
  EXPECT_EQ(Utf8Attr(data.id, "macros_image_convention"), "opengl");
  EXPECT_EQ(Utf8Attr(data.id, "bddl_file_name"), "put_the_red_cube_in_the_basket.bddl");
  const std::string bddl = Utf8Attr(data.id, "bddl_file_content");
  for (const char* s : {"(:objects", "(:fixtures", "(:obj_of_interest", "(:language"}) {
    EXPECT_NE(bddl.find(s), std::string::npos) << s;
  }
  EXPECT_TRUE(json::parse(Utf8Attr(data.id, "env_args")).contains("env_name"));

  for (int i = 0; i < 2; ++i) {
    const std::string demo = "demo_" + std::to_string(i);
    H5 g{H5Gopen2(data.id, demo.c_str(), H5P_DEFAULT), H5Gclose};
    ASSERT_GE(g.id, 0) << demo;
    const auto states = Dims(g.id, "states");
    ASSERT_EQ(states.size(), 2u);
    const hsize_t T = states[0];
    EXPECT_EQ(Dims(g.id, "actions"), (std::vector<hsize_t>{T, 7}));
    EXPECT_EQ(Dims(g.id, "robot_states"), (std::vector<hsize_t>{T, 9}));
    EXPECT_EQ(Dims(g.id, "rewards"), (std::vector<hsize_t>{T}));
    EXPECT_EQ(Dims(g.id, "dones"), (std::vector<hsize_t>{T}));
    const std::vector<hsize_t> image = {T, kImageSize, kImageSize, 3};
    EXPECT_EQ(Dims(g.id, "obs/agentview_rgb"), image);
    EXPECT_EQ(Dims(g.id, "obs/eye_in_hand_rgb"), image);
    EXPECT_EQ(Dims(g.id, "obs/ee_pos"), (std::vector<hsize_t>{T, 3}));
    EXPECT_EQ(Dims(g.id, "obs/ee_ori"), (std::vector<hsize_t>{T, 3}));
    EXPECT_EQ(Dims(g.id, "obs/gripper_states"), (std::vector<hsize_t>{T, 2}));
    EXPECT_EQ(Dims(g.id, "obs/joint_states"), (std::vector<hsize_t>{T, 4}));
    const std::string model_file = Utf8Attr(g.id, "model_file");
    auto m = LoadModelFile(model_file);
    ASSERT_TRUE(m);
    EXPECT_EQ(states[1], static_cast<hsize_t>(1 + m->nq + m->nv));
    // init_state = states[0]
    H5 attr{H5Aopen(g.id, "init_state", H5P_DEFAULT), H5Aclose};
    ASSERT_GE(attr.id, 0);
    std::vector<double> init(states[1]);
    ASSERT_GE(H5Aread(attr.id, H5T_NATIVE_DOUBLE, init.data()), 0);
    const auto rows = Read<double>(g.id, "states", H5T_NATIVE_DOUBLE);
    EXPECT_TRUE(std::equal(init.begin(), init.end(), rows.begin()));
  }
}

TEST_F(SimHdf5, LiberoImagesAreBottomUpAndRobomimicUpright) {
  H5 lib{H5Fopen((OutDir() + "/libero/pick_place_demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
         H5Fclose};
  H5 rm{H5Fopen((OutDir() + "/robomimic/pick_place.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
        H5Fclose};
  ASSERT_GE(lib.id, 0);
  ASSERT_GE(rm.id, 0);
  H5 rm_data{H5Gopen2(rm.id, "data", H5P_DEFAULT), H5Gclose};
  EXPECT_TRUE(json::parse(Utf8Attr(rm_data.id, "env_args")).contains("env_kwargs"));
  const auto bottom_up = Read<uint8_t>(lib.id, "data/demo_0/obs/agentview_rgb", H5T_NATIVE_UINT8);
  const auto upright = Read<uint8_t>(rm.id, "data/demo_0/obs/agentview_image", H5T_NATIVE_UINT8);
  ASSERT_EQ(bottom_up.size(), upright.size());
  const int S = kImageSize;
  const size_t row = S * 3;
  bool flipped = true, identical = true;
  for (int y = 0; y < S; ++y) {
    for (size_t x = 0; x < row; ++x) {
      flipped = flipped && bottom_up[y * row + x] == upright[(S - 1 - y) * row + x];
      identical = identical && bottom_up[y * row + x] == upright[y * row + x];
    }
  }
  EXPECT_TRUE(flipped);
  EXPECT_FALSE(identical);
  // Upright means the red cube appears where the camera model projects its true position.
  const json gt = GroundTruth("pick_place");
  const json& cam = gt["demos"][0]["cameras"][0];
  ASSERT_EQ(cam["name"], "agentview");
  const json& pose = gt["demos"][0]["frames"]["world_from_entity"][0][0];  // red_cube_1
  ASSERT_EQ(gt["entities"][0]["name"], "red_cube_1");
  CameraModel model;
  model.fx = cam["fx"];
  model.fy = cam["fy"];
  model.cx = cam["cx"];
  model.cy = cam["cy"];
  const json& cw = gt["demos"][0]["frames"]["cam_from_world"][0][0];
  for (int k = 0; k < 9; ++k) model.cam_from_world_rotation[k] = cw[k];
  for (int k = 0; k < 3; ++k) model.cam_from_world_translation[k] = cw[9 + k];
  const double p[3] = {pose[0], pose[1], pose[2]};
  double u, v;
  ASSERT_TRUE(model.Project(p, &u, &v));
  ASSERT_TRUE(u >= 0 && u < S && v >= 0 && v < S);
  const uint8_t* px = &upright[static_cast<int>(v) * row + static_cast<int>(u) * 3];
  EXPECT_GT(px[0], 120) << "red";
  EXPECT_LT(px[1], 80);
  EXPECT_LT(px[2], 80);
}

TEST_F(SimHdf5, ModelFileReproducesStatesAndGroundTruthPoses) {
  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    SCOPED_TRACE(task);
    const json gt = GroundTruth(task);
    H5 file{
        H5Fopen((OutDir() + "/libero/" + task + "_demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
        H5Fclose};
    ASSERT_GE(file.id, 0);
    for (int i = 0; i < 2; ++i) {
      const std::string demo = "data/demo_" + std::to_string(i);
      H5 g{H5Gopen2(file.id, demo.c_str(), H5P_DEFAULT), H5Gclose};
      auto m = LoadModelFile(Utf8Attr(g.id, "model_file"));
      ASSERT_TRUE(m);
      mjData* d = mj_makeData(m.get());
      const auto states = Read<double>(g.id, "states", H5T_NATIVE_DOUBLE);
      const size_t dim = 1 + m->nq + m->nv;
      const size_t T = states.size() / dim;
      const json& frames = gt["demos"][i]["frames"];
      ASSERT_EQ(frames["world_from_entity"].size(), T);
      for (size_t t = 0; t < T; t += 7) {
        const double* row = &states[t * dim];
        d->time = row[0];
        mju_copy(d->qpos, row + 1, m->nq);
        mju_copy(d->qvel, row + 1 + m->nq, m->nv);
        mj_forward(m.get(), d);
        // mj_forward re-normalises free-joint quaternions in place: equal up to rounding.
        for (int k = 0; k < m->nq; ++k) ASSERT_NEAR(d->qpos[k], row[1 + k], 1e-12) << "qpos " << k;
        for (size_t e = 0; e < gt["entities"].size(); ++e) {
          const std::string body = gt["entities"][e]["root_body"];
          const int b = mj_name2id(m.get(), mjOBJ_BODY, body.c_str());
          ASSERT_GE(b, 0) << body;
          const json& pose = frames["world_from_entity"][t][e];
          for (int k = 0; k < 3; ++k) EXPECT_NEAR(d->xpos[3 * b + k], pose[k].get<double>(), 1e-9);
          for (int k = 0; k < 4; ++k) {
            EXPECT_NEAR(d->xquat[4 * b + k], pose[3 + k].get<double>(), 1e-9);
          }
        }
        for (size_t a = 0; a < gt["end_effectors"].size(); ++a) {
          const std::string site = gt["end_effectors"][a]["site"];
          const int s = mj_name2id(m.get(), mjOBJ_SITE, site.c_str());
          const json& pose = frames["world_from_ee"][t][a];
          for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(d->site_xpos[3 * s + k], pose[k].get<double>(), 1e-9);
          }
        }
      }
      mj_deleteData(d);
    }
  }
}

TEST_F(SimHdf5, GoalObjectsAreRenderedWhereTheTruthSays) {
  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    SCOPED_TRACE(task);
    const json gt = GroundTruth(task);
    H5 file{
        H5Fopen((OutDir() + "/libero/" + task + "_demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
        H5Fclose};
    H5 g{H5Gopen2(file.id, "data/demo_0", H5P_DEFAULT), H5Gclose};
    auto m = LoadModelFile(Utf8Attr(g.id, "model_file"));
    ASSERT_TRUE(m);
    mjData* d = mj_makeData(m.get());
    auto renderer = Renderer::Create(m.get());
    ASSERT_TRUE(renderer.ok()) << renderer.status().message();
    const json& frames = gt["demos"][0]["frames"];
    const int T = gt["demos"][0]["num_frames"];
    // Read the truth's goal mask for the agentview.
    const std::string mask_file = OutDir() + "/ground_truth/" +
                                  gt["demos"][0]["cameras"][0]["goal_mask_file"].get<std::string>();
    std::ifstream mf(mask_file, std::ios::binary);
    std::vector<char> npy((std::istreambuf_iterator<char>(mf)), {});
    const size_t header = 10 + (static_cast<uint8_t>(npy[8]) | (static_cast<uint8_t>(npy[9]) << 8));
    const size_t pixels = static_cast<size_t>(kImageSize) * kImageSize;
    ASSERT_EQ(npy.size(), header + T * pixels);
    int checked = 0;
    for (int t : {0, T / 2}) {
      // Set the state from the ground-truth poses only (entity roots and gripper joints come
      // from qpos; here qpos is rebuilt from world_from_entity for the free objects).
      const auto states = Read<double>(g.id, "states", H5T_NATIVE_DOUBLE);
      const size_t dim = 1 + m->nq + m->nv;
      mju_copy(d->qpos, &states[t * dim + 1], m->nq);
      for (size_t e = 0; e < gt["entities"].size(); ++e) {
        const std::string body = gt["entities"][e]["root_body"];
        const int b = mj_name2id(m.get(), mjOBJ_BODY, body.c_str());
        const int j = m->body_jntadr[b];
        if (j < 0 || m->jnt_type[j] != mjJNT_FREE) continue;
        const json& pose = frames["world_from_entity"][t][e];
        for (int k = 0; k < 7; ++k) d->qpos[m->jnt_qposadr[j] + k] = pose[k];
      }
      mj_forward(m.get(), d);
      RenderRequest req;
      req.camera = "agentview";
      req.segmentation = true;
      auto view = (*renderer)->Render(m.get(), d, req);
      ASSERT_TRUE(view.ok()) << view.status().message();
      auto cam = GetCameraModel(m.get(), d, "agentview");
      ASSERT_TRUE(cam.ok());
      int agree = 0;
      for (size_t px = 0; px < pixels; ++px) {
        const int geom = view->geom_id[px];
        bool relevant = false;
        if (geom >= 0) {
          const int root = m->body_rootid[m->geom_bodyid[geom]];
          for (const json& e : gt["entities"]) {
            relevant = relevant ||
                       (e["relevant"].get<bool>() &&
                        e["root_body"].get<std::string>() == mj_id2name(m.get(), mjOBJ_BODY, root));
          }
        }
        agree += relevant == (npy[header + t * pixels + px] != 0);
      }
      EXPECT_GE(agree, static_cast<int>(0.995 * pixels)) << "goal mask vs re-render, frame " << t;
      for (size_t e = 0; e < gt["entities"].size(); ++e) {
        if (!gt["entities"][e]["relevant"].get<bool>()) continue;
        const std::string body = gt["entities"][e]["root_body"];
        const int b = mj_name2id(m.get(), mjOBJ_BODY, body.c_str());
        const json& pose = frames["world_from_entity"][t][e];
        const double p[3] = {pose[0], pose[1], pose[2]};
        double u, v;
        ASSERT_TRUE(cam->Project(p, &u, &v)) << body;
        ASSERT_TRUE(u >= 1 && u < kImageSize - 1 && v >= 1 && v < kImageSize - 1) << body;
        bool seen = false;  // the entity's own geoms cover the projected centre (3x3 window)
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            const int geom =
                view->geom_id[(static_cast<int>(v) + dy) * kImageSize + static_cast<int>(u) + dx];
            seen = seen || (geom >= 0 && m->body_rootid[m->geom_bodyid[geom]] == b);
          }
        }
        EXPECT_TRUE(seen) << body << " at frame " << t << " pixel (" << u << ", " << v << ")";
        ++checked;
      }
    }
    EXPECT_GT(checked, 0);
    mj_deleteData(d);
  }
}

TEST_F(SimHdf5, RobosuiteRawLayoutAndSuccessFlags) {
  H5 file{
      H5Fopen((OutDir() + "/robosuite/pick_place/demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
      H5Fclose};
  ASSERT_GE(file.id, 0);
  H5 data{H5Gopen2(file.id, "data", H5P_DEFAULT), H5Gclose};
  for (const char* a : {"date", "env", "repository_version"})
    EXPECT_FALSE(Utf8Attr(data.id, a).empty());
  EXPECT_TRUE(json::parse(Utf8Attr(data.id, "env_info")).is_object());
  H5 g{H5Gopen2(data.id, "demo_1", H5P_DEFAULT), H5Gclose};
  ASSERT_GE(g.id, 0);
  EXPECT_FALSE(Utf8Attr(g.id, "model_file").empty());
  H5 lib{H5Fopen((OutDir() + "/libero/pick_place_demo.hdf5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT),
         H5Fclose};
  EXPECT_EQ(Read<double>(g.id, "states", H5T_NATIVE_DOUBLE),
            Read<double>(lib.id, "data/demo_0/states", H5T_NATIVE_DOUBLE));
  EXPECT_EQ(Dims(g.id, "actions"), Dims(lib.id, "data/demo_0/actions"));

  for (const std::string task : {"pick_place", "bimanual_insert"}) {
    const json gt = GroundTruth(task);
    EXPECT_EQ(gt["schema_version"], 1);
    ASSERT_EQ(gt["demos"].size(), 2u);
    EXPECT_TRUE(gt["demos"][0]["success"].get<bool>()) << task;
    EXPECT_FALSE(gt["demos"][1]["success"].get<bool>()) << task;
    EXPECT_TRUE(gt["demos"][1]["scripted_failure"].get<bool>()) << task;
    const std::string expected = task == "pick_place" ? "red_cube_1" : "tube_1";
    for (int i = 0; i < 2; ++i) EXPECT_EQ(gt["demos"][i]["first_contact"]["entity"], expected);
    EXPECT_FALSE(gt["demos"][0]["contact_events"].empty());
  }
}

}  // namespace
}  // namespace giftprep::samples

namespace giftprep::samples {
namespace {

std::string Slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), {});
}

TEST(SimGenerator, SameSeedGivesIdenticalFiles) {
  const std::string base = testing::TempDir() + "/giftprep_sim_determinism";
  fs::remove_all(base);
  for (const char* run : {"a", "b"}) {
    GeneratorOptions options;
    options.out_dir = base + "/" + run;
    options.seed = 7;
    options.tasks = {"open_drawer"};
    options.demos_per_task = 2;
    options.render = false;
    options.rgbd = false;  // the RGB-D writer's determinism is tested in samples/rgbd_writer
    ASSERT_TRUE(Generate(options).ok());
  }
  int files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(base + "/a")) {
    if (!entry.is_regular_file()) continue;
    const fs::path rel = fs::relative(entry.path(), base + "/a");
    EXPECT_EQ(Slurp(entry.path()), Slurp(base + "/b/" + rel.string())) << rel;
    ++files;
  }
  EXPECT_EQ(files, 5);  // libero, its BDDL, robomimic, robosuite, ground truth
  fs::remove_all(base);
}

TEST(SimGenerator, UnknownTaskFailsBeforeWritingAnything) {
  const std::string base = testing::TempDir() + "/giftprep_sim_bad_task";
  fs::remove_all(base);
  GeneratorOptions options;
  options.out_dir = base;
  options.tasks = {"pick_place", "juggle"};
  auto out = Generate(options);
  ASSERT_FALSE(out.ok());
  EXPECT_EQ(out.status().code(), StatusCode::kInvalidInput);
  EXPECT_NE(out.status().message().find("--tasks"), std::string::npos);
  EXPECT_NE(out.status().message().find("juggle"), std::string::npos);
  EXPECT_FALSE(fs::exists(base));
}

}  // namespace
}  // namespace giftprep::samples

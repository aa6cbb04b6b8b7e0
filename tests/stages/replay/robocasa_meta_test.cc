#include "stages/replay/robocasa_meta.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "stages/replay/model_loader.h"

namespace giftprep::replay {
namespace {

// An ep_meta in the key layout RoboCasa's Kitchen.get_ep_meta writes (values shortened).
constexpr const char* kEpMeta = R"({
  "layout_id": 3, "style_id": 7,
  "object_cfgs": [
    {"name": "distr_counter", "type": "object", "info": {"cat": "can", "mjcf_path": "/x/can.xml"}},
    {"name": "obj", "type": "object", "placement": {"fixture": "counter_main_main_group"},
     "info": {"cat": "kettle_electric", "groups": ["all"], "mjcf_path": "/x/kettle.xml"}},
    {"name": "obj_container", "type": "object", "info": {"cat": "plate"}}
  ],
  "fixtures": {"counter_main_main_group": {"cls": "Counter"}, "sink_main": {"cls": "Sink"},
               "stove_main": {"cls": "Stove"}},
  "gen_textures": {},
  "lang": "pick the {obj_lang} and place it on the {obj_container}",
  "fixture_refs": {"counter": "counter_main_main_group", "sink": "sink_main"},
  "cam_configs": {
    "robot0_agentview_left": {"pos": [-0.5, 0.3, 1.2], "quat": [0.6, 0.4, -0.4, -0.6]},
    "robot0_eye_in_hand": {"pos": [0.05, 0, 0], "quat": [0, 0.707, 0.707, 0],
                           "parent_body": "robot0_right_hand",
                           "camera_attribs": {"fovy": "75"}}
  },
  "init_robot_base_pos": [0, 0, 0], "init_robot_base_ori": [0, 0, 1.57]
})";

TEST(RoboCasaMeta, InstructionEntitiesAndCameras) {
  auto meta = ParseRoboCasaEpMeta(kEpMeta, "ep_meta.json");
  ASSERT_TRUE(meta.ok()) << meta.status().message();
  EXPECT_EQ(meta->instruction, "pick the electric kettle and place it on the plate");
  EXPECT_TRUE(meta->warnings.empty());
  ASSERT_EQ(meta->entities.size(), 6u);
  // Target first, then its container and the referenced fixtures, then the rest.
  const char* names[] = {"obj",       "obj_container", "counter_main_main_group",
                         "sink_main", "distr_counter", "stove_main"};
  const bool relevant[] = {true, true, true, true, false, false};
  for (size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(meta->entities[i].name, names[i]) << i;
    EXPECT_EQ(meta->entities[i].relevant, relevant[i]) << names[i];
  }
  EXPECT_EQ(meta->entities[0].kind, "object");
  EXPECT_EQ(meta->entities[0].category, "kettle_electric");
  EXPECT_EQ(meta->entities[2].kind, "fixture");
  EXPECT_EQ(meta->entities[5].category, "Stove");
  ASSERT_EQ(meta->cameras.size(), 2u);
  EXPECT_EQ(meta->cameras[0].name, "robot0_agentview_left");
  EXPECT_EQ(meta->cameras[0].parent_body, "");
  EXPECT_DOUBLE_EQ(meta->cameras[0].pos[2], 1.2);
  EXPECT_EQ(meta->cameras[1].parent_body, "robot0_right_hand");
  EXPECT_DOUBLE_EQ(meta->cameras[1].quat_wxyz[1], 0.707);
  ASSERT_EQ(meta->cameras[1].attributes.size(), 1u);
  EXPECT_EQ(meta->cameras[1].attributes[0].second, "75");
}

TEST(RoboCasaMeta, ObjectLanguageNames) {
  EXPECT_EQ(RoboCasaObjectLang("kettle_non_electric"), "kettle");
  EXPECT_EQ(RoboCasaObjectLang("salt_and_pepper_shaker"), "salt/pepper shaker");
  EXPECT_EQ(RoboCasaObjectLang("cutting_board"), "cutting board");
}

TEST(RoboCasaMeta, UnresolvedPlaceholderIsKeptWithWarning) {
  auto meta = ParseRoboCasaEpMeta(
      R"({"lang": "open the {door_lang}", "object_cfgs": [{"name": "obj", "info": {"cat": "cup"}}]})",
      "m.json");
  ASSERT_TRUE(meta.ok()) << meta.status().message();
  EXPECT_EQ(meta->instruction, "open the {door_lang}");
  ASSERT_EQ(meta->warnings.size(), 1u);
  EXPECT_NE(meta->warnings[0].find("{door_lang}"), std::string::npos);
}

TEST(RoboCasaMeta, BadInputsNameTheKey) {
  struct Case {
    const char* text;
    const char* expect;
  } cases[] = {
      {"not json", "m.json: ep_meta is not JSON"},
      {"[1, 2]", "not a JSON object"},
      {R"({"object_cfgs": {"name": "obj"}})", "object_cfgs: expected an array"},
      {R"({"object_cfgs": [{"info": {}}]})", "name"},
      {R"({"cam_configs": {"c": {"pos": [1, 2], "quat": [1, 0, 0, 0]}}})",
       "cam_configs.c.pos: expected 3 numbers, found 2"},
      {R"({"cam_configs": {"c": {"pos": [1, 2, 3], "quat": "1 0 0 0"}}})", "cam_configs.c.quat"},
      {R"({"cam_configs": {"c": {"pos": [1, 2, 3], "quat": [1, 0, 0, 0], "camera_attribs": 5}}})",
       "camera_attribs"},
      {R"({"fixture_refs": ["sink"]})", "fixture_refs: expected an object"},
  };
  for (const Case& c : cases) {
    auto meta = ParseRoboCasaEpMeta(c.text, "m.json");
    ASSERT_FALSE(meta.ok()) << c.text;
    EXPECT_EQ(meta.status().code(), StatusCode::kInvalidInput) << c.text;
    EXPECT_NE(meta.status().message().find(c.expect), std::string::npos)
        << c.text << " -> " << meta.status().message();
  }
}

constexpr const char* kModel = R"(<mujoco model="t">
  <worldbody>
    <camera name="existing" pos="0 0 1" fovy="45"/>
    <body name="robot0_right_hand" pos="0 0 1">
      <geom type="sphere" size="0.05"/>
      <camera name="robot0_eye_in_hand" mode="fixed" pos="0 0 0" fovy="50"/>
    </body>
  </worldbody>
</mujoco>)";

ModelLoadOptions Options(std::vector<CameraPlacement> cameras) {
  ModelLoadOptions o;
  o.asset_roots = {std::filesystem::temp_directory_path().string()};
  o.cameras = std::move(cameras);
  return o;
}

TEST(RoboCasaCameras, PlacedAsRoboCasaDoes) {
  CameraPlacement eye{
      "robot0_eye_in_hand", {0.1, 0.2, 0.3}, {0, 1, 0, 0}, "robot0_right_hand", {{"fovy", "75"}}};
  CameraPlacement left{"robot0_agentview_left", {1, 2, 3}, {1, 0, 0, 0}, "", {}};
  CameraPlacement sensor{
      "sensor_cam",
      {0, 0, 2},
      {1, 0, 0, 0},
      "",
      {{"sensorsize", "0.01 0.01"}, {"focalpixel", "100 100"}, {"resolution", "128 128"}}};
  CameraPlacement absent{
      "robot0_agentview_center", {0, 0, 0}, {1, 0, 0, 0}, "mobilebase0_support", {}};
  auto loaded = LoadModel(kModel, Options({eye, left, sensor, absent}), "model.xml.gz");
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  EXPECT_EQ(loaded->CameraNames(), (std::vector<std::string>{"existing", "robot0_agentview_left",
                                                             "sensor_cam", "robot0_eye_in_hand"}));
  EXPECT_NEAR(*loaded->CameraFovyDegrees("robot0_eye_in_hand"), 75, 1e-9);
  // The parent body lacking: skipped with a warning, as RoboCasa skips it.
  bool warned = false;
  for (const auto& w : loaded->warnings()) {
    warned = warned || w.find("mobilebase0_support") != std::string::npos;
  }
  EXPECT_TRUE(warned);
  EXPECT_NE(loaded->patched_xml().find("pos=\"0.1 0.2 0.3\""), std::string::npos);
}

TEST(RoboCasaCameras, ASensorSizeReplacesTheRecordedFieldOfView) {
  CameraPlacement eye{
      "robot0_eye_in_hand",
      {0, 0, 0},
      {1, 0, 0, 0},
      "robot0_right_hand",
      {{"sensorsize", "0.01 0.01"}, {"focalpixel", "100 100"}, {"resolution", "128 128"}}};
  auto loaded = LoadModel(kModel, Options({eye}), "model.xml.gz");
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  EXPECT_EQ(loaded->patched_xml().find("fovy=\"50\""), std::string::npos);
}

TEST(RoboCasaCameras, CameraUnderAnotherParentIsKeptWhereItIs) {
  CameraPlacement moved{"existing", {0, 0, 0}, {1, 0, 0, 0}, "robot0_right_hand", {}};
  auto loaded = LoadModel(kModel, Options({moved}), "model.xml.gz");
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  EXPECT_NE(loaded->patched_xml().find("<camera name=\"existing\" pos=\"0 0 1\""),
            std::string::npos)
      << loaded->patched_xml();
  ASSERT_EQ(loaded->warnings().size(), 1u);
  EXPECT_NE(loaded->warnings()[0].find("camera \"existing\" is in the model, but not under body "
                                       "\"robot0_right_hand\""),
            std::string::npos)
      << loaded->warnings()[0];
}

TEST(RoboCasaCameras, PlacedWithItsQuaternionUnderItsParent) {
  CameraPlacement eye{
      "robot0_eye_in_hand", {0, 0, 0.25}, {0.5, 0.5, -0.5, -0.5}, "robot0_right_hand", {}};
  auto loaded = LoadModel(kModel, Options({eye}), "model.xml.gz");
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  const std::string& xml = loaded->patched_xml();
  const size_t body = xml.find("<body name=\"robot0_right_hand\"");
  const size_t cam = xml.find("name=\"robot0_eye_in_hand\"");
  ASSERT_NE(body, std::string::npos);
  ASSERT_NE(cam, std::string::npos);
  EXPECT_GT(cam, body);
  EXPECT_LT(cam, xml.find("</body>", body));
  EXPECT_NE(xml.find("quat=\"0.5 0.5 -0.5 -0.5\"", body), std::string::npos) << xml;
}

TEST(RoboCasaMeta, MalformedValuesAreErrorsNotExceptions) {
  const char* cases[] = {
      R"({"fixtures": {"sink": {"cls": 1}}})",  // kept with no category
      R"({"cam_configs": {"c": {"pos": [1, 2, 3], "quat": [1, 0, 0, 0],
                                "camera_attribs": {"fovy": [[60]]}}}})",
      R"({"object_cfgs": [{"name": "obj", "info": {"cat": 5}}]})",
  };
  for (const char* text : cases) {
    StatusOr<RoboCasaEpisodeMeta> meta = RoboCasaEpisodeMeta{};
    EXPECT_NO_THROW(meta = ParseRoboCasaEpMeta(text, "m.json")) << text;
  }
  auto fixture = ParseRoboCasaEpMeta(R"({"fixtures": {"sink": {"cls": 1}}})", "m.json");
  ASSERT_TRUE(fixture.ok());
  EXPECT_EQ(fixture->entities.at(0).category, "");
  std::string deep = R"({"layout_id": )";
  for (int i = 0; i < 100000; ++i) deep += "[";
  for (int i = 0; i < 100000; ++i) deep += "]";
  deep += "}";
  auto nested = ParseRoboCasaEpMeta(deep, "m.json");
  ASSERT_FALSE(nested.ok());
  EXPECT_NE(nested.status().message().find("m.json: ep_meta nests deeper than 32 levels"),
            std::string::npos);
}

}  // namespace
}  // namespace giftprep::replay

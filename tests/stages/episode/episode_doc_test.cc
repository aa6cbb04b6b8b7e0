// The episode document: what one writer writes, the one reader reads back; every missing or
// mistyped field is an error naming the file and the key.
#include "stages/episode/episode_doc.h"

#include <gtest/gtest.h>

#include "pipeline/json_file.h"

namespace giftprep::episode {
namespace {

using nlohmann::json;

EpisodeDoc SampleDoc() {
  EpisodeDoc d;
  d.episode_id = "real/pick/ep_0";
  d.source = {"rgbd/pick/ep_0/episode.json", "abc", "rgbd_episode", "ep_0", "", 3, "upright"};
  d.fps = 30;
  d.success_from = "none";
  d.filters = {false, false, std::nullopt, 3, 3};
  d.instruction = "pick the cube";
  d.entities_from = "episode.json objects";
  EntityDoc cube;
  cube.name = "cube";
  cube.instance_id = 1;
  cube.relevant = true;
  cube.mesh = "meshes/cube.obj";
  cube.mesh_digest = "d1";
  cube.symmetry = {"discrete", std::array<double, 3>{0, 0, 1}, 4};
  cube.role_hints = {"anchor"};
  cube.mask_id = 7;
  cube.visible_frames = 3;
  d.entities.push_back(cube);
  EntityDoc hand;
  hand.name = "hand";
  hand.kind = EntityKind::kEndEffector;
  hand.instance_id = 2;
  hand.arm = "right";
  d.entities.push_back(hand);
  d.end_effectors.push_back({"hand", "right", "parallel", "", {}, "", "", 1});
  d.first_contact = FirstContactDoc{"cube", {1, 2, "hand"}};
  d.contacts_known = false;
  d.poses_from = PosesFrom::kObjectPoses;
  CameraDoc cam;
  cam.name = "wrist";
  cam.width = 64;
  cam.height = 48;
  cam.K = {50, 0, 31.5, 0, 50, 23.5, 0, 0, 1};
  cam.distortion = {0.1, -0.02, 0, 0, 0};
  cam.pixel_centres = PixelCentres::kInteger;
  cam.image_check = {{"skipped", "no reference"}};
  d.cameras.push_back(cam);
  d.depth = {{"depth_scale", 0.001}};
  return d;
}

TEST(EpisodeDoc, WhatIsWrittenReadsBackTheSame) {
  const json written = ToJson(SampleDoc());
  auto read = ParseEpisodeDoc(written, "episode.json");
  ASSERT_TRUE(read.ok()) << read.status().message();
  EXPECT_EQ(ToJson(*read), written);
  EXPECT_EQ(read->cameras[0].pixel_centres, PixelCentres::kInteger);
  EXPECT_EQ(read->entities[0].symmetry.order, 4);
  EXPECT_EQ(read->first_contact->contact.source_frame, 2);
  EXPECT_EQ(read->NumSceneEntities(), 1u);
  EXPECT_EQ(written["schema_version"], kEpisodeSchemaVersion);
  EXPECT_EQ(written["files"], (json{{"frames", kFramesFile}, {"views", kViewsFile}}));
}

TEST(EpisodeDoc, EveryEntityAndCameraHasTheSameKeysWhateverItsSource) {
  EpisodeDoc sim = SampleDoc();
  sim.entities[0] = EntityDoc{};
  sim.entities[0].name = "cube";
  sim.entities[0].instance_id = 1;
  sim.cameras[0].fovy_deg = 45;
  const json a = ToJson(SampleDoc());
  const json b = ToJson(sim);
  for (const auto& [key, value] : a["entities"][0].items()) {
    EXPECT_TRUE(b["entities"][0].contains(key)) << key;
  }
  EXPECT_EQ(a["entities"][0].size(), b["entities"][0].size());
  EXPECT_EQ(a["cameras"][0].size(), b["cameras"][0].size());
}

void ExpectError(const json& doc, const std::string& fragment) {
  auto read = ParseEpisodeDoc(doc, "out/ingest/x/episode.json");
  ASSERT_FALSE(read.ok()) << "expected an error containing " << fragment;
  EXPECT_NE(read.status().message().find(fragment), std::string::npos) << read.status().message();
  EXPECT_EQ(read.status().message().rfind("out/ingest/x/episode.json: ", 0), 0u)
      << read.status().message();
}

TEST(EpisodeDoc, AMissingKeyIsNamedWithItsPath) {
  json j = ToJson(SampleDoc());
  j["cameras"][0].erase("width");
  ExpectError(j, "cameras[0].width: required key is missing");
  j = ToJson(SampleDoc());
  j["filters"].erase("kept_frames");
  ExpectError(j, "filters.kept_frames: required key is missing");
}

TEST(EpisodeDoc, AMistypedFieldIsNamedWithBothTypes) {
  json j = ToJson(SampleDoc());
  j["entities"][0]["instance_id"] = "one";
  ExpectError(j, "entities[0].instance_id: expected an integer, got string");
  j = ToJson(SampleDoc());
  j["cameras"][0]["K"][1] = {1, 2};
  ExpectError(j, "cameras[0].K: expected a 3x3 array of numbers");
  j = ToJson(SampleDoc());
  j["entities"] = 5;
  ExpectError(j, "entities: expected an array, got number");
}

TEST(EpisodeDoc, AnOlderVersionAsksForARebuild) {
  json j = ToJson(SampleDoc());
  j["schema_version"] = 1;
  ExpectError(j, "schema_version: 1 is not 2");
  j["schema"] = "giftprep.goal_masks";
  j["schema_version"] = 2;
  ExpectError(j, "schema: 'giftprep.goal_masks' is not giftprep.episode");
}

TEST(EpisodeDoc, StructureRulesAreChecked) {
  json j = ToJson(SampleDoc());
  j["entities"][1]["instance_id"] = 5;
  ExpectError(j, "entities[1].instance_id: 5 must be the index + 1 (2)");
  j = ToJson(SampleDoc());
  std::swap(j["entities"][0], j["entities"][1]);
  j["entities"][0]["instance_id"] = 1;
  j["entities"][1]["instance_id"] = 2;
  ExpectError(j, "end effectors come last");
  j = ToJson(SampleDoc());
  j["end_effectors"][0]["entity_index"] = 0;
  ExpectError(j, "end_effectors[0].entity_index: 0 must be 1");
  j = ToJson(SampleDoc());
  j["cameras"].push_back(j["cameras"][0]);
  ExpectError(j, "cameras: 'wrist' appears twice");
}

TEST(EpisodeDoc, SymmetryIsValidated) {
  EXPECT_TRUE(ParseSymmetry(nullptr, "s").ok());
  auto bad = ParseSymmetry(json{{"type", "discrete"}, {"order", 1}}, "objects[0].symmetry");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("objects[0].symmetry: order: 1 must be >= 2"),
            std::string::npos)
      << bad.status().message();
  EXPECT_FALSE(ParseSymmetry(json{{"type", "helical"}}, "s").ok());
  EXPECT_FALSE(ParseSymmetry(json{{"type", "continuous"}, {"axis", {0, 0, 0}}}, "s").ok());
  EXPECT_FALSE(ParseSymmetry(json{{"type", "continuous"}, {"axis", {0, 1}}}, "s").ok());
}

TEST(EpisodeDoc, WorkspaceRelativePaths) {
  EXPECT_EQ(WorkspaceRelative("/ws/data/a.hdf5", "/ws"), "data/a.hdf5");
  EXPECT_EQ(WorkspaceRelative("/elsewhere/a.hdf5", "/ws"), "/elsewhere/a.hdf5");
  EXPECT_EQ(WorkspaceRelative("/ws/a.hdf5", ""), "/ws/a.hdf5");
}

TEST(JsonFields, IntegersOutOfRangeAndWrongTypesAreErrors) {
  const json j = {{"big", 70000}, {"neg", -1}, {"list", {1, "x"}}, {"n", nullptr}};
  JsonFields f(j, "f.json");
  EXPECT_EQ(f.Get<uint16_t>("big"), 0);
  EXPECT_NE(f.status().message().find("f.json: big: the integer 70000 is out of range"),
            std::string::npos)
      << f.status().message();
  JsonFields g(j, "f.json");
  (void)g.Get<uint32_t>("neg");
  EXPECT_FALSE(g.status().ok());
  JsonFields h(j, "f.json");
  (void)h.Get<std::vector<int>>("list");
  EXPECT_NE(h.status().message().find("list[1]: expected an integer, got string"),
            std::string::npos)
      << h.status().message();
  JsonFields k(j, "f.json");
  EXPECT_FALSE(k.Optional<int>("n").has_value());
  EXPECT_FALSE(k.Optional<int>("absent").has_value());
  EXPECT_TRUE(k.status().ok());
  (void)k.Get<int>("n");
  EXPECT_NE(k.status().message().find("n: expected a value, got null"), std::string::npos);
}

TEST(JsonFields, TheFirstFailureIsKept) {
  const json j = {{"a", "x"}};
  JsonFields f(j, "f.json");
  (void)f.Get<int>("a");
  (void)f.Get<int>("b");
  EXPECT_NE(f.status().message().find("a: expected an integer"), std::string::npos);
}

TEST(JsonFields, ANonObjectDocumentFailsAtOnce) {
  JsonFields f(json::array(), "f.json");
  EXPECT_NE(f.status().message().find("f.json: the document: expected an object, got array"),
            std::string::npos)
      << f.status().message();
}

}  // namespace
}  // namespace giftprep::episode

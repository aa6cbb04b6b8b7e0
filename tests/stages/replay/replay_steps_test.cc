// Replay's steps that need no simulator: the demo reader of a source kind, frame selection,
// camera choice, geom groups and the stored-image check's summary.
#include "stages/replay/replay_steps.h"

#include <gtest/gtest.h>

#include <cmath>

#include "stages/replay/demo_reader.h"
#include "stages/replay/frame_filter.h"

namespace giftprep::replay {
namespace {

TEST(DemoReader, EachSourceKindHasItsReader) {
  EXPECT_EQ(DemoSourceKinds(), (std::vector<std::string>{"sim_hdf5", "robocasa_lerobot"}));
  EpisodeRef ep;
  ep.source_path = "/nonexistent/dataset";
  ep.source = EpisodeSource::Make("robocasa", {{"kind", "lerobot"}}, {});
  auto other = ReadDemo(ep, {});
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.status().message(),
            "sources.robocasa.kind: replay has no demo reader for 'lerobot'");
  // sim_hdf5: a file listed without a demo group (it did not open as a demo file) is refused
  // with the reason it did not open.
  ep.source = EpisodeSource::Make("robocasa", {{"kind", "sim_hdf5"}}, {});
  auto no_demo = ReadDemo(ep, {});
  ASSERT_FALSE(no_demo.ok());
  EXPECT_EQ(no_demo.status().message(), "/nonexistent/dataset: no such file");
  ep.item = "demo_1";
  auto missing = ReadDemo(ep, {});
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("/nonexistent/dataset"), std::string::npos)
      << missing.status().message();
  // robocasa_lerobot: the episode's dataset folder is read first (its meta/info.json).
  ep.source = EpisodeSource::Make("rc", {{"kind", "robocasa_lerobot"}}, {});
  ep.source_path = "/nonexistent/ds/extras/episode_000003/states.npz";
  ep.item = "episode_000003";
  auto no_dataset = ReadDemo(ep, {});
  ASSERT_FALSE(no_dataset.ok());
  EXPECT_EQ(no_dataset.status().message(), "/nonexistent/ds/meta/info.json: no such file");
  ep.item = "demo_3";
  auto not_episode = ReadDemo(ep, {});
  ASSERT_FALSE(not_episode.ok());
  EXPECT_NE(not_episode.status().message().find("not an extras/episode_NNNNNN folder"),
            std::string::npos)
      << not_episode.status().message();
}

SourceFile Libero() {
  SourceFile src;
  src.cameras = {"agentview", "eye_in_hand"};
  src.camera_obs_keys = {"agentview_rgb", "eye_in_hand_rgb"};
  return src;
}

const std::vector<std::string> kModelCameras = {"frontview", "agentview", "robot0_eye_in_hand"};

TEST(ResolveViews, StoredCamerasByDefaultWithLiberosEyeInHandName) {
  auto views = ResolveViews(kModelCameras, Libero(), {}, "sources.libero", {}, "demo_0");
  ASSERT_TRUE(views.ok()) << views.status().message();
  ASSERT_EQ(views->size(), 2u);
  EXPECT_EQ((*views)[0].camera, "agentview");
  EXPECT_EQ((*views)[0].stored_key, "agentview_rgb");
  EXPECT_EQ((*views)[1].camera, "robot0_eye_in_hand");
  EXPECT_EQ((*views)[1].stored_key, "eye_in_hand_rgb");
}

TEST(ResolveViews, TheSourceEntryWinsOverReplayCameras) {
  auto views = ResolveViews(kModelCameras, Libero(), {"frontview"}, "sources.libero", {"agentview"},
                            "demo_0");
  ASSERT_TRUE(views.ok());
  ASSERT_EQ(views->size(), 1u);
  EXPECT_EQ((*views)[0].camera, "frontview");
  EXPECT_EQ((*views)[0].stored_key, "") << "no stored images of frontview";
  auto replay = ResolveViews(kModelCameras, Libero(), {}, "sources.libero", {"agentview"}, "d");
  ASSERT_TRUE(replay.ok());
  EXPECT_EQ((*replay)[0].stored_key, "agentview_rgb");
}

TEST(ResolveViews, AnUnknownCameraIsNamedWithTheFieldAndTheModelsCameras) {
  auto views = ResolveViews(kModelCameras, Libero(), {}, "sources.libero", {"birdview"}, "d0");
  ASSERT_FALSE(views.ok());
  EXPECT_EQ(views.status().code(), StatusCode::kInvalidConfig);
  EXPECT_EQ(views.status().message(),
            "replay.cameras: camera 'birdview' is not in the model of d0 (it has: frontview, "
            "agentview, robot0_eye_in_hand)");
  auto source = ResolveViews(kModelCameras, Libero(), {"x"}, "sources.libero", {}, "d0");
  ASSERT_FALSE(source.ok());
  EXPECT_EQ(source.status().message().rfind("sources.libero.cameras: camera 'x'", 0), 0u);
}

TEST(ResolveViews, WithoutStoredImagesAgentviewElseAnError) {
  auto views = ResolveViews(kModelCameras, SourceFile{}, {}, "s", {}, "d0");
  ASSERT_TRUE(views.ok());
  EXPECT_EQ((*views)[0].camera, "agentview");
  auto none = ResolveViews({"frontview"}, SourceFile{}, {}, "s", {}, "d0");
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message(), "d0: no camera to render: set replay.cameras");
}

TEST(GeomGroupsToDraw, RobosuitesRuleUnlessConfigured) {
  EXPECT_EQ(GeomGroupsToDraw({}, true),
            (std::array<bool, 6>{false, true, true, false, false, false}));
  EXPECT_EQ(GeomGroupsToDraw({}, false),
            (std::array<bool, 6>{true, true, true, false, false, false}));
  EXPECT_EQ(GeomGroupsToDraw({0, 3}, true),
            (std::array<bool, 6>{true, false, false, true, false, false}));
}

TEST(SummarizeImageCheck, TheOffsetWithTheHigherMeanWinsPerCamera) {
  const float nan = std::nanf("");
  const std::vector<ViewLayout> views = {{"agentview", "agentview_rgb"}, {"wrist", ""}};
  // [T=3, V=2]: agentview's stored image k matches the render of states[k+1] better (LIBERO
  // records obs after the step); frame 0 has no stored image before it.
  const std::array<std::vector<float>, 2> psnr = {std::vector<float>{20, nan, 22, nan, 21, nan},
                                                  std::vector<float>{nan, nan, 40, nan, 42, nan}};
  const ImageCheck check = SummarizeImageCheck(psnr, 3, views, {"", ""}, true);
  const auto& a = check.per_camera["agentview"];
  EXPECT_EQ(a["frame_offset"], 1);
  EXPECT_EQ(a["stored_image_shows"], "states[k+1]");
  EXPECT_EQ(a["frames_compared"], 2);
  EXPECT_DOUBLE_EQ(a["mean_psnr_db"].get<double>(), 41.0);
  EXPECT_DOUBLE_EQ(a["min_psnr_db"].get<double>(), 40.0);
  EXPECT_DOUBLE_EQ(a["mean_psnr_db_other_offset"].get<double>(), 21.0);
  EXPECT_EQ(check.per_camera["wrist"]["skipped"], "the source stores no images of this camera");
  EXPECT_EQ(check.psnr_best[2], 40.0f);
  EXPECT_TRUE(std::isnan(check.psnr_best[0])) << "frame 0 had no stored image at offset 1";
}

TEST(SummarizeImageCheck, SaysWhyNothingWasCompared) {
  const std::vector<ViewLayout> views = {{"agentview", "agentview_rgb"}};
  const std::array<std::vector<float>, 2> none = {std::vector<float>(2, std::nanf("")),
                                                  std::vector<float>(2, std::nanf(""))};
  EXPECT_EQ(SummarizeImageCheck(none, 2, views, {"stored 84x84x3"}, true)
                .per_camera["agentview"]["skipped"],
            "stored 84x84x3");
  EXPECT_EQ(SummarizeImageCheck(none, 2, views, {""}, false).per_camera["agentview"]["skipped"],
            "replay.compare_stored_images is false");
}

TEST(Psnr, IsCappedForIdenticalImages) {
  const std::vector<uint8_t> a = {0, 10, 20, 30};
  std::vector<uint8_t> b = a;
  EXPECT_EQ(Psnr(a.data(), b.data(), 4), kPsnrCapDb);
  b[0] = 255;  // MSE = 255^2 / 4: 10 log10(4)
  EXPECT_NEAR(Psnr(a.data(), b.data(), 4), 10 * std::log10(4.0), 1e-9);
}

TEST(SelectFrames, AnUnsuccessfulDemoIsExcludedOnlyWhenAskedTo) {
  const SuccessEvidence failed{{0, 0, 0}, {}};
  const std::vector<double> actions(3 * 7, 0.0);
  auto kept = SelectFrames(failed, actions, 3, 7, {}, "d", "d/actions");
  ASSERT_TRUE(kept.ok());
  EXPECT_EQ(kept->kept, (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(kept->success.success, false);
  FrameSelectionOptions drop;
  drop.drop_unsuccessful = true;
  auto excluded = SelectFrames(failed, actions, 3, 7, drop, "d", "d/actions");
  ASSERT_TRUE(excluded.ok());
  EXPECT_TRUE(excluded->kept.empty());
  EXPECT_EQ(excluded->excluded, "unsuccessful (rewards)");
}

TEST(SelectFrames, NoOpsAreDroppedAndErrorsNameTheField) {
  std::vector<double> actions(3 * 7, 0.0);
  actions[1 * 7 + 0] = 0.5;  // frame 1 moves
  FrameSelectionOptions noops;
  noops.drop_noops = true;
  auto kept = SelectFrames({}, actions, 3, 7, noops, "d", "d/actions");
  ASSERT_TRUE(kept.ok()) << kept.status().message();
  EXPECT_EQ(kept->kept, (std::vector<int64_t>{1}));
  auto bad_width = SelectFrames({}, std::vector<double>(3 * 5, 0.0), 3, 5, noops, "d",
                                "demo.hdf5: /data/demo_0/actions");
  ASSERT_FALSE(bad_width.ok());
  EXPECT_EQ(bad_width.status().message().rfind("demo.hdf5: /data/demo_0/actions: ", 0), 0u);
  FrameSelectionOptions rewards;
  rewards.success_from = "rewards";
  auto missing = SelectFrames({}, actions, 3, 7, rewards, "demo_0", "d/actions");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().message().rfind("demo_0: replay.success_from: ", 0), 0u);
}

}  // namespace
}  // namespace giftprep::replay

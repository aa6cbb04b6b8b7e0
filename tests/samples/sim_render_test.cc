// The reusable headless renderer: depth (linearised z-buffer) and segmentation agree with MuJoCo's
// own ray casting through the same pixels, and the camera model's projection is consistent.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include "samples/sim/demo.h"
#include "samples/sim/scene.h"
#include "stages/replay/render.h"

namespace giftprep::samples {
namespace {

TEST(SimRender, DepthAndSegmentationMatchRayCasting) {
  StatusOr<Scene> scene = BuildScene("pick_place", 9);
  ASSERT_TRUE(scene.ok());
  const std::string path = testing::TempDir() + "/sim_render_test.xml";
  std::ofstream(path) << scene->xml;
  char err[500] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof(err));
  std::remove(path.c_str());
  ASSERT_NE(m, nullptr) << err;
  mjData* d = mj_makeData(m);
  // Open the fingers (qpos0 has them closed right under the eye-in-hand camera).
  d->qpos[m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "gripper0_finger_joint1")]] = 0.04;
  d->qpos[m->jnt_qposadr[mj_name2id(m, mjOBJ_JOINT, "gripper0_finger_joint2")]] = -0.04;
  mj_forward(m, d);
  auto renderer = Renderer::Create(m);
  ASSERT_TRUE(renderer.ok()) << renderer.status().message();
  for (const std::string camera : {"agentview", "robot0_eye_in_hand"}) {
    SCOPED_TRACE(camera);
    RenderRequest req;
    req.camera = camera;
    req.depth = true;
    req.segmentation = true;
    auto view = (*renderer)->Render(m, d, req);
    ASSERT_TRUE(view.ok()) << view.status().message();
    ASSERT_EQ(view->rgb.size(), static_cast<size_t>(kImageSize * kImageSize * 3));
    auto cam = GetCameraModel(m, d, camera);
    ASSERT_TRUE(cam.ok());
    const int cam_id = mj_name2id(m, mjOBJ_CAMERA, camera.c_str());
    int compared = 0, agreeing_ids = 0;
    for (int v = 4; v < kImageSize; v += 8) {
      for (int u = 4; u < kImageSize; u += 8) {
        // Ray through the pixel centre in OpenCV camera coordinates, then in world.
        const double c[3] = {(u + 0.5 - cam->cx) / cam->fx, (v + 0.5 - cam->cy) / cam->fy, 1.0};
        double dir[3];
        for (int i = 0; i < 3; ++i) {  // R^T c
          dir[i] = 0;
          for (int j = 0; j < 3; ++j) dir[i] += cam->cam_from_world_rotation[3 * j + i] * c[j];
        }
        int geom = -1;
        const double t =
            mj_ray(m, d, d->cam_xpos + 3 * cam_id, dir, nullptr, 1, m->cam_bodyid[cam_id], &geom);
        // Background, or nearer than the near clipping plane (the closed fingers right under the
        // eye-in-hand camera are clipped by the renderer).
        if (t < m->vis.map.znear * m->stat.extent) continue;
        const size_t px = static_cast<size_t>(v) * kImageSize + u;
        // Depth along the optical axis is t (direction has unit z in camera coordinates).
        EXPECT_NEAR(view->depth[px], t, 0.003 + 0.002 * t) << "pixel " << u << "," << v;
        agreeing_ids += view->geom_id[px] == geom;
        // The hit point projects back onto the pixel centre it was cast through.
        double hit[3], pu, pv;
        for (int i = 0; i < 3; ++i) hit[i] = d->cam_xpos[3 * cam_id + i] + t * dir[i];
        ASSERT_TRUE(cam->Project(hit, &pu, &pv));
        EXPECT_NEAR(pu, u + 0.5, 1e-6);
        EXPECT_NEAR(pv, v + 0.5, 1e-6);
        ++compared;
      }
    }
    EXPECT_GT(compared, 100);
    // Pixel centres on an edge may pick the neighbour: nearly all ids agree.
    EXPECT_GE(agreeing_ids, compared * 95 / 100);
  }
  EXPECT_FALSE((*renderer)->Render(m, d, {"no_such_camera"}).ok());
  mj_deleteData(d);
  mj_deleteModel(m);
}

}  // namespace
}  // namespace giftprep::samples

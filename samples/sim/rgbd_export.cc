#include "samples/sim/rgbd_export.h"

#include <mujoco/mujoco.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <mutex>
#include <vector>

#include "samples/rgbd/depth_noise.h"
#include "samples/rgbd/episode_writer.h"
#include "samples/rgbd/mesh.h"
#include "samples/sim/demo.h"
#include "samples/sim/mjcf_load.h"
#include "stages/replay/render.h"

namespace giftprep::samples {
namespace {

RigidTransform PoseFrom7(const double* p) {  // pos (3) + quat wxyz (4)
  RigidTransform t;
  for (int i = 0; i < 3; ++i) t.translation_m[i] = p[i];
  for (int i = 0; i < 4; ++i) t.rotation_wxyz[i] = p[3 + i];
  return t;
}

// Mesh `id` of the model in its geom's frame: MuJoCo recentres a mesh on its centre of mass and
// aligns it with its principal axes, moving the geom frame to match, so world = geom_xpos +
// geom_xmat v. The file's scale is already applied.
TriangleMesh ModelMesh(const mjModel* m, int id) {
  TriangleMesh part;
  const int v0 = m->mesh_vertadr[id], nv = m->mesh_vertnum[id];
  const int f0 = m->mesh_faceadr[id], nf = m->mesh_facenum[id];
  part.vertices.reserve(nv);
  for (int i = 0; i < nv; ++i) {
    const float* v = m->mesh_vert + 3 * (v0 + i);
    part.vertices.push_back({v[0], v[1], v[2]});
  }
  part.triangles.reserve(nf);
  for (int i = 0; i < nf; ++i) {
    const int* f = m->mesh_face + 3 * (f0 + i);  // indices into this mesh's vertices
    part.triangles.push_back({f[0], f[1], f[2]});
  }
  return part;
}

// The mesh of all geoms of root body `root`, in that body's frame, at the state in `d`.
StatusOr<TriangleMesh> EntityMesh(const mjModel* m, const mjData* d, int root,
                                  const std::string& name) {
  TriangleMesh out;
  const mjtNum* bp = d->xpos + 3 * root;
  const mjtNum* bR = d->xmat + 9 * root;
  for (int g = 0; g < m->ngeom; ++g) {
    if (m->body_rootid[m->geom_bodyid[g]] != root) continue;
    const mjtNum* s = m->geom_size + 3 * g;
    TriangleMesh part;
    if (m->geom_type[g] == mjGEOM_BOX) {
      part = BoxMesh(s[0], s[1], s[2]);
    } else if (m->geom_type[g] == mjGEOM_CYLINDER) {
      part = CylinderMesh(s[0], s[1], 32);
    } else if (m->geom_type[g] == mjGEOM_MESH && m->geom_dataid[g] >= 0) {
      part = ModelMesh(m, m->geom_dataid[g]);
    } else {
      return InvalidInput(name + ": geom " + std::to_string(g) + " of type " +
                          std::to_string(m->geom_type[g]) + " has no mesh export");
    }
    // body_from_geom = (world_from_body)^-1 world_from_geom.
    const mjtNum* gp = d->geom_xpos + 3 * g;
    const mjtNum* gR = d->geom_xmat + 9 * g;
    const int offset = static_cast<int>(out.vertices.size());
    for (const auto& v : part.vertices) {
      double w[3];
      for (int i = 0; i < 3; ++i)
        w[i] = gp[i] + gR[3 * i] * v[0] + gR[3 * i + 1] * v[1] + gR[3 * i + 2] * v[2];
      std::array<double, 3> o{};
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) o[i] += bR[3 * j + i] * (w[j] - bp[j]);
      }
      out.vertices.push_back(o);
    }
    for (const auto& t : part.triangles) {
      out.triangles.push_back({t[0] + offset, t[1] + offset, t[2] + offset});
    }
  }
  if (out.vertices.empty()) return Internal(name + ": no geoms");
  return out;
}

// Whether point p lies on triangle (a, b, c), within `tolerance` metres.
bool OnTriangle(const std::array<double, 3>& p, const std::array<double, 3>& a,
                const std::array<double, 3>& b, const std::array<double, 3>& c, double tolerance) {
  using Vec = std::array<double, 3>;
  const auto sub = [](const Vec& x, const Vec& y) {
    return Vec{x[0] - y[0], x[1] - y[1], x[2] - y[2]};
  };
  const auto dot = [](const Vec& x, const Vec& y) {
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
  };
  const Vec u = sub(b, a);
  const Vec v = sub(c, a);
  const Vec w = sub(p, a);
  const Vec n = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  const double area2 = std::sqrt(dot(n, n));
  if (area2 < 1e-15) return false;
  if (std::abs(dot(w, n)) / area2 > tolerance) return false;
  // Barycentric coordinates of the projection onto the triangle's plane.
  const double uu = dot(u, u);
  const double vv = dot(v, v);
  const double uv = dot(u, v);
  const double det = uu * vv - uv * uv;
  const double s = (vv * dot(w, u) - uv * dot(w, v)) / det;
  const double t = (uu * dot(w, v) - uv * dot(w, u)) / det;
  const double slack = tolerance / std::sqrt(std::max(uu, vv));
  return s >= -slack && t >= -slack && s + t <= 1 + slack;
}

// Whether rotating the mesh by 2 pi / order about the object z axis maps it onto itself: every
// rotated vertex lies on the surface. Geometric, not a vertex match: a square basket built from
// two long and two short walls has no 4-fold vertex set, yet no depth image can tell its sides
// apart.
bool ZRotationSymmetric(const TriangleMesh& mesh, int order) {
  const double a = 2 * M_PI / order;
  const double c = std::cos(a);
  const double s = std::sin(a);
  // Necessary condition first, O(V): the rotated vertices stay inside the mesh's bounding box.
  // It rejects a real mesh (tens of thousands of triangles) at once instead of after a vertex-
  // by-triangle search.
  std::array<double, 2> lo = {1e30, 1e30}, hi = {-1e30, -1e30};
  for (const auto& v : mesh.vertices) {
    for (int i = 0; i < 2; ++i) lo[i] = std::min(lo[i], v[i]), hi[i] = std::max(hi[i], v[i]);
  }
  for (const auto& v : mesh.vertices) {
    const double r[2] = {c * v[0] - s * v[1], s * v[0] + c * v[1]};
    for (int i = 0; i < 2; ++i) {
      if (r[i] < lo[i] - 1e-6 || r[i] > hi[i] + 1e-6) return false;
    }
  }
  for (const auto& v : mesh.vertices) {
    const std::array<double, 3> r = {c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]};
    bool found = false;
    for (const auto& t : mesh.triangles) {
      if (OnTriangle(r, mesh.vertices[t[0]], mesh.vertices[t[1]], mesh.vertices[t[2]], 1e-6)) {
        found = true;
        break;
      }
    }
    if (!found) return false;
  }
  return true;
}

// Symmetry from the geometry: a lone centred cylinder is continuous, else the 4- and 2-fold
// z-rotation tests; mesh geoms (real scanned / CAD meshes) get the same test, so they are
// "none" unless their triangles really map onto themselves.
Symmetry EntitySymmetry(const mjModel* m, int root, const TriangleMesh& mesh) {
  Symmetry sym;
  int geoms = 0, last = -1;
  for (int g = 0; g < m->ngeom; ++g) {
    if (m->body_rootid[m->geom_bodyid[g]] == root) ++geoms, last = g;
  }
  if (geoms == 1 && m->geom_type[last] == mjGEOM_CYLINDER) {
    // A single cylinder centred on its body: continuous about z (checked via the vertex centre).
    double cx = 0, cy = 0;
    for (const auto& v : mesh.vertices) cx += v[0], cy += v[1];
    if (std::hypot(cx, cy) / mesh.vertices.size() < 1e-6) sym.type = "continuous";
    return sym;
  }
  for (int order : {4, 2}) {
    if (ZRotationSymmetric(mesh, order)) {
      sym.type = "discrete";
      sym.order = order;
      return sym;
    }
  }
  return sym;
}

// The destination object of a task's instruction ("in the basket", "into the rack").
std::string TargetEntity(const std::string& task) {
  if (task == "pick_place") return "basket_1";
  if (task == "bimanual_insert") return "rack_1";
  if (task == "carry_occlude") return "small_box_1";
  return "";
}

}  // namespace

uint64_t RgbdEpisodeSeed(uint64_t seed, const std::string& task, int index) {
  uint64_t h = 1469598103934665603ull;  // FNV-1a of the task name
  for (unsigned char c : task) h = (h ^ c) * 1099511628211ull;
  return MixSeed(MixSeed(seed, h), static_cast<uint64_t>(index));
}

Status WriteRgbdDemoEpisode(const std::string& episode_dir, const Scene& scene,
                            const DemoRecord& demo, uint64_t noise_seed,
                            const RgbdExportOptions& options) {
  const std::string what = "rgbd episode " + episode_dir;
  if (options.width <= 0 || options.height <= 0) {
    return InvalidInput(what + ": render size must be positive");
  }
  GP_ASSIGN_OR_RETURN(ModelPtr model, LoadMjcfText(demo.model_file, "demo model_file"));
  mjModel* m = model.get();
  if (demo.state_dim != 1 + m->nq + m->nv || demo.num_frames <= 0 ||
      demo.states.size() != static_cast<size_t>(demo.num_frames) * demo.state_dim) {
    return Internal(what + ": demo states do not match the model");
  }
  const int cam_id = mj_name2id(m, mjOBJ_CAMERA, options.camera.c_str());
  if (cam_id < 0) return InvalidInput(what + ": no camera '" + options.camera + "'");
  if (m->cam_mode[cam_id] != mjCAMLIGHT_FIXED || m->cam_bodyid[cam_id] != 0) {
    return InvalidInput(what + ": camera '" + options.camera + "' is not fixed to the world");
  }
  m->vis.global.offwidth = options.width;  // the render and GetCameraModel use this size
  m->vis.global.offheight = options.height;
  DataPtr data(mj_makeData(m));
  mjData* d = data.get();
  auto set_state = [&](int t) {
    const double* s = demo.states.data() + static_cast<size_t>(t) * demo.state_dim;
    d->time = s[0];
    mju_copy(d->qpos, s + 1, m->nq);
    mju_copy(d->qvel, s + 1 + m->nq, m->nv);
    mj_forward(m, d);
  };
  set_state(0);

  const int A = demo.num_arms;
  const int E = static_cast<int>(scene.entities.size());
  if (demo.world_from_entity.size() != static_cast<size_t>(demo.num_frames) * E * 7 ||
      demo.world_from_ee.size() != static_cast<size_t>(demo.num_frames) * A * 7 ||
      demo.closure.size() != static_cast<size_t>(demo.num_frames) * A ||
      demo.gripper_states.size() != static_cast<size_t>(demo.num_frames) * A * 2) {
    return Internal(what + ": demo ground truth has unexpected sizes");
  }

  EpisodeSpec spec;
  spec.episode_name = scene.task + "/demo_" + std::to_string(demo.index);
  spec.instruction = scene.instruction;
  spec.fps = 1.0 / kControlDt;
  spec.seed = noise_seed;
  spec.noise = options.noise ? DepthNoiseOptions() : DepthNoiseOptions::Clean();
  spec.noise.occluder_band_px = options.occluder_band_px;
  spec.noise.occluder_band_probability = options.occluder_band_probability;
  spec.mask_erosion_px = options.mask_erosion_px;
  spec.depth_scale_m = spec.noise.depth_scale_m;
  spec.overwrite = true;

  // Camera: intrinsics with OpenCV pixel centres (MuJoCo's cx = W/2 is a pixel corner).
  GP_ASSIGN_OR_RETURN(CameraModel cam, GetCameraModel(m, d, options.camera));
  CameraSpec& cs = spec.camera;
  cs.name = options.camera;
  cs.width = options.width;
  cs.height = options.height;
  cs.fx = cam.fx;
  cs.fy = cam.fy;
  cs.cx = cam.cx - 0.5;
  cs.cy = cam.cy - 0.5;
  {
    const double* R = cam.cam_from_world_rotation;
    const double* t = cam.cam_from_world_translation;
    mjtNum Rt[9], q[4];
    RigidTransform wc;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) Rt[3 * i + j] = R[3 * j + i];
      wc.translation_m[i] = -(R[i] * t[0] + R[3 + i] * t[1] + R[6 + i] * t[2]);
    }
    mju_mat2Quat(q, Rt);
    for (int i = 0; i < 4; ++i) wc.rotation_wxyz[i] = q[i];
    cs.world_from_cam = wc;
  }

  // Objects: entities except the table, ids 1..N; geom -> id lookup.
  std::vector<int32_t> geom_to_id(m->ngeom, 0);
  std::vector<int> object_entity;  // entity index per written object
  const std::string target = TargetEntity(scene.task);
  for (int e = 0; e < E; ++e) {
    const EntitySpec& ent = scene.entities[e];
    if (ent.name == "main_table") continue;
    const int root = mj_name2id(m, mjOBJ_BODY, (ent.name + "_main").c_str());
    if (root < 0) return Internal(what + ": model lacks body " + ent.name + "_main");
    ObjectSpec obj;
    obj.name = ent.name;
    obj.id = static_cast<int>(object_entity.size()) + 1;
    obj.kind = ent.kind == EntityKind::kFixture ? "fixture" : "object";
    obj.role_hints.push_back(ent.relevant ? "instruction_relevant" : "distractor");
    if (ent.name == target) obj.role_hints.push_back("target");
    obj.arm = ent.arm;
    GP_ASSIGN_OR_RETURN(TriangleMesh mesh, EntityMesh(m, d, root, ent.name));
    obj.symmetry = EntitySymmetry(m, root, mesh);
    obj.mesh = std::move(mesh);
    for (int g = 0; g < m->ngeom; ++g) {
      if (m->body_rootid[m->geom_bodyid[g]] == root) geom_to_id[g] = obj.id;
    }
    spec.objects.push_back(std::move(obj));
    object_entity.push_back(e);
  }
  for (int a = 0; a < A; ++a) {
    EndEffectorSpec ee;
    ee.name = ArmName(a);
    ee.arm = ArmName(a);
    spec.end_effectors.push_back(ee);
  }

  GP_ASSIGN_OR_RETURN(std::unique_ptr<Renderer> renderer, Renderer::Create(m));
  if (renderer->width() != options.width || renderer->height() != options.height) {
    return Internal(what + ": offscreen buffer is " + std::to_string(renderer->width()) + "x" +
                    std::to_string(renderer->height()));
  }
  GP_ASSIGN_OR_RETURN(std::unique_ptr<EpisodeWriter> writer,
                      EpisodeWriter::Begin(episode_dir, spec));
  RenderRequest req;
  req.camera = options.camera;
  req.rgb = true;
  req.depth = true;
  req.segmentation = true;
  for (int t = 0; t < demo.num_frames; ++t) {
    set_state(t);
    GP_ASSIGN_OR_RETURN(RenderedView view, renderer->Render(m, d, req));
    RgbdFrame frame;
    frame.rgb = std::move(view.rgb);
    frame.depth_m = std::move(view.depth);
    frame.instance_ids.resize(view.geom_id.size());
    for (size_t i = 0; i < view.geom_id.size(); ++i) {
      const int32_t g = view.geom_id[i];
      frame.instance_ids[i] = g >= 0 && g < m->ngeom ? geom_to_id[g] : 0;
    }
    for (int a = 0; a < A; ++a) {
      const size_t k = static_cast<size_t>(t) * A + a;
      EndEffectorFrame ee;
      ee.name = ArmName(a);
      ee.world_from_ee = PoseFrom7(demo.world_from_ee.data() + 7 * k);
      ee.gripper_closure = std::clamp(demo.closure[k], 0.0, 1.0);
      ee.gripper_width_m =
          std::max(0.0, demo.gripper_states[2 * k] - demo.gripper_states[2 * k + 1]);
      frame.end_effectors.push_back(std::move(ee));
    }
    for (int e : object_entity) {
      const size_t k = static_cast<size_t>(t) * E + e;
      frame.object_poses_truth.push_back(
          {scene.entities[e].name, PoseFrom7(demo.world_from_entity.data() + 7 * k)});
    }
    GP_RETURN_IF_ERROR(writer->AddFrame(frame).WithContext(what));
  }
  return writer->Finish().WithContext(what);
}

}  // namespace giftprep::samples

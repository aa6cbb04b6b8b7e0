#include "tests/stages/object_poses/sample_episode.h"

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "samples/rgbd/indexed_png.h"

namespace giftprep::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
namespace op = object_poses;

StatusOr<std::string> Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) return NotFound(p.string() + ": cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

StatusOr<json> ReadJson(const fs::path& p) {
  GP_ASSIGN_OR_RETURN(std::string text, Slurp(p));
  try {
    return json::parse(text);
  } catch (const std::exception& e) {
    return InvalidInput(p.string() + ": " + e.what());
  }
}

Eigen::Isometry3d Pose(const json& j) {
  const auto& t = j.at("translation_m");
  const auto& q = j.at("rotation_wxyz");
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::Quaterniond(q[0].get<double>(), q[1].get<double>(), q[2].get<double>(),
                                     q[3].get<double>())
                      .normalized()
                      .toRotationMatrix();
  pose.translation() = Eigen::Vector3d(t[0].get<double>(), t[1].get<double>(), t[2].get<double>());
  return pose;
}

op::Symmetry ParseSymmetry(const json& j) {
  const std::string type = j.at("type");
  if (type == "none") return op::Symmetry::None();
  const auto& a = j.at("axis");
  const Eigen::Vector3d axis(a[0].get<double>(), a[1].get<double>(), a[2].get<double>());
  if (type == "continuous") return op::Symmetry::Continuous(axis);
  return op::Symmetry::Discrete(axis, j.at("order").get<int>());
}

StatusOr<std::vector<json>> ReadJsonLines(const fs::path& p) {
  GP_ASSIGN_OR_RETURN(std::string text, Slurp(p));
  std::vector<json> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) out.push_back(json::parse(line));
  }
  return out;
}

}  // namespace

op::EpisodeInput SampleEpisode::Input(bool with_meshes) const {
  op::EpisodeInput input;
  input.camera = camera;
  for (int k = 0; k < num_frames(); ++k) {
    input.frames.push_back({depth_m[k].data(), instance[k].data(), world_from_cam});
  }
  input.robot = robot;
  input.objects = objects;
  if (!with_meshes) {
    for (auto& o : input.objects) o.mesh.reset();
  }
  return input;
}

StatusOr<SampleEpisode> LoadSampleEpisode(const fs::path& dir) {
  SampleEpisode ep;
  ep.dir = dir;
  try {
    GP_ASSIGN_OR_RETURN(json episode, ReadJson(dir / "episode.json"));
    GP_ASSIGN_OR_RETURN(json camera, ReadJson(dir / "camera.json"));
    const json& in = camera.at("intrinsics");
    ep.camera.width = camera.at("width");
    ep.camera.height = camera.at("height");
    ep.camera.fx = in.at("fx");
    ep.camera.fy = in.at("fy");
    ep.camera.cx = in.at("cx");
    ep.camera.cy = in.at("cy");
    ep.camera.distortion = camera.at("distortion").at("coeffs").get<std::vector<double>>();
    ep.world_from_cam = Pose(camera.at("extrinsics").at("world_from_cam"));
    const double depth_scale = episode.at("depth").at("depth_scale");
    const int frames = episode.at("num_frames");
    const size_t pixels = static_cast<size_t>(ep.camera.width) * ep.camera.height;
    char name[32];
    for (int k = 0; k < frames; ++k) {
      std::snprintf(name, sizeof(name), "%06d.png", k);
      const cv::Mat d = cv::imread((dir / "depth" / name).string(), cv::IMREAD_UNCHANGED);
      if (d.type() != CV_16UC1 || d.total() != pixels) {
        return InvalidInput((dir / "depth" / name).string() + ": not a 16-bit depth image");
      }
      std::vector<float> depth(pixels);
      for (size_t i = 0; i < pixels; ++i)
        depth[i] = static_cast<float>(d.at<uint16_t>(i) * depth_scale);
      ep.depth_m.push_back(std::move(depth));
      GP_ASSIGN_OR_RETURN(std::string png, Slurp(dir / "masks" / name));
      GP_ASSIGN_OR_RETURN(samples::IndexedImage mask,
                          samples::DecodeIndexedPng(png, (dir / "masks" / name).string()));
      ep.instance.emplace_back(mask.indices.begin(), mask.indices.end());
    }
    std::vector<std::string> arms;
    for (const json& e : episode.at("end_effectors")) arms.push_back(e.at("name"));
    GP_ASSIGN_OR_RETURN(std::vector<json> robot, ReadJsonLines(dir / "robot.jsonl"));
    for (const json& r : robot) {
      op::RobotFrame f;
      for (const std::string& a : arms) {
        f.world_from_ee.push_back(Pose(r.at("end_effectors").at(a).at("world_from_ee")));
        f.gripper_closure.push_back(r.at("end_effectors").at(a).at("gripper_closure"));
      }
      ep.robot.push_back(std::move(f));
    }
    for (const json& o : episode.at("objects")) {
      op::ObjectSpec spec;
      spec.name = o.at("name");
      spec.instance_id = o.at("id").get<uint16_t>();
      if (!o.at("mesh").is_null()) spec.mesh = dir / o.at("mesh").at("path").get<std::string>();
      spec.symmetry = ParseSymmetry(o.at("symmetry"));
      ep.objects.push_back(std::move(spec));
    }
    GP_ASSIGN_OR_RETURN(std::vector<json> truth,
                        ReadJsonLines(dir / "ground_truth" / "object_poses.jsonl"));
    for (const json& t : truth) {
      std::map<std::string, Eigen::Isometry3d> poses;
      for (const auto& [n, p] : t.at("world_from_object").items()) poses[n] = Pose(p);
      ep.truth.push_back(std::move(poses));
    }
  } catch (const std::exception& e) {
    return InvalidInput(dir.string() + ": " + e.what());
  }
  return ep;
}

}  // namespace giftprep::testing

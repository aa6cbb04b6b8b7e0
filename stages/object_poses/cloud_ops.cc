// The library's only PCL includes (see cloud_ops.h).
#include "stages/object_poses/cloud_ops.h"

#include <flann/algorithms/dist.h>
#include <flann/algorithms/kdtree_single_index.h>
#include <flann/util/result_set.h>
#include <pcl/features/normal_3d.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

namespace giftprep::object_poses {
namespace {

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const Points& points) {
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    (*cloud)[i].x = points[i].x();
    (*cloud)[i].y = points[i].y();
    (*cloud)[i].z = points[i].z();
  }
  return cloud;
}

Points FromPcl(const pcl::PointCloud<pcl::PointXYZ>& cloud) {
  Points out(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) out[i] = {cloud[i].x, cloud[i].y, cloud[i].z};
  return out;
}

}  // namespace

Points VoxelDownsample(const Points& points, double voxel_m) {
  if (points.empty() || voxel_m <= 0) return points;
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(ToPcl(points));
  const float leaf = static_cast<float>(voxel_m);
  grid.setLeafSize(leaf, leaf, leaf);
  pcl::PointCloud<pcl::PointXYZ> out;
  grid.filter(out);
  return FromPcl(out);
}

Points RemoveStatisticalOutliers(const Points& points, int k, double std_mul) {
  if (k <= 0 || static_cast<int>(points.size()) <= k) return points;
  pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
  sor.setInputCloud(ToPcl(points));
  sor.setMeanK(k);
  sor.setStddevMulThresh(std_mul);
  pcl::PointCloud<pcl::PointXYZ> out;
  sor.filter(out);
  return FromPcl(out);
}

std::vector<Eigen::Vector3f> EstimateNormals(const Points& points, int k,
                                             const Eigen::Vector3f& viewpoint) {
  std::vector<Eigen::Vector3f> normals(points.size(), Eigen::Vector3f::Zero());
  if (points.size() < 3) return normals;
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
  auto cloud = ToPcl(points);
  estimation.setInputCloud(cloud);
  estimation.setSearchMethod(std::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
  estimation.setKSearch(std::min<int>(k, static_cast<int>(points.size())));
  estimation.setViewPoint(viewpoint.x(), viewpoint.y(), viewpoint.z());
  pcl::PointCloud<pcl::Normal> out;
  estimation.compute(out);
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3f n(out[i].normal_x, out[i].normal_y, out[i].normal_z);
    if (n.allFinite()) normals[i] = n;
  }
  return normals;
}

// The FLANN single kd-tree that pcl::KdTreeFLANN wraps, queried directly: pcl::KdTreeFLANN's
// nearestKSearch enters an OpenMP region per query, which costs more than the search itself at
// ICP's one-point-at-a-time pattern (measured: most of the time went to libgomp and futexes).
struct NearestNeighbors::Impl {
  std::vector<float> data;  // [N x 3], owned here (FLANN keeps a pointer)
  std::unique_ptr<::flann::KDTreeSingleIndex<::flann::L2_Simple<float>>> index;
  // Reused by Search (one NearestNeighbors per thread).
  mutable std::vector<size_t> indices;
  mutable std::vector<float> dist2;
};

NearestNeighbors::NearestNeighbors(const Points& points) : impl_(std::make_unique<Impl>()) {
  if (points.empty()) return;
  impl_->data.resize(points.size() * 3);
  for (size_t i = 0; i < points.size(); ++i) {
    impl_->data[3 * i] = points[i].x();
    impl_->data[3 * i + 1] = points[i].y();
    impl_->data[3 * i + 2] = points[i].z();
  }
  impl_->index = std::make_unique<::flann::KDTreeSingleIndex<::flann::L2_Simple<float>>>(
      ::flann::Matrix<float>(impl_->data.data(), points.size(), 3),
      ::flann::KDTreeSingleIndexParams(15));
  impl_->index->buildIndex();
}

NearestNeighbors::~NearestNeighbors() = default;

int NearestNeighbors::Search(const Eigen::Vector3f& query, int k, int* indices,
                             float* dist2) const {
  if (impl_->index == nullptr || k <= 0) return 0;
  ::flann::KNNSimpleResultSet<float> result(static_cast<size_t>(k));
  impl_->index->findNeighbors(result, query.data(), ::flann::SearchParams(-1, 0, true));
  const size_t found = std::min<size_t>(result.size(), static_cast<size_t>(k));
  impl_->indices.resize(k);
  impl_->dist2.resize(k);
  result.copy(impl_->indices.data(), impl_->dist2.data(), found, /*sorted=*/true);
  for (size_t i = 0; i < found; ++i) {
    indices[i] = static_cast<int>(impl_->indices[i]);
    dist2[i] = impl_->dist2[i];
  }
  return static_cast<int>(found);
}

}  // namespace giftprep::object_poses

// Point-cloud operations backed by PCL. cloud_ops.cc is the only file of the library that
// includes PCL (its headers compile slowly); this interface speaks Eigen.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

namespace giftprep::object_poses {

using Points = std::vector<Eigen::Vector3f>;

// pcl::VoxelGrid: one point (the centroid) per occupied voxel of edge `voxel_m`.
Points VoxelDownsample(const Points& points, double voxel_m);

// pcl::StatisticalOutlierRemoval: drops points whose mean distance to their k nearest neighbours
// exceeds the cloud's mean by more than `std_mul` standard deviations.
Points RemoveStatisticalOutliers(const Points& points, int k, double std_mul);

// pcl::NormalEstimation over k neighbours, each normal flipped to face `viewpoint`.
std::vector<Eigen::Vector3f> EstimateNormals(const Points& points, int k,
                                             const Eigen::Vector3f& viewpoint);

// A kd-tree over a fixed cloud (FLANN, as in pcl::KdTreeFLANN).
class NearestNeighbors {
 public:
  explicit NearestNeighbors(const Points& points);
  ~NearestNeighbors();
  NearestNeighbors(const NearestNeighbors&) = delete;
  NearestNeighbors& operator=(const NearestNeighbors&) = delete;

  // Up to k nearest points of `query` (indices and squared distances, nearest first); returns
  // how many were found. `indices` and `dist2` must hold k entries.
  int Search(const Eigen::Vector3f& query, int k, int* indices, float* dist2) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace giftprep::object_poses

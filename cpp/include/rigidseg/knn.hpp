#pragma once
/// @file knn.hpp
/// Exact nearest-neighbour queries in 3-D with a FLANN single kd-tree.
///
/// The tree OWNS a copy of its points (FLANN keeps raw pointers into the data it was
/// built on; a tree that referenced the caller's array would dangle as soon as that array
/// went away). FLANN itself stays out of this header.
///
/// Distances are SQUARED Euclidean distances, named `*_sq` everywhere.
///
/// Thread-safety: after construction a KdTree is immutable; any number of threads may
/// query the same tree concurrently (every query uses its own result set). The batch
/// queries below run an OpenMP loop themselves.
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "rigidseg/types.hpp"

namespace rigidseg {

using RowMatrixXi = Eigen::Matrix<Index, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// A permutation of the rows of @p points along a Morton (Z-order) curve of their bounding
/// box (10 bits per axis, ties by row): points close in space come close in the order.
/// Querying a KdTree in this order is faster; the answers do not depend on it.
/// @param points @c size = [#P, 3]
/// @return the #P row indices, each once
std::vector<Index> spatial_order(const Eigen::Ref<const RowMatrixX3d>& points);

class KdTree {
 public:
  /// Build the tree on a copy of @p points.
  /// @param points        @c size = [#P, 3], #P >= 1, finite
  /// @param leaf_max_size points per leaf (FLANN's default is 10)
  /// @throws std::invalid_argument if there are no points or leaf_max_size < 1
  explicit KdTree(const Eigen::Ref<const RowMatrixX3d>& points, int leaf_max_size = 10);
  ~KdTree();
  KdTree(KdTree&&) noexcept;
  KdTree& operator=(KdTree&&) noexcept;
  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  /// Number of points in the tree.
  Index size() const;
  /// The tree's own copy of the points, @c size = [#P, 3].
  const RowMatrixX3d& points() const;

  /// Nearest point to @p query; writes its squared distance to @p dist_sq if not null.
  Index nearest(const Eigen::Vector3d& query, double* dist_sq = nullptr) const;

  /// Nearest point of every query row (OpenMP over the queries, run in spatial_order).
  /// @param queries @c size = [#Q, 3]
  /// @param indices out, @c size = [#Q], in [0, #P)
  /// @param dist_sq out, @c size = [#Q], squared distances
  void nearest(const Eigen::Ref<const RowMatrixX3d>& queries, VectorXi& indices,
               Eigen::VectorXd& dist_sq) const;

  /// The same, the queries run in a given @p order (e.g. the spatial_order of positions
  /// the queries stay close to, computed once for many queries); the results do not
  /// depend on it.
  /// @param order a permutation of [0, #Q)
  /// @throws std::invalid_argument if @p order does not have #Q entries
  void nearest(const Eigen::Ref<const RowMatrixX3d>& queries, const std::vector<Index>& order,
               VectorXi& indices, Eigen::VectorXd& dist_sq) const;

  /// The @p k nearest points of every query row, closest first (OpenMP over the queries).
  /// @param indices out, @c size = [#Q, k]
  /// @param dist_sq out, @c size = [#Q, k]
  /// @throws std::invalid_argument unless 1 <= k <= #P
  void k_nearest(const Eigen::Ref<const RowMatrixX3d>& queries, int k, RowMatrixXi& indices,
                 RowMatrixXd& dist_sq) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rigidseg

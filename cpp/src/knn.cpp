#include "rigidseg/knn.hpp"

#include <stdexcept>
#include <string>

#include <flann/flann.hpp>

namespace rigidseg {

namespace {
using Distance = flann::L2_Simple<double>;  // squared Euclidean distance
using FlannTree = flann::KDTreeSingleIndex<Distance>;
}  // namespace

struct KdTree::Impl {
  // Owned copy of the points. Held by value inside a heap-allocated Impl, so its buffer
  // never moves while the tree (which points into it) lives.
  RowMatrixX3d points;
  std::unique_ptr<FlannTree> tree;
  flann::SearchParams params;
};

KdTree::KdTree(const Eigen::Ref<const RowMatrixX3d>& points, int leaf_max_size)
    : impl_(std::make_unique<Impl>()) {
  if (points.rows() < 1) throw std::invalid_argument("KdTree needs #points >= 1, got 0");
  if (leaf_max_size < 1)
    throw std::invalid_argument("KdTree leaf_max_size must be >= 1, got " +
                                std::to_string(leaf_max_size));
  impl_->points = points;
  flann::Matrix<double> data(impl_->points.data(), static_cast<size_t>(impl_->points.rows()), 3);
  // reorder=false: FLANN then keeps no second copy, it reads our owned buffer.
  impl_->tree = std::make_unique<FlannTree>(data, flann::KDTreeSingleIndexParams(leaf_max_size, false));
  impl_->tree->buildIndex();
  impl_->params = flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
  impl_->params.cores = 1;
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

Index KdTree::size() const { return impl_->points.rows(); }
const RowMatrixX3d& KdTree::points() const { return impl_->points; }

Index KdTree::nearest(const Eigen::Vector3d& query, double* dist_sq) const {
  flann::KNNSimpleResultSet<double> result(1);
  impl_->tree->findNeighbors(result, query.data(), impl_->params);
  size_t index = 0;
  double d = 0.0;
  result.copy(&index, &d, 1);
  if (dist_sq) *dist_sq = d;
  return static_cast<Index>(index);
}

void KdTree::nearest(const Eigen::Ref<const RowMatrixX3d>& queries, VectorXi& indices,
                     Eigen::VectorXd& dist_sq) const {
  const Index n = queries.rows();
  indices.resize(n);
  dist_sq.resize(n);
#pragma omp parallel
  {
    flann::KNNSimpleResultSet<double> result(1);
#pragma omp for schedule(static)
    for (Index q = 0; q < n; ++q) {
      const Eigen::Vector3d p = queries.row(q).transpose();
      result.clear();
      impl_->tree->findNeighbors(result, p.data(), impl_->params);
      size_t index = 0;
      double d = 0.0;
      result.copy(&index, &d, 1);
      indices[q] = static_cast<Index>(index);
      dist_sq[q] = d;
    }
  }
}

void KdTree::k_nearest(const Eigen::Ref<const RowMatrixX3d>& queries, int k, RowMatrixXi& indices,
                       RowMatrixXd& dist_sq) const {
  if (k < 1 || k > size())
    throw std::invalid_argument("k must satisfy 1 <= k <= #points = " + std::to_string(size()) +
                                ", got " + std::to_string(k));
  const Index n = queries.rows();
  indices.resize(n, k);
  dist_sq.resize(n, k);
#pragma omp parallel
  {
    flann::KNNSimpleResultSet<double> result(static_cast<size_t>(k));
    std::vector<size_t> idx(static_cast<size_t>(k));
    std::vector<double> d(static_cast<size_t>(k));
#pragma omp for schedule(static)
    for (Index q = 0; q < n; ++q) {
      const Eigen::Vector3d p = queries.row(q).transpose();
      result.clear();
      impl_->tree->findNeighbors(result, p.data(), impl_->params);
      result.copy(idx.data(), d.data(), static_cast<size_t>(k));
      for (int j = 0; j < k; ++j) {
        indices(q, j) = static_cast<Index>(idx[static_cast<size_t>(j)]);
        dist_sq(q, j) = d[static_cast<size_t>(j)];
      }
    }
  }
}

}  // namespace rigidseg

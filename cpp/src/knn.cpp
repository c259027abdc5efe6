#include "rigidseg/knn.hpp"

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <flann/flann.hpp>

namespace rigidseg {

namespace {
using Distance = flann::L2_Simple<double>;  // squared Euclidean distance
using FlannTree = flann::KDTreeSingleIndex<Distance>;

// 10 bits of x spread to every third bit (bits 0, 3, 6, ...).
std::uint32_t spread_bits(std::uint32_t x) {
  x &= 0x3ffu;
  x = (x | (x << 16)) & 0x30000ffu;
  x = (x | (x << 8)) & 0x300f00fu;
  x = (x | (x << 4)) & 0x30c30c3u;
  x = (x | (x << 2)) & 0x9249249u;
  return x;
}
}  // namespace

std::vector<Index> spatial_order(const Eigen::Ref<const RowMatrixX3d>& points) {
  const Index n = points.rows();
  std::vector<Index> order(static_cast<size_t>(n));
  if (n == 0 || n > static_cast<Index>(0xffffffffu)) {  // the key below holds a 32-bit row
    for (Index i = 0; i < n; ++i) order[static_cast<size_t>(i)] = i;
    return order;
  }
  const Eigen::RowVector3d lo = points.colwise().minCoeff();
  const Eigen::RowVector3d extent = points.colwise().maxCoeff() - lo;
  const double scale = 1023.0 / std::max(extent.maxCoeff(), 1e-300);
  // key = Morton code << 32 | row: sorting the keys breaks ties by row, so the order is a
  // function of the points alone
  std::vector<std::uint64_t> key(static_cast<size_t>(n));
  for (Index i = 0; i < n; ++i) {
    std::uint32_t c = 0;
    for (int a = 0; a < 3; ++a) {
      const double u = (points(i, a) - lo[a]) * scale;
      const std::uint32_t q = u > 0.0 ? static_cast<std::uint32_t>(std::min(u, 1023.0)) : 0u;  // NaN -> 0
      c |= spread_bits(q) << a;
    }
    key[static_cast<size_t>(i)] = (static_cast<std::uint64_t>(c) << 32) | static_cast<std::uint64_t>(i);
  }
  std::sort(key.begin(), key.end());
  for (Index i = 0; i < n; ++i) order[static_cast<size_t>(i)] = static_cast<Index>(key[static_cast<size_t>(i)] & 0xffffffffu);
  return order;
}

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
  // reorder=true: FLANN keeps the points in tree order, so a leaf's points are adjacent in
  // memory (13% faster queries on a re-meshed frame, whose vertex order is random); the
  // indices it returns are still ours.
  impl_->tree = std::make_unique<FlannTree>(data, flann::KDTreeSingleIndexParams(leaf_max_size, true));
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
  nearest(queries, spatial_order(queries), indices, dist_sq);
}

void KdTree::nearest(const Eigen::Ref<const RowMatrixX3d>& queries, const std::vector<Index>& order,
                     VectorXi& indices, Eigen::VectorXd& dist_sq) const {
  const Index n = queries.rows();
  if (static_cast<Index>(order.size()) != n)
    throw std::invalid_argument("KdTree::nearest: the order must hold one entry per query (" + std::to_string(n) +
                                "), got " + std::to_string(order.size()));
  indices.resize(n);
  dist_sq.resize(n);
  // Queried in spatial order: consecutive queries walk the same branches of the tree
  // (about 20% faster than a re-meshed frame's random vertex order). Each answer goes to
  // its query's own row, so the results do not depend on the order.
#pragma omp parallel
  {
    flann::KNNSimpleResultSet<double> result(1);
#pragma omp for schedule(static)
    for (Index r = 0; r < n; ++r) {
      const Index q = order[static_cast<size_t>(r)];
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

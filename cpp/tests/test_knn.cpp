// Tests of knn.hpp: every answer against a brute-force search, seeded randomness.
#include <catch2/catch.hpp>

#include <algorithm>
#include <memory>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "rigidseg/knn.hpp"
#include "test_points.hpp"

using namespace rigidseg;

namespace {
using test::random_points;

/// Squared distances from @p q to every point, and the point indices sorted by them.
struct Brute {
  Eigen::VectorXd dist_sq;
  std::vector<Index> by_distance;
};
Brute brute_force(const RowMatrixX3d& points, const Eigen::RowVector3d& q) {
  Brute b;
  b.dist_sq = (points.rowwise() - q).rowwise().squaredNorm();
  b.by_distance.resize(static_cast<size_t>(points.rows()));
  std::iota(b.by_distance.begin(), b.by_distance.end(), Index{0});
  std::stable_sort(b.by_distance.begin(), b.by_distance.end(),
                   [&](Index x, Index y) { return b.dist_sq[x] < b.dist_sq[y]; });
  return b;
}

/// Whether the j-th and (j+1)-th nearest are too close to call (then which is which is
/// not the tree's fault).
bool tie_after(const Brute& b, size_t j) {
  if (j + 1 >= b.by_distance.size()) return false;
  const double d0 = b.dist_sq[b.by_distance[j]], d1 = b.dist_sq[b.by_distance[j + 1]];
  return d1 - d0 <= 1e-12 * std::max(1.0, d1);
}
}  // namespace

TEST_CASE("KdTree::nearest equals a brute-force search, for every leaf size", "[knn]") {
  const RowMatrixX3d pts = random_points(600, 11);
  // queries inside, around and far outside the points, plus the points themselves
  RowMatrixX3d q(900, 3);
  q << random_points(300, 12), random_points(300, 13, 3.0), pts.topRows(300);
  for (const int leaf : {1, 3, 10, 64, 1000}) {
    const KdTree tree(pts, leaf);
    REQUIRE(tree.size() == 600);
    VectorXi idx;
    Eigen::VectorXd d_sq;
    tree.nearest(q, idx, d_sq);
    REQUIRE(idx.size() == q.rows());
    REQUIRE(d_sq.size() == q.rows());
    Index checked = 0;
    for (Index i = 0; i < q.rows(); ++i) {
      const Brute b = brute_force(pts, q.row(i));
      // the distance is exact whatever the ties
      CHECK(d_sq[i] == Approx(b.dist_sq[b.by_distance[0]]).margin(1e-14));
      CHECK(d_sq[i] == Approx((pts.row(idx[i]) - q.row(i)).squaredNorm()).margin(1e-14));
      if (tie_after(b, 0)) continue;
      CHECK(idx[i] == b.by_distance[0]);
      // the one-query form agrees with the batch
      double one_sq = -1.0;
      CHECK(tree.nearest(Eigen::Vector3d(q.row(i).transpose()), &one_sq) == idx[i]);
      CHECK(one_sq == d_sq[i]);
      ++checked;
    }
    CHECK(checked > 850);  // ties are rare: the test really compares
    for (Index i = 600; i < 900; ++i) {  // a query on a point finds it at distance 0
      CHECK(idx[i] == i - 600);
      CHECK(d_sq[i] == 0.0);
    }
  }
}

TEST_CASE("KdTree::k_nearest: the brute-force k nearest, closest first", "[knn]") {
  const RowMatrixX3d pts = random_points(400, 21);
  const RowMatrixX3d q = random_points(250, 22, 1.5);
  const KdTree tree(pts, 8);
  for (const int k : {1, 2, 7, 400}) {
    RowMatrixXi idx;
    RowMatrixXd d_sq;
    tree.k_nearest(q, k, idx, d_sq);
    REQUIRE(idx.rows() == q.rows());
    REQUIRE(idx.cols() == k);
    REQUIRE(d_sq.cols() == k);
    for (Index i = 0; i < q.rows(); ++i) {
      const Brute b = brute_force(pts, q.row(i));
      std::vector<Index> seen;
      for (int j = 0; j < k; ++j) {
        const size_t sj = static_cast<size_t>(j);
        REQUIRE(idx(i, j) >= 0);
        REQUIRE(idx(i, j) < pts.rows());
        seen.push_back(idx(i, j));
        CHECK(d_sq(i, j) == Approx((pts.row(idx(i, j)) - q.row(i)).squaredNorm()).margin(1e-14));
        CHECK(d_sq(i, j) == Approx(b.dist_sq[b.by_distance[sj]]).margin(1e-14));
        if (j > 0) CHECK(d_sq(i, j - 1) <= d_sq(i, j));  // sorted, closest first
        const bool tied = tie_after(b, sj) || (j > 0 && tie_after(b, sj - 1));
        if (!tied) CHECK(idx(i, j) == b.by_distance[sj]);
      }
      std::sort(seen.begin(), seen.end());
      CHECK(std::adjacent_find(seen.begin(), seen.end()) == seen.end());  // k distinct points
    }
    // the first column is nearest()
    VectorXi one;
    Eigen::VectorXd one_sq;
    tree.nearest(q, one, one_sq);
    CHECK(d_sq.col(0) == one_sq);
  }
}

TEST_CASE("KdTree: one point, duplicates, empty queries, errors", "[knn]") {
  const KdTree single(RowMatrixX3d::Constant(1, 3, 0.5));
  double d_sq = -1.0;
  CHECK(single.nearest(Eigen::Vector3d(1.5, 0.5, 0.5), &d_sq) == 0);
  CHECK(d_sq == Approx(1.0));
  // every point twice: the nearest of a point is one of its two copies, at distance 0
  const RowMatrixX3d base = random_points(50, 31);
  RowMatrixX3d twice(100, 3);
  twice << base, base;
  const KdTree dup(twice, 2);
  VectorXi idx;
  Eigen::VectorXd dist;
  dup.nearest(base, idx, dist);
  for (Index i = 0; i < 50; ++i) {
    CHECK((idx[i] == i || idx[i] == i + 50));
    CHECK(dist[i] == 0.0);
  }
  RowMatrixXi kidx;
  RowMatrixXd kd;
  dup.k_nearest(base, 2, kidx, kd);
  for (Index i = 0; i < 50; ++i) {
    CHECK(std::min(kidx(i, 0), kidx(i, 1)) == i);
    CHECK(std::max(kidx(i, 0), kidx(i, 1)) == i + 50);
  }
  // no queries: empty answers
  dup.nearest(RowMatrixX3d(0, 3), idx, dist);
  CHECK(idx.size() == 0);
  CHECK(dist.size() == 0);
  dup.k_nearest(RowMatrixX3d(0, 3), 3, kidx, kd);
  CHECK(kidx.rows() == 0);
  CHECK_THROWS_AS(KdTree(RowMatrixX3d(0, 3)), std::invalid_argument);
  CHECK_THROWS_AS(KdTree(base, 0), std::invalid_argument);
  CHECK_THROWS_AS(dup.k_nearest(base, 0, kidx, kd), std::invalid_argument);
  CHECK_THROWS_AS(dup.k_nearest(base, 101, kidx, kd), std::invalid_argument);
  CHECK_THROWS_AS(dup.nearest(base, std::vector<Index>(49, 0), idx, dist), std::invalid_argument);
}

TEST_CASE("KdTree owns its points and survives moves", "[knn]") {
  const RowMatrixX3d q = random_points(100, 41);
  RowMatrixX3d pts = random_points(300, 42);
  const RowMatrixX3d copy = pts;
  auto tree = std::make_unique<KdTree>(pts);
  pts.setConstant(1e6);  // the caller's array changes, then goes away
  pts.resize(0, 3);
  CHECK(tree->points() == copy);
  KdTree moved(std::move(*tree));
  tree.reset();
  KdTree assigned(RowMatrixX3d::Zero(1, 3));
  assigned = std::move(moved);
  CHECK(assigned.size() == 300);
  VectorXi idx;
  Eigen::VectorXd d_sq;
  assigned.nearest(q, idx, d_sq);
  for (Index i = 0; i < q.rows(); ++i) {
    const Brute b = brute_force(copy, q.row(i));
    if (!tie_after(b, 0)) CHECK(idx[i] == b.by_distance[0]);
  }
}

TEST_CASE("KdTree answers do not depend on the query order or the thread count", "[knn]") {
  const KdTree tree(random_points(500, 51));
  const RowMatrixX3d q = random_points(700, 52);
  VectorXi a, b;
  Eigen::VectorXd da, db;
  tree.nearest(q, a, da);
  std::vector<Index> shuffled(static_cast<size_t>(q.rows()));
  std::iota(shuffled.begin(), shuffled.end(), Index{0});
  std::shuffle(shuffled.begin(), shuffled.end(), std::mt19937(53));
  tree.nearest(q, shuffled, b, db);
  CHECK(a == b);
  CHECK(da == db);
#ifdef _OPENMP
  const int before = omp_get_max_threads();
  omp_set_num_threads(3);
  tree.nearest(q, b, db);
  RowMatrixXi k3;
  RowMatrixXd kd3;
  tree.k_nearest(q, 5, k3, kd3);
  omp_set_num_threads(1);
  RowMatrixXi k1;
  RowMatrixXd kd1;
  tree.k_nearest(q, 5, k1, kd1);
  omp_set_num_threads(before);
  CHECK(a == b);
  CHECK(da == db);
  CHECK(k1 == k3);
  CHECK(kd1 == kd3);
#endif
}

TEST_CASE("spatial_order is a permutation and a function of the points only", "[knn]") {
  const RowMatrixX3d pts = random_points(3000, 61);
  const std::vector<Index> order = spatial_order(pts);
  REQUIRE(order.size() == 3000);
  std::vector<Index> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (Index i = 0; i < pts.rows(); ++i) REQUIRE(sorted[static_cast<size_t>(i)] == i);
  CHECK(spatial_order(pts) == order);
  // a copy elsewhere in memory, and the points scaled by 2 (the same cells of the bounding
  // box, exactly): the same order
  const RowMatrixX3d copy = pts;
  CHECK(spatial_order(copy) == order);
  CHECK(spatial_order(2.0 * pts) == order);
  // points close along the order are close in space
  double along = 0.0, input = 0.0;
  for (Index i = 1; i < pts.rows(); ++i) {
    along += (pts.row(order[static_cast<size_t>(i)]) - pts.row(order[static_cast<size_t>(i - 1)])).norm();
    input += (pts.row(i) - pts.row(i - 1)).norm();
  }
  CHECK(along < 0.25 * input);
}

TEST_CASE("spatial_order follows the Morton curve, ties by row", "[knn]") {
  // the 8 corners of a cube, listed in a scrambled row order: along the Z-order curve
  // x is the fastest bit, then y, then z
  const int code_of_row[8] = {5, 2, 7, 0, 3, 6, 1, 4};
  RowMatrixX3d corners(8, 3);
  for (int r = 0; r < 8; ++r) {
    const int c = code_of_row[r];
    corners.row(r) << (c & 1), (c >> 1) & 1, (c >> 2) & 1;
  }
  const std::vector<Index> order = spatial_order(corners);
  for (int pos = 0; pos < 8; ++pos) CHECK(code_of_row[order[static_cast<size_t>(pos)]] == pos);
  // a point between two corners sorts between them
  RowMatrixX3d finer(3, 3);
  finer << 1, 1, 1, 0, 0, 0, 0.4, 0, 0;
  CHECK(spatial_order(finer) == std::vector<Index>{1, 2, 0});
  // identical points: row order
  CHECK(spatial_order(RowMatrixX3d::Constant(5, 3, 2.0)) == std::vector<Index>{0, 1, 2, 3, 4});
  RowMatrixX3d pairs(4, 3);
  pairs << 1, 1, 1, 0, 0, 0, 1, 1, 1, 0, 0, 0;
  CHECK(spatial_order(pairs) == std::vector<Index>{1, 3, 0, 2});
  CHECK(spatial_order(RowMatrixX3d(0, 3)).empty());
}

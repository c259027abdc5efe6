#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <vector>

#include "rigidseg/mesh.hpp"
#include "rigidseg/window_merge.hpp"

using namespace rigidseg;

TEST_CASE("numpy_sum adds in NumPy's pairwise order", "[window_merge]") {
  // Values whose sum depends on the order (1e16 and -1e16 cancel around small ones); the
  // expected values are NumPy 2's ndarray.sum of the same arrays, and the sequential sums
  // differ from them (9 values: 14, 300 values: 10157.63).
  auto values = [](int n) {
    std::vector<double> x(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i) x[static_cast<size_t>(i)] = i % 5 == 0 ? 1e16 : (i % 5 == 3 ? -1e16 : 1.0 + i * 0.37);
    return x;
  };
  const std::vector<double> x9 = values(9), x27 = values(27), x300 = values(300), x5 = values(5);
  CHECK(numpy_sum(x5.data(), 5) == 6.48);
  CHECK(numpy_sum(x9.data(), 9) == 12.0);
  CHECK(numpy_sum(x27.data(), 27) == 1.0000000000000094e+16);
  CHECK(numpy_sum(x300.data(), 300) == 10166.0);
  // a stride reads every other value: the sum of x[0], x[2], ... as a contiguous array's
  std::vector<double> spread(18, 99.0), packed(9);
  for (int i = 0; i < 9; ++i) spread[2 * i] = packed[i] = x9[i];
  CHECK(numpy_sum(spread.data(), 9, 2) == numpy_sum(packed.data(), 9));
}

namespace {
// A strip of quads along x (vertices (i, j), j = 0, 1), triangulated.
RowMatrixX3d strip_points(int nx) {
  RowMatrixX3d p(2 * (nx + 1), 3);
  for (int i = 0; i <= nx; ++i) {
    p.row(2 * i) << i, 0, 0.1 * (i % 2);
    p.row(2 * i + 1) << i, 1, 0.0;
  }
  return p;
}
RowMatrixX3i strip_faces(int nx) {
  RowMatrixX3i f(2 * nx, 3);
  for (int i = 0; i < nx; ++i) {
    f.row(2 * i) << 2 * i, 2 * i + 2, 2 * i + 1;
    f.row(2 * i + 1) << 2 * i + 1, 2 * i + 2, 2 * i + 3;
  }
  return f;
}
}  // namespace

TEST_CASE("merge_static merges the clusters that move together and keeps the larger", "[window_merge]") {
  // Four clusters along a strip: x < 10 (A), 10-19 (B), 20-29 (C), 30-40 (D). A and B
  // translate together, C turns about its joint with B, D lifts: only A and B move
  // together.
  const int nx = 40;
  const RowMatrixX3d p = strip_points(nx);
  const Index n = p.rows();
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = std::min<Index>(static_cast<Index>(p(v, 0)) / 10, 3);
  const int m = 4;
  RowMatrixX3d targets(m * n, 3);
  for (int f = 0; f < m; ++f) {
    const double s = 0.1 * (f + 1);
    const Eigen::Matrix3d R = Eigen::AngleAxisd(s, Eigen::Vector3d::UnitY()).toRotationMatrix();
    for (Index v = 0; v < n; ++v) {
      const Eigen::Vector3d x = p.row(v).transpose();
      Eigen::Vector3d y = x + Eigen::Vector3d(s, 0, 0);                                      // A, B
      if (labels[v] == 2) y = R * (x - Eigen::Vector3d(20, 0, 0)) + Eigen::Vector3d(20 + s, 0, 0);  // C turns
      if (labels[v] == 3) y = x + Eigen::Vector3d(0, 0, 3 * s);                               // D lifts
      targets.row(f * n + v) = y.transpose();
    }
  }
  RowMatrixX2i adjacency(3, 2);
  adjacency << 0, 1, 1, 2, 2, 3;
  StaticMergeOptions options;
  options.floor = 1e-6;
  options.bridges = false;
  const StaticMerges result = merge_static(p, targets, labels, 4, adjacency, options);
  REQUIRE(result.merges.size() == 1);
  CHECK(result.merges[0] == std::make_pair(Index(0), Index(1)));  // A and B are as large: the lower keeps
  CHECK(result.root[0] == 0);
  CHECK(result.root[1] == 0);
  CHECK(result.root[2] == 2);
  CHECK(result.root[3] == 3);
  // with every cluster moving as one rigid body, all merge into one
  RowMatrixX3d together(m * n, 3);
  for (int f = 0; f < m; ++f)
    for (Index v = 0; v < n; ++v) together.row(f * n + v) = p.row(v) + Eigen::RowVector3d(0.1 * (f + 1), 0, 0);
  const StaticMerges all = merge_static(p, together, labels, 4, adjacency, options);
  CHECK(all.merges.size() == 3);
  for (Index c = 0; c < 4; ++c) CHECK(all.root[c] == all.root[0]);
  RowMatrixX2i bad(1, 2);
  bad << 0, 4;
  CHECK_THROWS_AS(merge_static(p, targets, labels, 4, bad, options), std::invalid_argument);
  options.ratio = 0.5;
  CHECK_THROWS_AS(merge_static(p, targets, labels, 4, adjacency, options), std::invalid_argument);
}

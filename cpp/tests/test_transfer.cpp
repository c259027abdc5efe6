// Tests of transfer.hpp on known geometry: vertex maps, label transfer, point transport.
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <set>
#include <stdexcept>
#include <vector>

#include "rigidseg/mesh.hpp"
#include "rigidseg/transfer.hpp"
#include "test_points.hpp"

using namespace rigidseg;

namespace {
using test::random_points;

Index brute_nearest(const RowMatrixX3d& points, const Eigen::RowVector3d& q) {
  Index best;
  (points.rowwise() - q).rowwise().squaredNorm().minCoeff(&best);
  return best;
}

/// A planar triangulated grid of nx x ny vertices (row-major in x), spacing hx, hy, from
/// @p origin; @p edges gets its edges, offset by @p first (the index of its first vertex).
RowMatrixX3d grid(int nx, int ny, double hx, double hy, const Eigen::RowVector3d& origin, Index first,
                  std::vector<std::pair<Index, Index>>& edges) {
  RowMatrixX3d v(nx * ny, 3);
  auto id = [&](int i, int j) { return first + static_cast<Index>(j) * nx + i; };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      v.row(j * nx + i) = origin + Eigen::RowVector3d(i * hx, j * hy, 0.0);
      if (i + 1 < nx) edges.emplace_back(id(i, j), id(i + 1, j));
      if (j + 1 < ny) edges.emplace_back(id(i, j), id(i, j + 1));
      if (i + 1 < nx && j + 1 < ny) edges.emplace_back(id(i, j), id(i + 1, j + 1));
    }
  return v;
}

RowMatrixX2i edge_matrix(const std::vector<std::pair<Index, Index>>& edges) {
  RowMatrixX2i e(static_cast<Index>(edges.size()), 2);
  for (size_t k = 0; k < edges.size(); ++k) e.row(static_cast<Index>(k)) << edges[k].first, edges[k].second;
  return e;
}

/// UV sphere of radius 1 (nu rings of nv vertices plus two poles), vertices only.
RowMatrixX3d sphere_vertices(int nu, int nv) {
  RowMatrixX3d v(nu * nv + 2, 3);
  v.row(0) << 0, 0, 1;
  v.row(1) << 0, 0, -1;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double th = M_PI * (i + 1) / (nu + 1), ph = 2 * M_PI * (j + 0.5 * (i % 2)) / nv;
      v.row(2 + i * nv + j) << std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th);
    }
  return v;
}

/// Every label's vertices are connected on the mesh (empty labels allowed).
bool labels_connected(const VectorXi& labels, const RowMatrixX2i& edges) {
  const VectorXi pieces = connected_pieces(labels, edges);
  const std::set<Index> distinct(labels.data(), labels.data() + labels.size());
  return pieces.size() == 0 || pieces.maxCoeff() + 1 == static_cast<Index>(distinct.size());
}

const Eigen::Matrix3d kRotation = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
const Eigen::RowVector3d kShift(0.4, -1.3, 2.2);
RowMatrixX3d rigidly_moved(const RowMatrixX3d& p) { return (p * kRotation.transpose()).rowwise() + kShift; }
}  // namespace

TEST_CASE("vertex_maps of a mesh and a rigidly moved copy of itself map every vertex to itself",
          "[transfer]") {
  const RowMatrixX3d rest = sphere_vertices(20, 40);
  const Index n = rest.rows();
  const RowMatrixX3d moved = rigidly_moved(rest);
  // the next frame lists the same vertices in another order: next row j = moved row perm[j]
  std::vector<Index> perm(static_cast<size_t>(n));
  std::iota(perm.begin(), perm.end(), Index{0});
  std::shuffle(perm.begin(), perm.end(), std::mt19937(5));
  RowMatrixX3d next(n, 3);
  for (Index j = 0; j < n; ++j) next.row(j) = moved.row(perm[static_cast<size_t>(j)]);
  std::vector<Index> inverse(static_cast<size_t>(n));
  for (Index j = 0; j < n; ++j) inverse[static_cast<size_t>(perm[static_cast<size_t>(j)])] = j;

  // a perfect registration, then one off by less than a quarter of the smallest spacing
  double spacing_sq = 1e300;
  for (Index i = 0; i < n; ++i)
    for (Index j = i + 1; j < n; ++j) spacing_sq = std::min(spacing_sq, (rest.row(i) - rest.row(j)).squaredNorm());
  const RowMatrixX3d noise = random_points(n, 6) * (0.25 * std::sqrt(spacing_sq / 3.0));
  for (const bool noisy : {false, true}) {
    const RowMatrixX3d registered = noisy ? RowMatrixX3d(moved + noise) : moved;
    const VertexMaps m = vertex_maps(registered, next);
    REQUIRE(m.forward.size() == n);
    REQUIRE(m.backward.size() == n);
    for (Index i = 0; i < n; ++i) {
      CHECK(m.forward[i] == inverse[static_cast<size_t>(i)]);
      CHECK(m.forward_dist_sq[i] == Approx(noisy ? noise.row(i).squaredNorm() : 0.0).margin(1e-24));
    }
    for (Index j = 0; j < n; ++j) {
      CHECK(m.backward[j] == perm[static_cast<size_t>(j)]);
      CHECK(m.backward_dist_sq[j] == m.forward_dist_sq[perm[static_cast<size_t>(j)]]);
    }
  }
}

TEST_CASE("vertex_maps are the brute-force nearest vertices both ways", "[transfer]") {
  const RowMatrixX3d a = random_points(300, 7), b = random_points(170, 8, 1.2);
  const VertexMaps m = vertex_maps(a, b);
  REQUIRE(m.forward.size() == 300);
  REQUIRE(m.backward.size() == 170);
  for (Index i = 0; i < a.rows(); ++i) {
    CHECK(m.forward[i] == brute_nearest(b, a.row(i)));
    CHECK(m.forward_dist_sq[i] == Approx((b.row(m.forward[i]) - a.row(i)).squaredNorm()).margin(1e-14));
  }
  for (Index j = 0; j < b.rows(); ++j) {
    CHECK(m.backward[j] == brute_nearest(a, b.row(j)));
    CHECK(m.backward_dist_sq[j] == Approx((a.row(m.backward[j]) - b.row(j)).squaredNorm()).margin(1e-14));
  }
  CHECK_THROWS_AS(vertex_maps(RowMatrixX3d(0, 3), b), std::invalid_argument);
  CHECK_THROWS_AS(vertex_maps(a, RowMatrixX3d(0, 3)), std::invalid_argument);
}

TEST_CASE("labels transferred across two meshes of known overlap land where they should", "[transfer]") {
  // source: a strip x in [0, 2], spacing 0.1, labels 0 left of x = 1.45 and 1 right of it;
  // destination: a finer, shifted strip x in [1.013, 3.013] overlapping it on [1.013, 2]
  std::vector<std::pair<Index, Index>> src_edges, dst_edges;
  const RowMatrixX3d src = grid(21, 6, 0.1, 0.1, Eigen::RowVector3d(0, 0, 0), 0, src_edges);
  const RowMatrixX3d dst = grid(30, 8, 2.0 / 29, 0.5 / 7, Eigen::RowVector3d(1.013, 0.007, 0), 0, dst_edges);
  const RowMatrixX2i E = edge_matrix(dst_edges);
  VectorXi labels(src.rows());
  for (Index i = 0; i < src.rows(); ++i) labels[i] = src(i, 0) < 1.45 ? 0 : 1;
  const VertexMaps m = vertex_maps(src, dst);
  const TransferResult r = transfer_labels(labels, m.forward, m.backward, E);
  REQUIRE(r.labels.size() == dst.rows());
  CHECK(r.num_labels == 2);
  CHECK(r.split == 0);
  CHECK(r.parent == (VectorXi(2) << 0, 1).finished());
  CHECK(r.labels.minCoeff() >= 0);
  CHECK(labels_connected(r.labels, E));
  CHECK(r.scattered + r.gathered == dst.rows());  // every destination vertex reached by a map
  // a destination vertex takes the label of the source around it; off the source's end
  // (x > 2) the label nearest to it, 1; near the border either
  Index near_border = 0;
  for (Index j = 0; j < dst.rows(); ++j) {
    const double x = dst(j, 0);
    if (std::abs(x - 1.45) < 0.12) {
      ++near_border;
      continue;
    }
    CHECK(r.labels[j] == (x < 1.45 ? 0 : 1));
  }
  CHECK(near_border < dst.rows() / 5);
  // back again (global mode: scatter = backward map, gather = forward map): the source
  // outside the overlap takes the label of the destination's border, 0
  const TransferResult back = transfer_labels(r.labels, m.backward, m.forward, edge_matrix(src_edges));
  for (Index i = 0; i < src.rows(); ++i) {
    const double x = src(i, 0);
    if (std::abs(x - 1.45) >= 0.12) CHECK(back.labels[i] == (x < 1.45 ? 0 : 1));
  }
}

TEST_CASE("a label reaching two destination components is split; the larger part keeps it", "[transfer]") {
  // source and destination: two strips A (y in [0, 0.5]) and B (y in [2, 2.5]), the
  // destination sampled differently. Source labels: 0 on all of A and on B's left part,
  // 1 on B's right part. Label 0 lands on both components, mostly on A.
  std::vector<std::pair<Index, Index>> src_edges, dst_edges;
  RowMatrixX3d src(2 * 21 * 6, 3), dst(2 * 30 * 8, 3);
  src << grid(21, 6, 0.1, 0.1, Eigen::RowVector3d(0, 0, 0), 0, src_edges),
      grid(21, 6, 0.1, 0.1, Eigen::RowVector3d(0, 2, 0), 126, src_edges);
  dst << grid(30, 8, 2.0 / 29, 0.5 / 7, Eigen::RowVector3d(0.013, 0.007, 0), 0, dst_edges),
      grid(30, 8, 2.0 / 29, 0.5 / 7, Eigen::RowVector3d(0.013, 2.007, 0), 240, dst_edges);
  const RowMatrixX2i E = edge_matrix(dst_edges);
  VectorXi labels(src.rows());
  for (Index i = 0; i < src.rows(); ++i) labels[i] = (src(i, 1) < 1.0 || src(i, 0) < 1.45) ? 0 : 1;
  const VertexMaps m = vertex_maps(src, dst);
  const TransferResult r = transfer_labels(labels, m.forward, m.backward, E);
  CHECK(r.num_labels == 3);
  CHECK(r.split == 1);
  CHECK(r.parent == (VectorXi(3) << 0, 1, 0).finished());
  CHECK(labels_connected(r.labels, E));
  for (Index j = 0; j < dst.rows(); ++j) {
    const double x = dst(j, 0);
    if (dst(j, 1) < 1.0)
      CHECK(r.labels[j] == 0);  // A keeps label 0
    else if (std::abs(x - 1.45) >= 0.12)
      CHECK(r.labels[j] == (x < 1.45 ? 2 : 1));  // B's part of label 0 is the new label 2
  }
}

TEST_CASE("scatter votes by majority, ties to the smallest label; unlabelled sources do not vote",
          "[transfer]") {
  // destination: a path 0-1-2-3
  RowMatrixX2i E(3, 2);
  E << 0, 1, 1, 2, 2, 3;
  VectorXi labels(12), scatter(12);
  labels << 2, 2, 1, 3, 2, 3, 3, 2, 4, 3, -1, -1;
  scatter << 0, 0, 0, 1, 1, 2, 2, 2, 3, 3, 3, 3;
  // dest 0: {2, 2, 1} -> 2; dest 1: {3, 2} tie -> 2; dest 2: {3, 3, 2} -> 3;
  // dest 3: {4, 3} tie -> 3 (the two -1 would be a majority if they voted)
  const VectorXi gather = VectorXi::Zero(4);
  const TransferResult r = transfer_labels(labels, scatter, gather, E);
  CHECK(r.labels == (VectorXi(4) << 2, 2, 3, 3).finished());
  CHECK(r.scattered == 4);
  CHECK(r.gathered == 0);
  CHECK(r.absorbed == 0);
  CHECK(r.split == 0);
  CHECK(r.num_labels == 5);  // labels 0..4 keep their numbers, some empty
  CHECK(r.parent == (VectorXi(5) << 0, 1, 2, 3, 4).finished());
}

TEST_CASE("transfer_labels on random maps: every vertex labelled, labels connected, parents consistent",
          "[transfer]") {
  std::mt19937 rng(17);
  for (int trial = 0; trial < 30; ++trial) {
    // destination: 3 grids (3 components); source: random labels, some unlabelled
    std::vector<std::pair<Index, Index>> edges;
    RowMatrixX3d dst(3 * 36, 3);
    for (int c = 0; c < 3; ++c) dst.middleRows(36 * c, 36) = grid(6, 6, 1, 1, Eigen::RowVector3d(0, 10 * c, 0), 36 * c, edges);
    const RowMatrixX2i E = edge_matrix(edges);
    const Index Vs = 80, Vd = dst.rows(), L0 = 1 + static_cast<Index>(rng() % 5);
    VectorXi labels(Vs), scatter(Vs), gather(Vd);
    for (Index i = 0; i < Vs; ++i) {
      labels[i] = static_cast<Index>(rng() % static_cast<unsigned>(L0 + 1)) - 1;  // -1 .. L0-1
      scatter[i] = static_cast<Index>(rng() % static_cast<unsigned>(Vd));
    }
    labels[0] = L0 - 1;  // the largest label is present
    for (Index j = 0; j < Vd; ++j) gather[j] = static_cast<Index>(rng() % static_cast<unsigned>(Vs));
    if (trial % 3 == 0) {
      // component 2 unreached: no votes, and its gather map points at unlabelled sources
      for (Index i = 0; i < Vs; ++i)
        if (scatter[i] >= 72) scatter[i] -= 72;
      labels[Vs - 1] = -1;
      for (Index j = 72; j < Vd; ++j) gather[j] = Vs - 1;
    }
    const TransferResult r = transfer_labels(labels, scatter, gather, E);
    REQUIRE(r.labels.size() == Vd);
    REQUIRE(r.parent.size() == r.num_labels);
    CHECK(r.num_labels >= L0);
    CHECK(r.labels.minCoeff() >= 0);
    CHECK(r.labels.maxCoeff() < r.num_labels);
    CHECK(labels_connected(r.labels, E));
    for (Index l = 0; l < L0; ++l) CHECK(r.parent[l] == l);
    Index unreached = 0;
    for (Index l = L0; l < r.num_labels; ++l) {
      CHECK(r.parent[l] >= -1);
      CHECK(r.parent[l] < L0);
      unreached += r.parent[l] == -1;
      // a new label lives on one component; a split one not on its parent's
      std::set<Index> comps, parent_comps;
      for (Index v = 0; v < Vd; ++v) {
        if (r.labels[v] == l) comps.insert(v / 36);
        if (r.parent[l] >= 0 && r.labels[v] == r.parent[l]) parent_comps.insert(v / 36);
      }
      REQUIRE(comps.size() == 1);
      CHECK(parent_comps.count(*comps.begin()) == 0);
      if (r.parent[l] == -1) {  // a component no label reached: all of it
        for (Index v = 36 * *comps.begin(); v < 36 * (*comps.begin() + 1); ++v) CHECK(r.labels[v] == l);
      }
    }
    CHECK(r.num_labels - L0 == r.split + unreached);  // new labels: splits and unreached components
    if (trial % 3 == 0) {
      CHECK(r.labels[72] >= L0);
      CHECK(r.parent[r.labels[72]] == -1);
    }
  }
}

TEST_CASE("transfer_labels rejects sizes and indices out of range", "[transfer]") {
  RowMatrixX2i E(1, 2);
  E << 0, 1;
  const VectorXi labels = VectorXi::Zero(3), scatter = VectorXi::Zero(3), gather = VectorXi::Zero(2);
  CHECK_NOTHROW(transfer_labels(labels, scatter, gather, E));
  CHECK_THROWS_AS(transfer_labels(labels, VectorXi::Zero(2), gather, E), std::invalid_argument);
  CHECK_THROWS_AS(transfer_labels(labels, VectorXi::Constant(3, 2), gather, E), std::invalid_argument);
  CHECK_THROWS_AS(transfer_labels(labels, scatter, VectorXi::Constant(2, 3), E), std::invalid_argument);
  CHECK_THROWS_AS(transfer_labels(labels, scatter, VectorXi::Constant(2, -1), E), std::invalid_argument);
  RowMatrixX2i bad(1, 2);
  bad << 0, 2;
  CHECK_THROWS_AS(transfer_labels(labels, scatter, gather, bad), std::invalid_argument);
}

TEST_CASE("transport_points moves points by exactly a constant displacement field", "[transfer]") {
  const RowMatrixX3d v = random_points(300, 9);
  const Eigen::RowVector3d t(0.3, -0.2, 0.1);
  const RowMatrixX3d d = t.replicate(300, 1);
  RowMatrixX3d p(300, 3);
  p << v.topRows(100), random_points(100, 10), random_points(100, 11, 5.0);  // on, between, far
  for (const int k : {1, 4, 16, 300}) {
    const RowMatrixX3d moved = transport_points(p, v, d, k);
    REQUIRE(moved.rows() == p.rows());
    CHECK((moved - (p.rowwise() + t)).cwiseAbs().maxCoeff() < 1e-13);
  }
  CHECK(transport_points(RowMatrixX3d(0, 3), v, d).rows() == 0);
}

TEST_CASE("transport_points: inverse-square weights over the k nearest vertices", "[transfer]") {
  const RowMatrixX3d v = random_points(200, 12);
  const RowMatrixX3d d = random_points(200, 13, 0.2);  // a random field
  // a point on a vertex takes that vertex's displacement
  const RowMatrixX3d on = transport_points(v, v, d, 6);
  CHECK((on - (v + d)).cwiseAbs().maxCoeff() < 1e-12);
  // k = 1: the nearest vertex's displacement
  const RowMatrixX3d q = random_points(100, 14, 1.2);
  const RowMatrixX3d one = transport_points(q, v, d, 1);
  for (Index i = 0; i < q.rows(); ++i)
    CHECK((one.row(i) - (q.row(i) + d.row(brute_nearest(v, q.row(i))))).norm() < 1e-15);
  // k = 4, against the formula over the brute-force 4 nearest
  const RowMatrixX3d four = transport_points(q, v, d, 4);
  for (Index i = 0; i < q.rows(); ++i) {
    const Eigen::VectorXd dist_sq = (v.rowwise() - q.row(i)).rowwise().squaredNorm();
    std::vector<Index> ids(static_cast<size_t>(v.rows()));
    std::iota(ids.begin(), ids.end(), Index{0});
    std::partial_sort(ids.begin(), ids.begin() + 4, ids.end(),
                      [&](Index a, Index b) { return dist_sq[a] < dist_sq[b]; });
    Eigen::RowVector3d acc = Eigen::RowVector3d::Zero();
    double wsum = 0.0;
    for (int j = 0; j < 4; ++j) {
      const double w = 1.0 / dist_sq[ids[static_cast<size_t>(j)]];
      acc += w * d.row(ids[static_cast<size_t>(j)]);
      wsum += w;
    }
    CHECK((four.row(i) - (q.row(i) + acc / wsum)).norm() < 1e-12);
  }
  // two vertices, a point a quarter of the way: weights 1/0.25^2 and 1/0.75^2
  RowMatrixX3d v2(2, 3), d2(2, 3), p2(1, 3);
  v2 << 0, 0, 0, 1, 0, 0;
  d2 << 1, 0, 0, 0, 1, 0;
  p2 << 0.25, 0, 0;
  const RowMatrixX3d m2 = transport_points(p2, v2, d2, 2);
  CHECK(m2(0, 0) == Approx(0.25 + 0.9));
  CHECK(m2(0, 1) == Approx(0.1));
  CHECK(m2(0, 2) == 0.0);
  CHECK_THROWS_AS(transport_points(q, v, d, 0), std::invalid_argument);
  CHECK_THROWS_AS(transport_points(q, v, d, 201), std::invalid_argument);
  CHECK_THROWS_AS(transport_points(q, v, d.topRows(10), 4), std::invalid_argument);
}

TEST_CASE("transport_affine reproduces a rigid field at points on a surface; transport_points does not",
          "[transfer]") {
  // points on the unit sphere between its vertices, a rigid field sampled at the vertices
  RowMatrixX3d p = random_points(500, 15);
  p.rowwise().normalize();
  const RowMatrixX3d truth = rigidly_moved(p);
  auto errors = [&](const RowMatrixX3d& got) {
    Eigen::VectorXd e(p.rows());
    for (Index i = 0; i < p.rows(); ++i) e[i] = (got.row(i) - truth.row(i)).norm();
    return e;
  };
  {
    // without the ridge, linear precision: exact where the neighbours span 3-D
    const RowMatrixX3d v = sphere_vertices(15, 30);
    const RowMatrixX3d d = rigidly_moved(v) - v;
    CHECK(errors(transport_affine(p, v, d, 8, 0.0)).maxCoeff() < 1e-12);
    CHECK(errors(transport_points(p, v, d)).maxCoeff() > 1e-2);
  }
  // with the default ridge (it shrinks the linear part in every direction, so the field is
  // reproduced up to a small fraction of the vertex spacing, about 0.1 here)
  const RowMatrixX3d v = sphere_vertices(30, 60);
  const RowMatrixX3d d = rigidly_moved(v) - v;
  const Eigen::VectorXd affine = errors(transport_affine(p, v, d));
  const Eigen::VectorXd inverse_distance = errors(transport_points(p, v, d));
  CHECK(affine.maxCoeff() < 0.05 * 0.1);
  CHECK(affine.mean() < 0.5 * inverse_distance.mean());
  // a smaller ridge, a smaller error
  CHECK(errors(transport_affine(p, v, d, 8, 1e-4)).mean() < 0.1 * affine.mean());
  // on a vertex: that vertex's displacement
  CHECK((transport_affine(v.topRows(50), v, d) - (v.topRows(50) + d.topRows(50))).cwiseAbs().maxCoeff() < 1e-12);
}

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <vector>

#include "rigidseg/graph.hpp"
#include "rigidseg/motion.hpp"

using namespace rigidseg;

namespace {
// A strip of quads along x, triangulated: vertices (i, j) for i in 0..nx, j in 0..1.
struct Strip {
  RowMatrixX3d points;
  RowMatrixX3i faces;
};
Strip make_strip(int nx) {
  Strip s;
  s.points.resize(2 * (nx + 1), 3);
  for (int i = 0; i <= nx; ++i) {
    s.points.row(2 * i) << i, 0, 0.1 * (i % 2);
    s.points.row(2 * i + 1) << i, 1, 0.0;
  }
  s.faces.resize(2 * nx, 3);
  for (int i = 0; i < nx; ++i) {
    s.faces.row(2 * i) << 2 * i, 2 * i + 2, 2 * i + 1;
    s.faces.row(2 * i + 1) << 2 * i + 1, 2 * i + 2, 2 * i + 3;
  }
  return s;
}
Eigen::Matrix4d rotation_about(double angle, const Eigen::Vector3d& axis, const Eigen::Vector3d& pivot) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  T.topLeftCorner<3, 3>() = R;
  T.topRightCorner<3, 1>() = pivot - R * pivot;
  return T;
}
}  // namespace

TEST_CASE("a rigidly moving mesh has zero motion distance and finite weights", "[motion]") {
  const Strip s = make_strip(10);
  const Index n = s.points.rows();
  const RowMatrixX2i edges = mesh_edges(s.faces, n);
  const Adjacency rings = vertex_adjacency(edges, n);
  const Eigen::Matrix4d T = rotation_about(0.4, {0, 1, 1}, {100, 0, 0});  // far pivot
  RowMatrixX3d targets(2 * n, 3);
  targets.topRows(n) = (s.points * T.topLeftCorner<3, 3>().transpose()).rowwise() +
                       T.topRightCorner<3, 1>().transpose();
  targets.bottomRows(n) = s.points.rowwise() + Eigen::RowVector3d(0, 0, 5);
  const VertexMotions vm = fit_vertex_motions(s.points, targets, rings);
  for (DistanceKind kind : {DistanceKind::Log, DistanceKind::Frobenius, DistanceKind::Residual}) {
    DistanceOptions opt;
    opt.kind = kind;
    const Eigen::VectorXd d = edge_motion_distances(s.points, targets, vm, edges, opt);
    CHECK(d.maxCoeff() < 1e-12);
    const Eigen::VectorXd w = motion_weights(d, 1e-6);
    CHECK(w.allFinite());
  }
}

TEST_CASE("an articulated strip has large distances only at the joint", "[motion]") {
  const Strip s = make_strip(20);
  const Index n = s.points.rows();
  const RowMatrixX2i edges = mesh_edges(s.faces, n);
  const Adjacency rings = vertex_adjacency(edges, n);
  // Right half (x > 10) rotates about the joint line x = 10 (axis y).
  const Eigen::Matrix4d T = rotation_about(0.5, {0, 1, 0}, {10, 0, 0});
  RowMatrixX3d targets = s.points;
  for (Index v = 0; v < n; ++v) {
    if (s.points(v, 0) > 10.5) {
      targets.row(v) = (T.topLeftCorner<3, 3>() * s.points.row(v).transpose() + T.topRightCorner<3, 1>()).transpose();
    }
  }
  const VertexMotions vm = fit_vertex_motions(s.points, targets, rings);
  DistanceOptions opt;
  opt.length_unit = 20.0;
  const Eigen::VectorXd d = edge_motion_distances(s.points, targets, vm, edges, opt);
  double far_max = 0.0, joint_max = 0.0;
  for (Index e = 0; e < edges.rows(); ++e) {
    const double x = 0.5 * (s.points(edges(e, 0), 0) + s.points(edges(e, 1), 0));
    if (std::abs(x - 10.75) > 3.0) far_max = std::max(far_max, d[e]);
    else joint_max = std::max(joint_max, d[e]);
  }
  CHECK(far_max < 1e-12);
  CHECK(joint_max > 1e-3);
}

TEST_CASE("cluster motions recover each part's transform; merge distance separates them", "[motion]") {
  const Strip s = make_strip(20);
  const Index n = s.points.rows();
  const Eigen::Matrix4d A = rotation_about(0.2, {0, 0, 1}, {0, 0, 0});
  const Eigen::Matrix4d B = rotation_about(-0.6, {0, 1, 0}, {10, 0, 0});
  RowMatrixX3d targets(n, 3);
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) {
    const bool right = s.points(v, 0) > 10.5;
    const Eigen::Matrix4d& T = right ? B : A;
    labels[v] = right ? 1 : 0;
    targets.row(v) = (T.topLeftCorner<3, 3>() * s.points.row(v).transpose() + T.topRightCorner<3, 1>()).transpose();
  }
  const ClusterMotions cm = fit_cluster_motions(s.points, targets, labels, 2);
  CHECK((cm.transforms[0] - A).cwiseAbs().maxCoeff() < 1e-9);
  CHECK((cm.transforms[1] - B).cwiseAbs().maxCoeff() < 1e-9);
  CHECK(cm.rms[0] < 1e-9);
  RowMatrixX2i pairs(1, 2);
  pairs << 0, 1;
  RowMatrixX3d centers(1, 3);
  centers << 10.75, 0.5, 0;
  DistanceOptions opt;
  const Eigen::VectorXd d = cluster_pair_distances(cm, pairs, centers, opt);
  CHECK(d[0] > 0.1);
  opt.kind = DistanceKind::Residual;
  CHECK(cluster_pair_distances(cm, pairs, centers, opt)[0] > 1e-3);
}

TEST_CASE("per-frame pair residuals are each frame's union fit, own residuals vanish for rigid parts",
          "[motion]") {
  const Strip s = make_strip(20);
  const Index n = s.points.rows();
  const Eigen::Matrix4d moves[2][2] = {
      {rotation_about(0.2, {0, 0, 1}, {0, 0, 0}), rotation_about(-0.6, {0, 1, 0}, {10, 0, 0})},
      {rotation_about(0.1, {1, 0, 0}, {3, 0, 0}), rotation_about(0.4, {0, 0, 1}, {10, 0, 0})}};
  RowMatrixX3d targets(2 * n, 3);
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = s.points(v, 0) > 10.5 ? 1 : 0;
  for (int f = 0; f < 2; ++f) {
    for (Index v = 0; v < n; ++v) {
      const Eigen::Matrix4d& T = moves[f][labels[v]];
      targets.row(f * n + v) =
          (T.topLeftCorner<3, 3>() * s.points.row(v).transpose() + T.topRightCorner<3, 1>()).transpose();
    }
  }
  RowMatrixX2i pairs(3, 2);
  pairs << 0, 0, 1, 1, 0, 1;
  const RowMatrixXd r = cluster_pair_residuals(s.points, targets, labels, 2, pairs);
  REQUIRE(r.rows() == 2);
  REQUIRE(r.cols() == 3);
  for (int f = 0; f < 2; ++f) {
    CHECK(r(f, 0) < 1e-18);
    CHECK(r(f, 1) < 1e-18);
    // the union's residual is the whole strip's rigid fit to frame f, from the points
    const RigidFit whole = fit_rigid(s.points, targets.middleRows(f * n, n));
    CHECK(r(f, 2) == Approx(whole.rms * whole.rms).epsilon(1e-9));
    CHECK(r(f, 2) > 1e-3);
  }
  // the window's sum is the residual merge distance, to the last bit
  const ClusterMotions cm = fit_cluster_motions(s.points, targets, labels, 2);
  DistanceOptions opt;
  opt.kind = DistanceKind::Residual;
  const Eigen::VectorXd d = cluster_pair_distances(cm, pairs, RowMatrixX3d::Zero(3, 3), opt);
  for (int p = 0; p < 3; ++p) CHECK(d[p] == r(0, p) + r(1, p));
  labels[0] = 2;
  CHECK_THROWS_AS(cluster_pair_residuals(s.points, targets, labels, 2, pairs), std::invalid_argument);
  labels[0] = 0;
  pairs(2, 1) = 2;
  CHECK_THROWS_AS(cluster_pair_residuals(s.points, targets, labels, 2, pairs), std::invalid_argument);
}

TEST_CASE("cluster moments are the sums of PairMoments::add over each cluster's vertices in order, to the bit",
          "[motion]") {
  const Strip s = make_strip(25);
  const Index n = s.points.rows(), m = 4, K = 3;
  RowMatrixX3d targets(m * n, 3);
  for (Index r = 0; r < m * n; ++r)
    targets.row(r) = s.points.row(r % n) + Eigen::RowVector3d(0.1 * std::sin(r), 0.05 * r / n, 0.3 * std::cos(0.7 * r));
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = v % 7 == 3 ? -1 : (v * 5 / n) % K;
  const std::vector<PairMoments> moments = cluster_moments(s.points, targets, labels, K);
  const Eigen::Vector3d origin = s.points.colwise().mean().transpose();
  for (Index c = 0; c < K; ++c)
    for (Index f = 0; f < m; ++f) {
      PairMoments naive;
      for (Index v = 0; v < n; ++v)
        if (labels[v] == c)
          naive.add(s.points.row(v).transpose() - origin, targets.row(f * n + v).transpose() - origin);
      const PairMoments& got = moments[static_cast<size_t>(c * m + f)];
      CHECK(got.count == naive.count);
      CHECK(got.sum_p == naive.sum_p);
      CHECK(got.sum_q == naive.sum_q);
      CHECK(got.sum_pq == naive.sum_pq);
      CHECK(got.sum_pp == naive.sum_pp);
      CHECK(got.sum_qq == naive.sum_qq);
    }
}

TEST_CASE("merged cluster moments give the residuals of a fresh pass over the merged labels, to the bit",
          "[motion]") {
  const Strip s = make_strip(30);
  const Index n = s.points.rows();
  RowMatrixX3d targets(3 * n, 3);
  for (int f = 0; f < 3; ++f) {
    for (Index v = 0; v < n; ++v) {
      const double x = s.points(v, 0);  // a bend growing along the strip: no part is rigid
      const Eigen::Matrix4d T = rotation_about(0.01 * (f + 1) * x, {0, 1, 0}, {0, 0, 0});
      targets.row(f * n + v) =
          (T.topLeftCorner<3, 3>() * s.points.row(v).transpose() + T.topRightCorner<3, 1>()).transpose();
    }
  }
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = v == 5 ? -1 : (static_cast<Index>(s.points(v, 0)) / 6 + v) % 5;
  MergingClusterMoments table(s.points, targets, labels, 5);
  RowMatrixX2i pairs(4, 2);
  pairs << 0, 1, 1, 2, 2, 2, 3, 4;
  CHECK(table.pair_residuals(pairs) == cluster_pair_residuals(s.points, targets, labels, 5, pairs));
  table.merge(1, 3);
  table.merge(1, 0);
  VectorXi merged = labels;
  for (Index v = 0; v < n; ++v)
    if (merged[v] == 3 || merged[v] == 0) merged[v] = 1;
  const RowMatrixXd fresh = cluster_pair_residuals(s.points, targets, merged, 5, pairs);
  const RowMatrixXd kept = table.pair_residuals(pairs);
  CHECK(kept.col(1) == fresh.col(1));
  CHECK(kept.col(2) == fresh.col(2));
  CHECK(kept.col(1).minCoeff() > 1e-8);
  VectorXi grouped = merged;
  for (Index v = 0; v < n; ++v)
    if (grouped[v] == 4) grouped[v] = 2;
  RowMatrixX2i self(1, 2);
  self << 2, 2;
  const Eigen::VectorXd group = table.group_residual({2, 4});
  CHECK(group == cluster_pair_residuals(s.points, targets, grouped, 5, self).col(0));
  CHECK_THROWS_AS(table.merge(1, 1), std::invalid_argument);
  CHECK_THROWS_AS(table.merge(1, 7), std::invalid_argument);

  // side costs: each side's squared residual under the union's own fit in every frame
  const Eigen::Vector2d sides = table.side_costs(1, 2);
  Eigen::Vector2d expected = Eigen::Vector2d::Zero();
  for (int f = 0; f < 3; ++f) {
    std::vector<Index> both;
    for (Index v = 0; v < n; ++v)
      if (merged[v] == 1 || merged[v] == 2) both.push_back(v);
    RowMatrixX3d src(both.size(), 3), dst(both.size(), 3);
    for (size_t i = 0; i < both.size(); ++i) {
      src.row(i) = s.points.row(both[i]);
      dst.row(i) = targets.row(f * n + both[i]);
    }
    const Eigen::Matrix4d T = fit_rigid(src, dst).transform;
    for (size_t i = 0; i < both.size(); ++i) {
      const Eigen::Vector3d r = T.topLeftCorner<3, 3>() * src.row(i).transpose() + T.topRightCorner<3, 1>() -
                                dst.row(i).transpose();
      expected[merged[both[i]] == 1 ? 0 : 1] += r.squaredNorm();
    }
  }
  CHECK(sides[0] == Approx(expected[0]).epsilon(1e-8));
  CHECK(sides[1] == Approx(expected[1]).epsilon(1e-8));
  CHECK(sides.minCoeff() > 1e-8);
  // a side's cost under the union's motion is at least its own fit's
  RowMatrixX2i own(2, 2);
  own << 1, 1, 2, 2;
  const RowMatrixXd own_msq = table.pair_residuals(own);
  Index count1 = 0, count2 = 0;
  for (Index v = 0; v < n; ++v) {
    count1 += merged[v] == 1;
    count2 += merged[v] == 2;
  }
  CHECK(sides[0] >= own_msq.col(0).sum() * count1 * (1 - 1e-9));
  CHECK(sides[1] >= own_msq.col(1).sum() * count2 * (1 - 1e-9));
  CHECK_THROWS_AS(table.side_costs(1, 9), std::invalid_argument);
}

TEST_CASE("boundary moves give mislabelled vertices back to the cluster whose motion moves them", "[motion]") {
  // Two rigid halves of a strip (x < 30 still, x >= 30 turning about the joint); the
  // labels put the column at x = 30 in the still half, or one vertex at x = 27 in the
  // turning half.
  const Strip s = make_strip(60);
  const Index n = s.points.rows();
  RowMatrixX3d targets(3 * n, 3);
  for (int f = 0; f < 3; ++f)
    for (Index v = 0; v < n; ++v) {
      const Eigen::Vector3d p = s.points.row(v).transpose();
      const Eigen::Matrix4d T = rotation_about(0.2 * (f + 1), {0, 1, 0}, {29.5, 0, 0});
      targets.row(f * n + v) =
          (p[0] >= 30 ? Eigen::Vector3d(T.topLeftCorner<3, 3>() * p + T.topRightCorner<3, 1>()) : p).transpose();
    }
  const RowMatrixX2i edges = mesh_edges(s.faces, n);
  auto moved_by = [&](const VectorXi& labels) {
    const RowMatrixX2i moves = boundary_moves(s.points, targets, labels, 2, edges, 0.5, 1e-12);
    std::vector<Index> moved;
    for (Index i = 0; i < moves.rows(); ++i) {
      moved.push_back(moves(i, 0));
      CHECK(moves(i, 1) == (s.points(moves(i, 0), 0) >= 30 ? 1 : 0));  // to the cluster that moves it
      if (i > 0) CHECK(moves(i, 0) > moves(i - 1, 0));
    }
    return moved;
  };
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = s.points(v, 0) > 30.5 ? 1 : 0;
  CHECK(moved_by(labels) == std::vector<Index>{60, 61});  // the column at x = 30 and nothing else
  VectorXi stray(n);
  for (Index v = 0; v < n; ++v) stray[v] = s.points(v, 0) >= 30 ? 1 : 0;
  CHECK(moved_by(stray).empty());  // the right labels stay
  stray[54] = 1;  // vertex (27, 0)
  CHECK(moved_by(stray) == std::vector<Index>{54});
  // a factor of 0 asks for a strictly negative cost: nobody moves
  CHECK(boundary_moves(s.points, targets, labels, 2, edges, 0.0, 1e-12).rows() == 0);
  // a gain larger than any error change: nobody moves
  CHECK(boundary_moves(s.points, targets, labels, 2, edges, 0.5, 1e12).rows() == 0);
  RowMatrixX2i bad = edges;
  bad(0, 1) = n;
  CHECK_THROWS_AS(boundary_moves(s.points, targets, labels, 2, bad, 0.5, 1e-12), std::invalid_argument);
}

TEST_CASE("vertex-cluster costs: zero under a vertex's own rigid motion, the displacement otherwise", "[motion]") {
  const Strip s = make_strip(20);
  const Index n = s.points.rows();
  const Eigen::Matrix4d A = rotation_about(0.3, {0, 0, 1}, {0, 0, 0});
  RowMatrixX3d targets(2 * n, 3);
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) {
    labels[v] = s.points(v, 0) > 10.5 ? 1 : 0;
    const Eigen::Vector3d p = s.points.row(v).transpose();
    // cluster 0 turns by A in both frames; cluster 1 shifts by (0, 0, 1) and then (0, 0, 2)
    const Eigen::Vector3d turned = A.topLeftCorner<3, 3>() * p;
    const Eigen::Vector3d up1 = p + Eigen::Vector3d(0, 0, 1), up2 = p + Eigen::Vector3d(0, 0, 2);
    targets.row(v) = (labels[v] ? up1 : turned).transpose();
    targets.row(n + v) = (labels[v] ? up2 : turned).transpose();
  }
  VectorXi vertices(3), clusters(3);
  vertices << 30, 30, 4;  // vertex 30 (x = 15) is in cluster 1, vertex 4 (x = 2) in cluster 0
  clusters << 1, 0, 1;
  const Eigen::VectorXd cost = vertex_cluster_costs(s.points, targets, labels, 2, vertices, clusters);
  CHECK(cost[0] < 1e-18);
  // vertex 30 under cluster 0's rotation: its true positions are p + (0,0,1), p + (0,0,2)
  const Eigen::Vector3d p30 = s.points.row(30).transpose();
  const Eigen::Vector3d r = A.topLeftCorner<3, 3>() * p30 - p30;
  const double want = (r - Eigen::Vector3d(0, 0, 1)).squaredNorm() + (r - Eigen::Vector3d(0, 0, 2)).squaredNorm();
  CHECK(cost[1] == Approx(want).epsilon(1e-9));
  // vertex 4 under cluster 1's translation
  const Eigen::Vector3d p4 = s.points.row(4).transpose();
  const Eigen::Vector3d q4 = A.topLeftCorner<3, 3>() * p4;
  CHECK(cost[2] == Approx((p4 + Eigen::Vector3d(0, 0, 1) - q4).squaredNorm() +
                          (p4 + Eigen::Vector3d(0, 0, 2) - q4).squaredNorm()).epsilon(1e-9));
  clusters[2] = 2;
  CHECK_THROWS_AS(vertex_cluster_costs(s.points, targets, labels, 2, vertices, clusters), std::invalid_argument);
}

TEST_CASE("distances of a subset of edges are the full computation's, fitting their endpoints only", "[motion]") {
  const Strip s = make_strip(16);
  const Index n = s.points.rows();
  const RowMatrixX2i edges = mesh_edges(s.faces, n);
  const Adjacency rings = vertex_adjacency(edges, n);
  RowMatrixX3d targets(2 * n, 3);
  for (int f = 0; f < 2; ++f) {
    for (Index v = 0; v < n; ++v) {
      const double x = s.points(v, 0);  // a bend growing along the strip
      const Eigen::Matrix4d T = rotation_about(0.02 * (f + 1) * x, {0, 1, 0}, {0, 0, 0});
      targets.row(f * n + v) =
          (T.topLeftCorner<3, 3>() * s.points.row(v).transpose() + T.topRightCorner<3, 1>()).transpose();
    }
  }
  DistanceOptions opt;
  const Eigen::VectorXd all = window_edge_distances(s.points, targets, rings, edges, opt);
  CHECK(all == edge_motion_distances(s.points, targets, fit_vertex_motions(s.points, targets, rings), edges, opt));
  RowMatrixX2i some(3, 2);
  some << edges.row(4), edges.row(17), edges.row(edges.rows() - 1);
  const Eigen::VectorXd part = window_edge_distances(s.points, targets, rings, some, opt);
  CHECK(part[0] == all[4]);
  CHECK(part[1] == all[17]);
  CHECK(part[2] == all[edges.rows() - 1]);
  CHECK(part.minCoeff() > 0.0);
  some(1, 0) = n;
  CHECK_THROWS_AS(window_edge_distances(s.points, targets, rings, some, opt), std::invalid_argument);
}

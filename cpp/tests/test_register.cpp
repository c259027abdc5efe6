// Tests of knn.hpp, register.hpp, transfer.hpp and surface_fit.hpp: brute-force oracles, seeded randomness.
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "rigidseg/knn.hpp"
#include "rigidseg/mesh.hpp"
#include "rigidseg/register.hpp"
#include "rigidseg/surface_fit.hpp"
#include "rigidseg/transfer.hpp"
#include "test_points.hpp"

using namespace rigidseg;

namespace {
using test::random_points;

/// UV sphere of radius r around c, with nu x nv vertices plus two poles.
void sphere(int nu, int nv, double r, const Eigen::Vector3d& c, double phase, RowMatrixX3d& V, RowMatrixX3i& F) {
  const int n = nu * nv + 2;
  V.resize(n, 3);
  V.row(0) = (c + Eigen::Vector3d(0, 0, r)).transpose();
  V.row(1) = (c - Eigen::Vector3d(0, 0, r)).transpose();
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double th = M_PI * (i + 1) / (nu + 1), ph = 2 * M_PI * j / nv + phase * (i % 2 ? 0.5 : 0.0);
      V.row(2 + i * nv + j) = (c + r * Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph),
                                                        std::cos(th)))
                                  .transpose();
    }
  std::vector<Eigen::Matrix<Index, 1, 3>> f;
  auto id = [&](int i, int j) { return static_cast<Index>(2 + i * nv + ((j % nv) + nv) % nv); };
  for (int j = 0; j < nv; ++j) {
    f.push_back({0, id(0, j), id(0, j + 1)});
    f.push_back({1, id(nu - 1, j + 1), id(nu - 1, j)});
  }
  for (int i = 0; i + 1 < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      f.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      f.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  F.resize(static_cast<Index>(f.size()), 3);
  for (size_t k = 0; k < f.size(); ++k) F.row(static_cast<Index>(k)) = f[k];
}
}  // namespace

TEST_CASE("KdTree matches brute force and owns its points", "[knn]") {
  RowMatrixX3d pts = random_points(500, 3);
  const RowMatrixX3d q = random_points(200, 4);
  KdTree tree(pts);
  pts.setZero();  // the tree keeps its own copy
  const RowMatrixX3d orig = random_points(500, 3);
  VectorXi idx;
  Eigen::VectorXd d_sq;
  tree.nearest(q, idx, d_sq);
  RowMatrixXi kidx;
  RowMatrixXd kd_sq;
  tree.k_nearest(q, 5, kidx, kd_sq);
  for (Index i = 0; i < q.rows(); ++i) {
    Eigen::VectorXd all = (orig.rowwise() - q.row(i)).rowwise().squaredNorm();
    std::vector<double> sorted(all.data(), all.data() + all.size());
    std::sort(sorted.begin(), sorted.end());
    Index best;
    all.minCoeff(&best);
    CHECK(idx[i] == best);
    CHECK(d_sq[i] == Approx(sorted[0]).margin(1e-14));
    for (int j = 0; j < 5; ++j) CHECK(kd_sq(i, j) == Approx(sorted[static_cast<size_t>(j)]).margin(1e-14));
  }
  KdTree moved(std::move(tree));
  CHECK(moved.nearest(Eigen::Vector3d(q.row(0).transpose())) == idx[0]);
  CHECK_THROWS_AS(moved.k_nearest(q, 501, kidx, kd_sq), std::invalid_argument);
  CHECK_THROWS_AS(KdTree(RowMatrixX3d(0, 3)), std::invalid_argument);
}

TEST_CASE("spatial_order is a permutation that keeps neighbours close; queries in any order agree", "[knn]") {
  const RowMatrixX3d pts = random_points(2000, 5);
  const std::vector<Index> order = spatial_order(pts);
  std::vector<Index> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (Index i = 0; i < pts.rows(); ++i) REQUIRE(sorted[static_cast<size_t>(i)] == i);
  // consecutive points along the order are far closer than in the random input order
  double along = 0.0, input = 0.0;
  for (Index i = 1; i < pts.rows(); ++i) {
    along += (pts.row(order[static_cast<size_t>(i)]) - pts.row(order[static_cast<size_t>(i - 1)])).norm();
    input += (pts.row(i) - pts.row(i - 1)).norm();
  }
  CHECK(along < 0.25 * input);
  CHECK(spatial_order(pts) == order);  // a function of the points alone
  // a tree answers the same whatever order its queries run in
  const KdTree tree(random_points(700, 6));
  VectorXi a, b;
  Eigen::VectorXd da, db;
  tree.nearest(pts, a, da);
  std::vector<Index> identity(static_cast<size_t>(pts.rows()));
  for (Index i = 0; i < pts.rows(); ++i) identity[static_cast<size_t>(i)] = i;
  tree.nearest(pts, identity, b, db);
  CHECK(a == b);
  CHECK(da == db);
  CHECK_THROWS_AS(tree.nearest(pts, std::vector<Index>(3, 0), b, db), std::invalid_argument);
}

TEST_CASE("geodesic patches cover every vertex within the radius", "[register]") {
  RowMatrixX3d V;
  RowMatrixX3i F;
  sphere(20, 40, 1.0, Eigen::Vector3d::Zero(), 0.0, V, F);
  const RowMatrixX2i E = mesh_edges(F, V.rows());
  std::vector<Index> centers;
  const VectorXi patch = geodesic_patches(V, E, 0.5, &centers);
  CHECK(patch.minCoeff() == 0);
  CHECK(patch.maxCoeff() == static_cast<Index>(centers.size()) - 1);
  CHECK(centers.size() > 4);
  CHECK(centers.size() < 60);
}

TEST_CASE("a rigidly moved, re-sampled sphere registers within a fraction of an edge", "[register]") {
  RowMatrixX3d Vs, Vt;
  RowMatrixX3i Fs, Ft;
  sphere(24, 48, 1.0, Eigen::Vector3d::Zero(), 0.0, Vs, Fs);
  // target: another sampling (rows shifted by half a step) moved rigidly
  sphere(22, 44, 1.0, Eigen::Vector3d::Zero(), 1.0, Vt, Ft);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.2, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::RowVector3d t(0.1, -0.05, 0.08);
  Vt = (Vt * R.transpose()).rowwise() + t;
  RegisterOptions opt;
  const RegisterResult r = register_meshes(Vs, Fs, Vt, Ft, opt);
  REQUIRE(r.converged);
  const RowMatrixX3d truth = (Vs * R.transpose()).rowwise() + t;
  // a sphere slides freely on itself; the radial error is what is determined
  double worst_radial = 0.0;
  for (Index v = 0; v < Vs.rows(); ++v)
    worst_radial = std::max(worst_radial, std::abs((r.registered.row(v) - t).norm() - 1.0));
  CHECK(worst_radial < 0.25 * r.mean_edge_length);
  (void)truth;
}

TEST_CASE("a rigidly moved, re-sampled ellipsoid registers to its true positions", "[register]") {
  // an ellipsoid with three different axes: no sliding symmetry
  RowMatrixX3d Vs, Vt;
  RowMatrixX3i Fs, Ft;
  sphere(24, 48, 1.0, Eigen::Vector3d::Zero(), 0.0, Vs, Fs);
  sphere(22, 44, 1.0, Eigen::Vector3d::Zero(), 1.0, Vt, Ft);
  const Eigen::RowVector3d axes(1.0, 0.6, 0.35);
  Vs = Vs.array().rowwise() * axes.array();
  Vt = Vt.array().rowwise() * axes.array();
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.15, Eigen::Vector3d(0, 0.3, 1).normalized()).toRotationMatrix();
  const Eigen::RowVector3d t(0.05, 0.02, -0.03);
  Vt = (Vt * R.transpose()).rowwise() + t;
  const RowMatrixX3d truth = (Vs * R.transpose()).rowwise() + t;
  const RegisterResult r = register_meshes(Vs, Fs, Vt, Ft);
  std::vector<double> err(static_cast<size_t>(Vs.rows()));
  for (Index v = 0; v < Vs.rows(); ++v) err[static_cast<size_t>(v)] = (r.registered.row(v) - truth.row(v)).norm();
  std::sort(err.begin(), err.end());
  CHECK(err[err.size() / 2] < 0.3 * r.mean_edge_length);
  CHECK(err[err.size() * 9 / 10] < 0.5 * r.mean_edge_length);
  CHECK_THROWS_AS(register_meshes(RowMatrixX3d(0, 3), Fs, Vt, Ft), std::invalid_argument);
}

TEST_CASE("vertex maps are complete and nearest", "[transfer]") {
  const RowMatrixX3d a = random_points(300, 7), b = random_points(250, 8);
  const VertexMaps m = vertex_maps(a, b);
  REQUIRE(m.forward.size() == 300);
  REQUIRE(m.backward.size() == 250);
  CHECK(m.forward.minCoeff() >= 0);
  CHECK(m.forward.maxCoeff() < 250);
  CHECK(m.backward.maxCoeff() < 300);
  Index best;
  (b.rowwise() - a.row(17)).rowwise().squaredNorm().minCoeff(&best);
  CHECK(m.forward[17] == best);
}

TEST_CASE("label transfer fills by the gather map and splits across components", "[transfer]") {
  // destination: two separate paths 0-1-2 and 3-4-5; source: one path of 4 vertices, label 0
  RowMatrixX2i E(4, 2);
  E << 0, 1, 1, 2, 3, 4, 4, 5;
  VectorXi labels(4);
  labels << 0, 0, 0, 1;
  VectorXi scatter(4);
  scatter << 0, 4, 5, 2;  // label 0 lands on both components
  VectorXi gather(6);
  gather << 0, 0, 3, 1, 1, 2;
  const TransferResult r = transfer_labels(labels, scatter, gather, E);
  REQUIRE(r.labels.size() == 6);
  CHECK(r.split == 1);
  CHECK(r.num_labels == 3);
  // label 0 holds 3 vertices on component {3,4,5} (one gathered), 2 on {0,1}: the
  // larger part keeps it, the other becomes label 2 with parent 0
  CHECK(r.labels[3] == 0);
  CHECK(r.labels[4] == 0);
  CHECK(r.labels[5] == 0);
  CHECK(r.labels[0] == 2);
  CHECK(r.labels[1] == 2);  // gathered
  CHECK(r.parent[2] == 0);
  CHECK(r.labels[2] == 1);
  CHECK(r.gathered == 2);
  // every label connected
  const VectorXi pieces = connected_pieces(r.labels, E);
  CHECK(pieces.maxCoeff() + 1 == r.num_labels);
}

TEST_CASE("islands are absorbed so every label stays connected", "[transfer]") {
  // a path 0..9; label 0 appears as a main piece 0..4 and a one-vertex island at 9
  RowMatrixX2i E(9, 2);
  for (int i = 0; i < 9; ++i) E.row(i) << i, i + 1;
  VectorXi labels(10);
  labels << 0, 0, 0, 0, 0, 1, 1, 1, 1, 0;
  VectorXi id(10);
  for (int i = 0; i < 10; ++i) id[i] = i;
  const TransferResult r = transfer_labels(labels, id, id, E);
  CHECK(r.labels[9] == 1);
  CHECK(r.absorbed == 1);
  CHECK(r.num_labels == 2);
}

TEST_CASE("transport_points reproduces the displacement at vertices and a rigid field", "[transfer]") {
  const RowMatrixX3d v = random_points(400, 9);
  const Eigen::RowVector3d t(0.3, -0.2, 0.1);
  const RowMatrixX3d d = t.replicate(400, 1);
  const RowMatrixX3d moved = transport_points(v, v, d, 4);
  CHECK((moved - (v.rowwise() + t)).cwiseAbs().maxCoeff() < 1e-9);
  const RowMatrixX3d q = random_points(50, 10) * 0.5;
  const RowMatrixX3d mq = transport_points(q, v, d, 4);
  CHECK((mq - (q.rowwise() + t)).cwiseAbs().maxCoeff() < 1e-9);
}

TEST_CASE("transport_affine reproduces an affine field and takes vertex displacements", "[transfer]") {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Index n = 400;
  RowMatrixX3d v(n, 3), p(n, 3), d(n, 3);
  Eigen::Matrix3d a;
  a << 0.1, -0.3, 0.05, 0.2, 0.02, -0.1, 0.0, 0.15, 0.07;
  const Eigen::RowVector3d shift(0.5, -1.0, 2.0);
  for (Index i = 0; i < n; ++i) {
    v.row(i) << u(rng), u(rng), u(rng);
    p.row(i) = v.row(i) + 0.05 * Eigen::RowVector3d(u(rng), u(rng), u(rng));
  }
  for (Index i = 0; i < n; ++i) d.row(i) = v.row(i) * a.transpose() + shift;
  p.row(0) = v.row(3);  // a point on a vertex
  const RowMatrixX3d moved = transport_affine(p, v, d, 8, 0.0);
  for (Index i = 0; i < n; ++i) {
    const Eigen::RowVector3d expect = p.row(i) + p.row(i) * a.transpose() + shift;
    CHECK((moved.row(i) - expect).norm() < 1e-9);
  }
  CHECK((moved.row(0) - (v.row(3) + d.row(3))).norm() < 1e-12);
  CHECK_THROWS_AS(transport_affine(p, v, d.topRows(3)), std::invalid_argument);
  CHECK_THROWS_AS(transport_affine(p, v, d, 8, -1.0), std::invalid_argument);
}

namespace {
/// An ellipsoid (no rotational symmetry): the UV sphere scaled per axis.
void ellipsoid(int nu, int nv, double phase, RowMatrixX3d& V, RowMatrixX3i& F) {
  sphere(nu, nv, 1.0, Eigen::Vector3d::Zero(), phase, V, F);
  V.col(1) *= 0.6;
  V.col(2) *= 0.35;
}
RowMatrixX3d moved_by(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const RowMatrixX3d& p) {
  return (p * R.transpose()).rowwise() + t.transpose();
}
}  // namespace

TEST_CASE("fit_surface_motions recovers two clusters' motions onto a differently sampled surface",
          "[surface]") {
  // source: two coarse ellipsoids side by side (clusters 0, 1); target: the same shapes
  // sampled finer and shifted in phase, each moved by its own rigid motion
  RowMatrixX3d a, b, ta, tb;
  RowMatrixX3i fa, fb, fta, ftb;
  ellipsoid(16, 32, 0.0, a, fa);
  ellipsoid(24, 48, 1.0, ta, fta);
  b = a.rowwise() + Eigen::RowVector3d(3, 0, 0);
  tb = ta.rowwise() + Eigen::RowVector3d(3, 0, 0);
  const Eigen::Matrix3d Ra = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0, 0, 1)).toRotationMatrix();
  const Eigen::Matrix3d Rb = Eigen::AngleAxisd(-0.25, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  const Eigen::Vector3d ta_(0.1, 0.2, -0.1), tb_(-0.2, 0.1, 0.15);
  RowMatrixX3d src(a.rows() + b.rows(), 3), tgt(ta.rows() + tb.rows(), 3);
  src << a, b;
  tgt << moved_by(Ra, ta_, ta), moved_by(Rb, tb_, tb);
  RowMatrixX3i fsrc(fa.rows() * 2, 3), ftgt(fta.rows() * 2, 3);
  fsrc << fa, (fa.array() + a.rows()).matrix();
  ftgt << fta, (fta.array() + ta.rows()).matrix();
  VectorXi labels(src.rows());
  labels.head(a.rows()).setZero();
  labels.tail(b.rows()).setOnes();
  const RowMatrixX3d n_src = vertex_normals(src, fsrc);
  const SurfaceTarget target(tgt, vertex_normals(tgt, ftgt));
  // start 0.1 rad and 0.1 units away from the truth
  const Eigen::Matrix3d off = Eigen::AngleAxisd(0.1, Eigen::Vector3d(0, 1, 0)).toRotationMatrix();
  Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor> rot(2, 9);
  RowMatrixX3d tr(2, 3);
  const Eigen::Matrix3d R0a = off * Ra, R0b = off * Rb;
  for (int i = 0; i < 9; ++i) {
    rot(0, i) = R0a(i / 3, i % 3);
    rot(1, i) = R0b(i / 3, i % 3);
  }
  // cluster b's centre stays where the truth puts it after the rotation offset
  tr.row(0) = (ta_ + Eigen::Vector3d(0.1, 0, 0)).transpose();
  tr.row(1) = (Rb * Eigen::Vector3d(3, 0, 0) + tb_ - R0b * Eigen::Vector3d(3, 0, 0)).transpose();
  SurfaceFitOptions options;
  options.iterations = 30;
  options.tracked_weight = 0.0;
  options.tangential_weight = 0.0;
  options.mismatch_cost = 1.0;
  fit_surface_motions(src, n_src, labels, target, RowMatrixX3d(0, 3), rot, tr, options);
  const Eigen::Matrix3d truth_R[2] = {Ra, Rb};
  const Eigen::Vector3d truth_t[2] = {ta_, Rb * Eigen::Vector3d(3, 0, 0) + tb_ - Rb * Eigen::Vector3d(3, 0, 0)};
  for (int c = 0; c < 2; ++c) {
    Eigen::Matrix3d R;
    for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = rot(c, i);
    const double angle = Eigen::AngleAxisd(R * truth_R[c].transpose()).angle();
    CHECK(angle < 0.01);  // from 0.1 rad; the residual is the sampling difference
    // translation compared at the cluster's centre (where the fit is determined)
    const Eigen::Vector3d centre = c == 0 ? Eigen::Vector3d(0, 0, 0) : Eigen::Vector3d(3, 0, 0);
    const Eigen::Vector3d got = R * centre + tr.row(c).transpose();
    const Eigen::Vector3d want = truth_R[c] * centre + truth_t[c];
    CHECK((got - want).norm() < 0.01);
  }
  // the costs: small with a vertex's own cluster's motion, capped with the other's
  VectorXi vertex(src.rows() * 2), cluster(src.rows() * 2);
  for (Index i = 0; i < src.rows(); ++i) {
    vertex[2 * i] = vertex[2 * i + 1] = i;
    cluster[2 * i] = labels[i];
    cluster[2 * i + 1] = 1 - labels[i];
  }
  const Eigen::VectorXd cost = surface_costs(src, n_src, vertex, cluster, target, RowMatrixX3d(0, 3), rot, tr, options);
  double own = 0.0, other = 0.0;
  for (Index i = 0; i < src.rows(); ++i) {
    own = std::max(own, cost[2 * i]);
    other += cost[2 * i + 1] / static_cast<double>(src.rows());
    CHECK(cost[2 * i + 1] <= options.mismatch_cost);
  }
  CHECK(own < 1e-2);   // edge length ~0.1: within a fraction of it
  CHECK(other > 0.2);  // moved with the other cluster's motion, vertices leave the surface
  CHECK_THROWS_AS(surface_costs(src, n_src, vertex, cluster.array() + 1, target, RowMatrixX3d(0, 3), rot, tr,
                                options),
                  std::invalid_argument);
}

TEST_CASE("a predicted start keeps a fast part off its neighbour; a wrong one is not kept", "[register]") {
  // ellipsoid A moves 2.2 along x; a still one (the decoy) sits below A's start, so A,
  // registered from its own positions, is pulled onto the decoy
  RowMatrixX3d e;
  RowMatrixX3i fe;
  ellipsoid(12, 24, 0.0, e, fe);
  const Index n = e.rows();
  auto two = [&](const Eigen::RowVector3d& a, const Eigen::RowVector3d& b) {
    RowMatrixX3d v(2 * n, 3);
    v << (e.rowwise() + a), (e.rowwise() + b);
    return v;
  };
  RowMatrixX3i f(2 * fe.rows(), 3);
  f << fe, (fe.array() + n).matrix();
  const Eigen::RowVector3d decoy(2.2, -0.8, 0.0);
  const RowMatrixX3d src = two(Eigen::RowVector3d(2.2, 0, 0), decoy);
  const RowMatrixX3d tgt = two(Eigen::RowVector3d(4.4, 0, 0), decoy);
  const RegisterOptions opt;
  auto median_error = [&](const RowMatrixX3d& r) {
    Eigen::VectorXd d = (r - tgt).rowwise().norm();
    std::sort(d.data(), d.data() + d.size());
    return d[d.size() / 2];
  };
  const RegisterResult cold = register_meshes(src, f, tgt, f, opt);
  CHECK(median_error(cold.registered) > 0.2);
  CHECK_FALSE(cold.used_prediction);
  CHECK(std::isnan(cold.start_distance));

  const RegisterResult warm = register_meshes(src, f, tgt, f, opt, nullptr, &tgt);
  CHECK(warm.used_prediction);
  CHECK(warm.prediction_distance < warm.start_distance);
  CHECK((warm.registered - tgt).rowwise().norm().maxCoeff() < 1e-2);

  const RowMatrixX3d off = src.rowwise() + Eigen::RowVector3d(0, 0, 5);
  const RegisterResult wrong = register_meshes(src, f, tgt, f, opt, nullptr, &off);
  CHECK_FALSE(wrong.used_prediction);
  CHECK((wrong.registered - cold.registered).cwiseAbs().maxCoeff() == 0.0);
  CHECK_THROWS_AS(register_meshes(src, f, tgt, f, opt, nullptr, &e), std::invalid_argument);
}

namespace {
/// A zero-area needle on every @p every-th face: a vertex at the midpoint of the face's
/// first edge and a face (a, b, midpoint), whose normal is rounding noise (re-meshers
/// leave such slivers).
void add_slivers(int every, RowMatrixX3d& V, RowMatrixX3i& F) {
  const Index nf = F.rows(), nv = V.rows(), extra = (nf + every - 1) / every;
  V.conservativeResize(nv + extra, 3);
  F.conservativeResize(nf + extra, 3);
  for (Index k = 0; k < extra; ++k) {
    const Index a = F(k * every, 0), b = F(k * every, 1);
    V.row(nv + k) = 0.5 * (V.row(a) + V.row(b));
    F.row(nf + k) << a, b, nv + k;
  }
}

/// An elongated ellipsoid bent about the y axis (x > 0 turns by 0.6 x^2 radians) and
/// moved, sampled with rows shifted by half a step: a non-rigid pair whose finer levels
/// have work to do.
void bent_pair(RowMatrixX3d& Vs, RowMatrixX3i& Fs, RowMatrixX3d& Vt, RowMatrixX3i& Ft) {
  const Eigen::RowVector3d axes(1.0, 0.45, 0.3);
  sphere(24, 48, 1.0, Eigen::Vector3d::Zero(), 0.0, Vs, Fs);
  sphere(22, 44, 1.0, Eigen::Vector3d::Zero(), 1.0, Vt, Ft);
  Vs = Vs.array().rowwise() * axes.array();
  Vt = Vt.array().rowwise() * axes.array();
  for (Index v = 0; v < Vt.rows(); ++v) {
    const double x = Vt(v, 0), z = Vt(v, 2), a = 0.6 * std::pow(std::max(x, 0.0), 2);
    Vt.row(v) << std::cos(a) * x - std::sin(a) * z + 0.03, Vt(v, 1) - 0.02, std::sin(a) * x + std::cos(a) * z + 0.01;
  }
  add_slivers(31, Vs, Fs);
  add_slivers(32, Vt, Ft);
}
}  // namespace

TEST_CASE("the registration is similarity-equivariant up to rounding", "[register]") {
  // Permuting the axes changes only summation orders, x1000 and a rotation only rounding:
  // a registration that amplified rounding (hard rejections, early stops, noise normals of
  // slivers, unit-dependent damping) differed here by 1e-3 to 1e-2 of the model's size.
  RowMatrixX3d Vs, Vt;
  RowMatrixX3i Fs, Ft;
  bent_pair(Vs, Fs, Vt, Ft);
  RegisterOptions opt;
  opt.threads = 1;
  const RegisterResult ref = register_meshes(Vs, Fs, Vt, Ft, opt);
  REQUIRE(ref.converged);
  REQUIRE(ref.levels.back().num_patches > 100);
  Eigen::Matrix3d perm;
  perm << 0, 1, 0, 0, 0, 1, 1, 0, 0;
  const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(2.0, Eigen::Vector3d::UnitZ()) *
                                Eigen::AngleAxisd(-1.1, Eigen::Vector3d::UnitY()) *
                                Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()))
                                   .toRotationMatrix();
  struct Case {
    const char* name;
    Eigen::Matrix3d linear;
    Eigen::Vector3d shift;
  };
  const Case cases[] = {{"axes permuted", perm, Eigen::Vector3d::Zero()},
                        {"x1000, moved", 1000.0 * Eigen::Matrix3d::Identity(), Eigen::Vector3d(3e3, -1e3, 2e3)},
                        {"rotated", tilt, Eigen::Vector3d::Zero()}};
  for (const Case& c : cases) {
    INFO(c.name);
    auto apply = [&](const RowMatrixX3d& x) { return RowMatrixX3d((x * c.linear.transpose()).rowwise() + c.shift.transpose()); };
    const RegisterResult r = register_meshes(apply(Vs), Fs, apply(Vt), Ft, opt);
    const RowMatrixX3d back = (r.registered.rowwise() - c.shift.transpose()) * c.linear.inverse().transpose();
    CHECK((back - ref.registered).cwiseAbs().maxCoeff() < 1e-12);  // the model is ~2 long
    CHECK(r.patch_of_vertex == ref.patch_of_vertex);
    CHECK(r.mean_edge_length == Approx(ref.mean_edge_length * c.linear.col(0).norm()).epsilon(1e-12));
  }
}

TEST_CASE("the registration does not depend on the thread count", "[register]") {
  RowMatrixX3d Vs, Vt;
  RowMatrixX3i Fs, Ft;
  bent_pair(Vs, Fs, Vt, Ft);
  RegisterOptions opt;
  opt.threads = 1;
  const RegisterResult one = register_meshes(Vs, Fs, Vt, Ft, opt);
  const RowMatrixX3d guess = Vs.rowwise() + Eigen::RowVector3d(0.03, -0.02, 0.01);
  opt.threads = 3;
  const RegisterResult three = register_meshes(Vs, Fs, Vt, Ft, opt, nullptr, &guess);
  opt.threads = 1;
  const RegisterResult one_pred = register_meshes(Vs, Fs, Vt, Ft, opt, nullptr, &guess);
  opt.threads = 3;
  CHECK(register_meshes(Vs, Fs, Vt, Ft, opt).registered == one.registered);  // bit for bit
  CHECK(three.registered == one_pred.registered);
  CHECK(three.start_distance == one_pred.start_distance);
}

TEST_CASE("geodesic patches break exact ties by vertex order, not by rounding", "[register]") {
  // a regular grid: many path lengths tie exactly; rotated, they differ by rounding errors
  const int n = 30;
  RowMatrixX3d V(n * n, 3);
  std::vector<Eigen::Matrix<Index, 1, 3>> f;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) V.row(i * n + j) << 0.1 * i, 0.1 * j, 0.0;
  for (int i = 0; i + 1 < n; ++i)
    for (int j = 0; j + 1 < n; ++j) {
      const Index a = i * n + j;
      f.push_back({a, a + n, a + n + 1});
      f.push_back({a, a + n + 1, a + 1});
    }
  RowMatrixX3i F(static_cast<Index>(f.size()), 3);
  for (size_t k = 0; k < f.size(); ++k) F.row(static_cast<Index>(k)) = f[k];
  const RowMatrixX2i E = mesh_edges(F, V.rows());
  std::vector<Index> centers, rotated_centers;
  const VectorXi patch = geodesic_patches(V, E, 0.35, &centers);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const RowMatrixX3d W = (V * R.transpose() * 1e3).rowwise() + Eigen::RowVector3d(5e3, 0, -2e3);
  const VectorXi rotated = geodesic_patches(W, E, 350.0, &rotated_centers);
  CHECK(rotated == patch);
  CHECK(rotated_centers == centers);
  CHECK(centers.size() > 10);
}

TEST_CASE("vertex_normals: unit on a sphere at any scale, zero on a sliver island", "[register]") {
  RowMatrixX3d V;
  RowMatrixX3i F;
  sphere(12, 8, 1.0, Eigen::Vector3d(0.3, -0.2, 0.1), 0.0, V, F);
  const Index n = V.rows();
  // a sliver island: three nearly collinear points whose cross product is rounding noise
  RowMatrixX3d W(n + 3, 3);
  W.topRows(n) = V;
  const Eigen::RowVector3d a(5.1, 5.3, 5.7), d(0.1, 0.3, 0.7);
  W.row(n) = a;
  W.row(n + 1) = a + d / 3.0;
  W.row(n + 2) = a + d * (2.9 / 3.0);
  RowMatrixX3i G(F.rows() + 1, 3);
  G.topRows(F.rows()) = F;
  G.row(F.rows()) << static_cast<int>(n), static_cast<int>(n + 1), static_cast<int>(n + 2);
  const RowMatrixX3d N = vertex_normals(W, G);
  for (Index v = 0; v < n; ++v) {
    CHECK(std::abs(N.row(v).norm() - 1.0) < 1e-12);
    CHECK(N.row(v).dot((V.row(v) - Eigen::RowVector3d(0.3, -0.2, 0.1)).normalized()) > 0.95);  // outward
  }
  for (Index v = n; v < n + 3; ++v) CHECK(N.row(v).norm() == 0.0);
  for (const double scale : {1e-6, 1e3, 1e6}) {  // the same normals in other units, sliver included
    const RowMatrixX3d Ns = vertex_normals(W * scale, G);
    CHECK((Ns - N).cwiseAbs().maxCoeff() < 1e-12);
  }
}

// Tests of surface_fit.hpp: costs against their formula, fits against known rigid motions.
#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "rigidseg/surface_fit.hpp"

using namespace rigidseg;

namespace {
using Rot9 = Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor>;

/// A UV ellipsoid (axes 1, 0.6, 0.35: no symmetry a rigid fit could slide along), nu
/// rings of nv vertices plus two poles, with its exact unit normals.
void ellipsoid(int nu, int nv, RowMatrixX3d& V, RowMatrixX3d& N) {
  const Eigen::RowVector3d axes(1.0, 0.6, 0.35);
  RowMatrixX3d u(nu * nv + 2, 3);
  u.row(0) << 0, 0, 1;
  u.row(1) << 0, 0, -1;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double th = M_PI * (i + 1) / (nu + 1), ph = 2 * M_PI * (j + 0.5 * (i % 2)) / nv;
      u.row(2 + i * nv + j) << std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th);
    }
  V = u.array().rowwise() * axes.array();
  N = u.array().rowwise() / axes.array();
  N.rowwise().normalize();
}

/// A plane z = 0: a (2n+1) x (2n+1) grid of spacing h around the origin, normals +z.
void plane(int n, double h, RowMatrixX3d& V, RowMatrixX3d& N) {
  V.resize((2 * n + 1) * (2 * n + 1), 3);
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i) V.row((j + n) * (2 * n + 1) + (i + n)) << i * h, j * h, 0.0;
  N = RowMatrixX3d::Zero(V.rows(), 3);
  N.col(2).setOnes();
}

RowMatrixX3d moved_by(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const RowMatrixX3d& p) {
  return (p * R.transpose()).rowwise() + t.transpose();
}

void set_motion(Rot9& rot, RowMatrixX3d& tr, Index c, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  for (int i = 0; i < 9; ++i) rot(c, i) = R(i / 3, i % 3);
  tr.row(c) = t.transpose();
}

Eigen::Matrix3d rotation(const Rot9& rot, Index c) {
  Eigen::Matrix3d R;
  for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = rot(c, i);
  return R;
}

const Eigen::Matrix3d kR = Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix();
const Eigen::Vector3d kT(0.3, -0.2, 0.5);
}  // namespace

TEST_CASE("surface_costs are zero for points on the surface", "[surface]") {
  RowMatrixX3d V, N;
  ellipsoid(16, 32, V, N);
  const Index n = V.rows();
  VectorXi vertex(n), cluster(n);
  for (Index i = 0; i < n; ++i) vertex[i] = i, cluster[i] = 0;
  Rot9 rot(1, 9);
  RowMatrixX3d tr(1, 3);
  SurfaceFitOptions options;
  // the identity onto the points themselves: exactly zero
  set_motion(rot, tr, 0, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  const SurfaceTarget same(V, N);
  CHECK(surface_costs(V, N, vertex, cluster, same, RowMatrixX3d(0, 3), rot, tr, options).cwiseAbs().maxCoeff() == 0.0);
  CHECK(surface_costs(V, N, vertex, cluster, same, V, rot, tr, options).cwiseAbs().maxCoeff() == 0.0);
  // a rigidly moved copy, the cluster moved by that motion: zero up to rounding, also with
  // the tracked positions where the motion puts the points
  const RowMatrixX3d moved = moved_by(kR, kT, V);
  const SurfaceTarget target(moved, N * kR.transpose());
  set_motion(rot, tr, 0, kR, kT);
  const Eigen::VectorXd cost = surface_costs(V, N, vertex, cluster, target, RowMatrixX3d(0, 3), rot, tr, options);
  REQUIRE(cost.size() == n);
  CHECK(cost.maxCoeff() < 1e-28);
  CHECK(cost.minCoeff() >= 0.0);
  CHECK(surface_costs(V, N, vertex, cluster, target, moved, rot, tr, options).maxCoeff() < 1e-28);
}

TEST_CASE("surface_costs follow r^T M r + w_p |y - p|^2, capped, and mismatch_cost for turned normals",
          "[surface]") {
  // target: the plane z = 0, spacing 0.1. Each point is a grid vertex plus an offset
  // smaller than half the spacing, so that vertex is its nearest; the points are given in
  // a rest frame the cluster's motion (kR, kT) takes onto the plane.
  RowMatrixX3d P, PN;
  plane(10, 0.1, P, PN);
  const SurfaceTarget target(P, PN);
  struct Case {
    Eigen::Vector3d offset;  // from the grid vertex, in the target frame
    Eigen::Vector3d normal;  // the point's normal, in the target frame
  };
  const Eigen::Vector3d up(0, 0, 1);
  const Eigen::Vector3d tilted = Eigen::Vector3d(std::sin(1.0), 0, std::cos(1.0));  // cos 1 = 0.54 >= 0.5
  const Eigen::Vector3d too_tilted = Eigen::Vector3d(std::sin(1.1), 0, std::cos(1.1));  // cos 1.1 = 0.45
  const std::vector<Case> cases = {
      {{0, 0, 0.03}, up},          {{0.02, -0.01, 0}, up},     {{0.02, 0.03, -0.04}, up},
      {{0.01, 0.01, 0.02}, tilted}, {{0, 0, 0.9}, up},          {{0, 0, 0}, too_tilted},
      {{0, 0, 0}, -up},
  };
  const Index grid_vertex = 10 * 21 + 13;  // (0.3, 0, 0)
  const Index m = static_cast<Index>(cases.size());
  RowMatrixX3d points(m, 3), normals(m, 3), tracked(m, 3);
  for (Index i = 0; i < m; ++i) {
    const Eigen::Vector3d y = P.row(grid_vertex).transpose() + cases[static_cast<size_t>(i)].offset;
    points.row(i) = (kR.transpose() * (y - kT)).transpose();
    normals.row(i) = (kR.transpose() * cases[static_cast<size_t>(i)].normal).transpose();
    tracked.row(i) = (y + Eigen::Vector3d(0.1, -0.2, 0.05 * static_cast<double>(i))).transpose();
  }
  Rot9 rot(1, 9);
  RowMatrixX3d tr(1, 3);
  set_motion(rot, tr, 0, kR, kT);
  VectorXi vertex(m), cluster = VectorXi::Zero(m);
  for (Index i = 0; i < m; ++i) vertex[i] = i;
  SurfaceFitOptions options;
  options.tangential_weight = 0.2;
  options.tracked_weight = 0.01;
  options.mismatch_cost = 0.5;
  for (const bool with_tracked : {false, true}) {
    const Eigen::VectorXd cost = surface_costs(points, normals, vertex, cluster, target,
                                               with_tracked ? tracked : RowMatrixX3d(0, 3), rot, tr, options);
    REQUIRE(cost.size() == m);
    for (Index i = 0; i < m; ++i) {
      const Case& c = cases[static_cast<size_t>(i)];
      const double normal_sq = c.offset.z() * c.offset.z();
      const double tangential_sq = c.offset.head<2>().squaredNorm();
      double want = normal_sq + options.tangential_weight * tangential_sq;
      if (with_tracked) {
        const Eigen::Vector3d y = P.row(grid_vertex).transpose() + c.offset;
        want += options.tracked_weight * (y - tracked.row(i).transpose()).squaredNorm();
      }
      want = std::min(want, options.mismatch_cost);
      if (c.normal.dot(up) < options.normal_cos) want = options.mismatch_cost;
      INFO("case " << i << (with_tracked ? " with tracked" : ""));
      CHECK(cost[i] == Approx(want).margin(1e-14));
    }
  }
  // the same point under two clusters' motions: the cost of each
  Rot9 rot2(2, 9);
  RowMatrixX3d tr2(2, 3);
  set_motion(rot2, tr2, 0, kR, kT);
  set_motion(rot2, tr2, 1, kR, kT + Eigen::Vector3d(0, 0, 0.3));
  VectorXi v2(2), c2(2);
  v2 << 0, 0;
  c2 << 0, 1;
  options.mismatch_cost = 1.0;
  const Eigen::VectorXd two = surface_costs(points, normals, v2, c2, target, RowMatrixX3d(0, 3), rot2, tr2, options);
  CHECK(two[0] == Approx(0.03 * 0.03));
  CHECK(two[1] == Approx(0.33 * 0.33));
}

TEST_CASE("fit_surface_motions recovers a known rigid motion of a cluster onto its surface", "[surface]") {
  RowMatrixX3d V, N;
  ellipsoid(16, 32, V, N);
  const Index n = V.rows();
  const RowMatrixX3d moved = moved_by(kR, kT, V);
  const SurfaceTarget target(moved, N * kR.transpose());
  const VectorXi labels = VectorXi::Zero(n);
  // start 0.1 rad and 0.05 away from the truth (about half the vertex spacing)
  const Eigen::Matrix3d off = Eigen::AngleAxisd(0.1, Eigen::Vector3d(0, 1, 0)).toRotationMatrix();
  for (const bool with_tracked : {false, true}) {
    Rot9 rot(1, 9);
    RowMatrixX3d tr(1, 3);
    set_motion(rot, tr, 0, off * kR, kT + Eigen::Vector3d(0.05, 0, 0));
    SurfaceFitOptions options;
    options.iterations = 30;
    fit_surface_motions(V, N, labels, target, with_tracked ? moved : RowMatrixX3d(0, 3), rot, tr, options);
    const Eigen::Matrix3d R = rotation(rot, 0);
    INFO((with_tracked ? "with tracked positions" : "surface only"));
    CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-12);
    CHECK(R.determinant() == Approx(1.0));
    CHECK(Eigen::AngleAxisd(R * kR.transpose()).angle() < 1e-7);
    CHECK((tr.row(0).transpose() - kT).norm() < 1e-7);
    // the fitted motion puts every point back on its vertex: zero costs
    VectorXi vertex(n), cluster = VectorXi::Zero(n);
    for (Index i = 0; i < n; ++i) vertex[i] = i;
    CHECK(surface_costs(V, N, vertex, cluster, target, RowMatrixX3d(0, 3), rot, tr, options).maxCoeff() < 1e-12);
  }
}

TEST_CASE("fit_surface_motions fits each cluster on its own; small, empty and unlabelled ones stay", "[surface]") {
  // two ellipsoids side by side, each moved by its own motion; a few points of the first
  // form a third cluster (5 points: too few to fit); cluster 3 has no points
  RowMatrixX3d A, NA;
  ellipsoid(16, 32, A, NA);
  const Index na = A.rows();
  RowMatrixX3d V(2 * na, 3), N(2 * na, 3);
  V << A, A.rowwise() + Eigen::RowVector3d(3, 0, 0);
  N << NA, NA;
  const Eigen::Matrix3d Rb = Eigen::AngleAxisd(-0.25, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix();
  const Eigen::Vector3d tb(-0.2, 0.1, 0.15);
  RowMatrixX3d T(2 * na, 3), TN(2 * na, 3);
  T << moved_by(kR, kT, V.topRows(na)), moved_by(Rb, tb, V.bottomRows(na));
  TN << NA * kR.transpose(), NA * Rb.transpose();
  const SurfaceTarget target(T, TN);
  VectorXi labels(2 * na);
  labels.head(na).setZero();
  labels.tail(na).setOnes();
  for (Index i = 100; i < 105; ++i) labels[i] = 2;
  const Eigen::Matrix3d off = Eigen::AngleAxisd(0.08, Eigen::Vector3d(0, 0, 1)).toRotationMatrix();
  Rot9 rot0(4, 9);
  RowMatrixX3d tr0(4, 3);
  set_motion(rot0, tr0, 0, off * kR, kT + Eigen::Vector3d(0, 0.04, 0));
  // cluster 1's start rotated about its own centre (3, 0, 0)
  const Eigen::Vector3d c1(3, 0, 0);
  set_motion(rot0, tr0, 1, off * Rb, Rb * c1 + tb - off * Rb * c1);
  set_motion(rot0, tr0, 2, off, Eigen::Vector3d(1, 2, 3));
  set_motion(rot0, tr0, 3, off.transpose(), Eigen::Vector3d(-1, 0, 0));
  SurfaceFitOptions options;
  options.iterations = 30;
  Rot9 rot = rot0;
  RowMatrixX3d tr = tr0;
  fit_surface_motions(V, N, labels, target, RowMatrixX3d(0, 3), rot, tr, options);
  CHECK(Eigen::AngleAxisd(rotation(rot, 0) * kR.transpose()).angle() < 1e-7);
  CHECK((tr.row(0).transpose() - kT).norm() < 1e-7);
  CHECK(Eigen::AngleAxisd(rotation(rot, 1) * Rb.transpose()).angle() < 1e-7);
  CHECK((tr.row(1).transpose() - tb).norm() < 1e-7);
  CHECK(rot.bottomRows(2) == rot0.bottomRows(2));  // kept exactly
  CHECK(tr.bottomRows(2) == tr0.bottomRows(2));

  // points labelled -1 are ignored: far-off points change nothing, bit for bit
  RowMatrixX3d V2(2 * na + 50, 3), N2(2 * na + 50, 3);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  RowMatrixX3d junk(50, 3);
  for (Index i = 0; i < 50; ++i) junk.row(i) << u(rng), u(rng), u(rng);
  V2 << V.topRows(na), junk, V.bottomRows(na);
  N2 << N.topRows(na), RowMatrixX3d::Constant(50, 3, 1.0 / std::sqrt(3.0)), N.bottomRows(na);
  VectorXi labels2(2 * na + 50);
  labels2 << labels.head(na), VectorXi::Constant(50, -1), labels.tail(na);
  Rot9 rot2 = rot0;
  RowMatrixX3d tr2 = tr0;
  fit_surface_motions(V2, N2, labels2, target, RowMatrixX3d(0, 3), rot2, tr2, options);
  CHECK(rot2 == rot);
  CHECK(tr2 == tr);
}

TEST_CASE("the tracked positions pin the motion a plane leaves free", "[surface]") {
  // a patch of a plane slid and turned within the plane: the surface terms cannot see
  // the motion (tangential weight 0); the tracked positions determine it
  RowMatrixX3d P, PN;
  plane(20, 0.1, P, PN);
  const SurfaceTarget target(P, PN);
  std::vector<Index> inside;
  for (Index i = 0; i < P.rows(); ++i)
    if (P.row(i).norm() <= 1.0) inside.push_back(i);
  const Index m = static_cast<Index>(inside.size());
  RowMatrixX3d points(m, 3), normals(m, 3);
  for (Index j = 0; j < m; ++j) {
    points.row(j) = P.row(inside[static_cast<size_t>(j)]);
    normals.row(j) = PN.row(inside[static_cast<size_t>(j)]);
  }
  const Eigen::Matrix3d Rz = Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t(0.05, 0.03, 0.0);
  const RowMatrixX3d truth = moved_by(Rz, t, points);
  SurfaceFitOptions options;
  options.iterations = 10;
  options.tangential_weight = 0.0;
  options.tracked_weight = 1e-3;
  const VectorXi labels = VectorXi::Zero(m);
  Rot9 rot(1, 9);
  RowMatrixX3d tr(1, 3);
  set_motion(rot, tr, 0, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  fit_surface_motions(points, normals, labels, target, truth, rot, tr, options);
  CHECK(Eigen::AngleAxisd(rotation(rot, 0) * Rz.transpose()).angle() < 1e-6);
  CHECK((tr.row(0).transpose() - t).norm() < 1e-6);
  // without them the in-plane motion stays where it started
  set_motion(rot, tr, 0, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  fit_surface_motions(points, normals, labels, target, RowMatrixX3d(0, 3), rot, tr, options);
  CHECK(Eigen::AngleAxisd(rotation(rot, 0)).angle() < 1e-6);
  CHECK(tr.row(0).norm() < 1e-6);
}

TEST_CASE("surface fit and costs reject inconsistent sizes and indices", "[surface]") {
  RowMatrixX3d V, N;
  ellipsoid(6, 8, V, N);
  const Index n = V.rows();
  const SurfaceTarget target(V, N);
  CHECK_THROWS_AS(SurfaceTarget(V, N.topRows(3)), std::invalid_argument);
  const SurfaceFitOptions options;
  Rot9 rot(2, 9);
  RowMatrixX3d tr(2, 3);
  for (Index c = 0; c < 2; ++c) set_motion(rot, tr, c, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  const VectorXi labels = VectorXi::Zero(n);
  const RowMatrixX3d none(0, 3);
  CHECK_NOTHROW(fit_surface_motions(V, N, labels, target, none, rot, tr, options));
  CHECK_THROWS_AS(fit_surface_motions(V, N.topRows(3), labels, target, none, rot, tr, options), std::invalid_argument);
  CHECK_THROWS_AS(fit_surface_motions(V, N, labels.head(3), target, none, rot, tr, options), std::invalid_argument);
  CHECK_THROWS_AS(fit_surface_motions(V, N, VectorXi::Constant(n, 2), target, none, rot, tr, options),
                  std::invalid_argument);
  CHECK_THROWS_AS(fit_surface_motions(V, N, labels, target, V.topRows(3), rot, tr, options), std::invalid_argument);
  RowMatrixX3d tr1(1, 3);
  CHECK_THROWS_AS(fit_surface_motions(V, N, labels, target, none, rot, tr1, options), std::invalid_argument);
  VectorXi vertex(2), cluster(2);
  vertex << 0, 1;
  cluster << 0, 1;
  CHECK_NOTHROW(surface_costs(V, N, vertex, cluster, target, none, rot, tr, options));
  CHECK_THROWS_AS(surface_costs(V, N, vertex, cluster.head(1), target, none, rot, tr, options), std::invalid_argument);
  CHECK_THROWS_AS(surface_costs(V, N, (VectorXi(2) << 0, n).finished(), cluster, target, none, rot, tr, options),
                  std::invalid_argument);
  CHECK_THROWS_AS(surface_costs(V, N, vertex, (VectorXi(2) << 0, 2).finished(), target, none, rot, tr, options),
                  std::invalid_argument);
  CHECK_THROWS_AS(surface_costs(V, N, vertex, (VectorXi(2) << -1, 0).finished(), target, none, rot, tr, options),
                  std::invalid_argument);
  CHECK_THROWS_AS(surface_costs(V, N, vertex, cluster, target, none, rot, tr1, options), std::invalid_argument);
  CHECK_THROWS_AS(surface_costs(V, N.topRows(3), vertex, cluster, target, none, rot, tr, options), std::invalid_argument);
}

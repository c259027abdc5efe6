#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <Eigen/Eigenvalues>
#include <random>

#include "rigidseg/rigid.hpp"

using namespace rigidseg;

namespace {
RowMatrixX3d random_points(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  RowMatrixX3d p(n, 3);
  for (int i = 0; i < n; ++i) p.row(i) << g(rng), g(rng), g(rng);
  return p;
}
RowMatrixX3d apply(const Eigen::Matrix4d& T, const RowMatrixX3d& p) {
  return (p * T.topLeftCorner<3, 3>().transpose()).rowwise() + T.topRightCorner<3, 1>().transpose();
}
Eigen::Matrix4d make_transform(double angle, Eigen::Vector3d axis, Eigen::Vector3d t) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
  T.topRightCorner<3, 1>() = t;
  return T;
}

// Kabsch moments' inputs: n points about `offset`, F frames of targets, labels i % K and
// weights in [0.5, inf).
struct MomentInput {
  RowMatrixX3d p, q;
  VectorXi lab;
  Eigen::VectorXd w;
};
MomentInput random_moment_input(Index n, Index F, Index K, unsigned seed, double offset) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  MomentInput in{RowMatrixX3d(n, 3), RowMatrixX3d(F * n, 3), VectorXi(n), Eigen::VectorXd(n)};
  for (Index i = 0; i < n; ++i) {
    for (int a = 0; a < 3; ++a) in.p(i, a) = offset + N(rng);
    in.lab[i] = i % K;
    in.w[i] = 0.5 + std::abs(N(rng));
  }
  for (Index r = 0; r < F * n; ++r)
    for (int a = 0; a < 3; ++a) in.q(r, a) = offset + N(rng);
  return in;
}
}  // namespace

TEST_CASE("fit_rigid recovers a known transform to 1e-9", "[rigid]") {
  const RowMatrixX3d p = random_points(30, 1);
  for (double angle : {0.0, 0.3, 2.0, 3.1}) {
    const Eigen::Matrix4d T = make_transform(angle, {1, -2, 0.5}, {3, -1, 7});
    const RigidFit fit = fit_rigid(p, apply(T, p));
    CHECK((fit.transform - T).cwiseAbs().maxCoeff() < 1e-9);
    CHECK(fit.rms < 1e-9);
    CHECK(fit.rank == 3);
  }
}

TEST_CASE("fit_rigid works far from the origin and on planar points", "[rigid]") {
  RowMatrixX3d p = random_points(12, 2);
  p.col(2).setZero();                     // planar
  p.rowwise() += Eigen::RowVector3d(1e4, -2e4, 5e3);
  const Eigen::Matrix4d T = make_transform(1.2, {0, 0.3, 1}, {1, 2, 3});
  const RigidFit fit = fit_rigid(p, apply(T, p));
  CHECK(fit.rank == 2);
  CHECK((fit.transform.topLeftCorner<3, 3>() - T.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff() < 1e-9);
  CHECK(fit.transform.topLeftCorner<3, 3>().determinant() == Approx(1.0).margin(1e-12));
}

TEST_CASE("a reflected target still gives a proper rotation", "[rigid]") {
  const RowMatrixX3d p = random_points(10, 3);
  RowMatrixX3d q = p;
  q.col(0) *= -1.0;  // mirror image: no rotation fits exactly
  const RigidFit fit = fit_rigid(p, q);
  CHECK(fit.transform.topLeftCorner<3, 3>().determinant() == Approx(1.0).margin(1e-12));
  CHECK(fit.rms > 0.1);
}

TEST_CASE("degenerate sources give finite, documented results", "[rigid]") {
  SECTION("single point: identity rotation, displacement") {
    RowMatrixX3d p(1, 3), q(1, 3);
    p << 1, 2, 3;
    q << 4, 6, 8;
    const RigidFit fit = fit_rigid(p, q);
    CHECK(fit.rank == 0);
    CHECK((fit.transform.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).norm() < 1e-12);
    CHECK((fit.transform.topRightCorner<3, 1>() - Eigen::Vector3d(3, 4, 5)).norm() < 1e-12);
  }
  SECTION("collinear points: smallest rotation onto the target line") {
    RowMatrixX3d p(3, 3);
    p << 0, 0, 0, 1, 0, 0, 2, 0, 0;
    const Eigen::Matrix4d T = make_transform(0.8, {0, 0, 1}, {1, 1, 0});
    const RigidFit fit = fit_rigid(p, apply(T, p));
    CHECK(fit.rank == 1);
    CHECK(fit.transform.allFinite());
    CHECK(fit.rms < 1e-9);
    // Rotation about the z axis by 0.8 is the smallest one for a line in the xy plane.
    CHECK((fit.transform - T).cwiseAbs().maxCoeff() < 1e-9);
  }
  SECTION("coincident points") {
    RowMatrixX3d p = RowMatrixX3d::Ones(4, 3), q = RowMatrixX3d::Zero(4, 3);
    const RigidFit fit = fit_rigid(p, q);
    CHECK(fit.rank == 0);
    CHECK(fit.transform.allFinite());
  }
}

TEST_CASE("the affine rank is the eigenvalue test's on nearly planar and nearly collinear points", "[rigid]") {
  // fit_rigid skips the eigendecomposition where the scatter's invariants decide the rank:
  // the rank must still be the one the eigenvalues give, on both sides of the tolerance.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int seen[4] = {0, 0, 0, 0};
  for (int trial = 0; trial < 400; ++trial) {
    RowMatrixX3d p = random_points(7, 100 + trial);
    const double flat = std::pow(10.0, -9.0 + 8.0 * (trial % 20) / 19.0);  // 1e-9 .. 1e-1
    p.col(2) *= (trial % 2) ? flat : 1.0;
    if (trial % 4 == 3) p.col(1) *= flat;  // nearly collinear
    p.rowwise() += Eigen::RowVector3d(u(rng), u(rng), u(rng)) * std::pow(10.0, trial % 7);
    const RigidFit fit = fit_rigid(p, apply(make_transform(0.3, {1, 2, 3}, {0, 1, 0}), p));
    // the rule of fit_rigid's documentation, from an explicit eigendecomposition
    const Eigen::RowVector3d c = p.colwise().mean();
    const RowMatrixX3d d = p.rowwise() - c;
    PairMoments m;
    for (Index i = 0; i < p.rows(); ++i) m.add(d.row(i).transpose(), d.row(i).transpose());
    const Eigen::Vector3d cp = m.sum_p / m.count;
    const Eigen::Matrix3d S = m.sum_pp / m.count - cp * cp.transpose();
    const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(S).eigenvalues().cwiseMax(0.0);
    const double coord_sq = m.sum_pp.trace() / m.count;
    const double tol = 1e-12 * std::max(std::max(ev(2), 1e-300), 1e-6 * coord_sq);
    int rank = (ev(0) > tol) + (ev(1) > tol) + (ev(2) > tol);
    if (ev(2) <= 1e-24 * std::max(coord_sq, 1e-300)) rank = 0;
    CHECK(fit.rank == rank);
    ++seen[fit.rank];
  }
  CHECK(seen[2] > 20);  // both sides of the planar tolerance were exercised
  CHECK(seen[3] > 20);
  CHECK(seen[1] > 5);
}

TEST_CASE("kabsch_moments equal the sums they are defined by", "[rigid]") {
  const Index n = 40, F = 3, K = 4;
  const auto [p, q, lab, w] = random_moment_input(n, F, K, 3, 0.0);
  const KabschMoments m = kabsch_moments(p, q, lab, K, w);
  for (Index c = 0; c < K; ++c) {
    double mass = 0.0;
    Eigen::RowVector3d sp = Eigen::RowVector3d::Zero();
    for (Index i = 0; i < n; ++i)
      if (lab[i] == c) {
        mass += w[i];
        sp += w[i] * p.row(i);
      }
    CHECK(m.mass[c] == Approx(mass));
    CHECK((m.source_sum.row(c) - sp).norm() < 1e-12);
    const Eigen::RowVector3d centroid = sp / mass;
    for (Index f = 0; f < F; ++f) {
      Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
      Eigen::RowVector3d sq = Eigen::RowVector3d::Zero();
      for (Index i = 0; i < n; ++i)
        if (lab[i] == c) {
          H += w[i] * (p.row(i) - centroid).transpose() * q.row(f * n + i);
          sq += w[i] * q.row(f * n + i);
        }
      CHECK((m.cross.block(3 * c, 3 * f, 3, 3) - H).norm() < 1e-12);
      CHECK((m.target_sum.block(c, 3 * f, 1, 3) - sq).norm() < 1e-12);
    }
  }
  CHECK_THROWS_AS(kabsch_moments(p, q.topRows(F * n - 1), lab, K, w), std::invalid_argument);
  CHECK_THROWS_AS(kabsch_moments(p, q, lab, K - 1, w), std::invalid_argument);
  CHECK_THROWS_AS(kabsch_moments(p, q, lab, K, w.head(3)), std::invalid_argument);
}

TEST_CASE("kabsch_moments summed frame by frame in parallel equal the in-order sums", "[rigid]") {
  // 2,500 points x 50 frames: over the size at which the frames run in parallel
  const Index n = 2500, F = 50, K = 6;
  const auto [p, q, lab, w] = random_moment_input(n, F, K, 8, 1e3);
  const KabschMoments m = kabsch_moments(p, q, lab, K, w);
  // the same sums, point by point in order: equal to the last bit
  Eigen::MatrixXd cross = Eigen::MatrixXd::Zero(3 * K, 3 * F), target = Eigen::MatrixXd::Zero(K, 3 * F);
  for (Index i = 0; i < n; ++i) {
    const Index c = lab[i];
    for (Index f = 0; f < F; ++f)
      for (int b = 0; b < 3; ++b) {
        const double qb = q(f * n + i, b);
        target(c, 3 * f + b) += w[i] * qb;
        for (int a = 0; a < 3; ++a)
          cross(3 * c + a, 3 * f + b) += (p(i, a) - m.source_sum(c, a) / m.mass[c]) * w[i] * qb;
      }
  }
  CHECK(m.target_sum == target);
  CHECK(m.cross == cross);
}

TEST_CASE("kabsch_motions recover each cluster's known motion in every frame", "[rigid]") {
  const Index n = 60, F = 4, K = 3;
  const RowMatrixX3d p = random_points(static_cast<int>(n), 11);
  VectorXi lab(n);
  for (Index i = 0; i < n; ++i) lab[i] = i % 2;  // cluster 2 stays empty
  RowMatrixX3d q(F * n, 3);
  std::vector<Eigen::Matrix4d> truth;
  for (Index f = 0; f < F; ++f)
    for (Index c = 0; c < 2; ++c) {
      // turns of up to 4.6 rad about varied axes, one cluster 1e3 away
      truth.push_back(make_transform(0.9 * static_cast<double>(f + 1) + c, Eigen::Vector3d(1.0, c, 2.0 - f),
                                     Eigen::Vector3d(1e3 * static_cast<double>(c), -2.0, static_cast<double>(f))));
      for (Index i = 0; i < n; ++i)
        if (lab[i] == c) q.row(f * n + i) = apply(truth.back(), p.row(i));
    }
  const KabschMotions motions = kabsch_motions(kabsch_moments(p, q, lab, K, Eigen::VectorXd()), F);
  REQUIRE(motions.rotations.rows() == F * K);
  for (Index f = 0; f < F; ++f) {
    for (Index c = 0; c < 2; ++c) {
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(motions.rotations.row(f * K + c).data());
      const Eigen::Matrix4d& T = truth[static_cast<size_t>(f * 2 + c)];
      CHECK((R - T.topLeftCorner<3, 3>()).norm() < 1e-9);
      CHECK((motions.translations.row(f * K + c).transpose() - T.topRightCorner<3, 1>()).norm() < 1e-9);
    }
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(motions.rotations.row(f * K + 2).data());
    CHECK((R - Eigen::Matrix3d::Identity()).norm() == 0.0);
    CHECK(motions.translations.row(f * K + 2).norm() == 0.0);
  }
  // a mirrored target: the best proper rotation, never a reflection
  RowMatrixX3d mirrored = p;
  mirrored.col(0) *= -1.0;
  const KabschMotions m = kabsch_motions(kabsch_moments(p, mirrored, VectorXi::Zero(n), 1, Eigen::VectorXd()), 1);
  const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(m.rotations.row(0).data());
  CHECK(R.determinant() == Approx(1.0));
  CHECK((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-12);
  KabschMoments bad = kabsch_moments(p, q, lab, K, Eigen::VectorXd());
  CHECK_THROWS_AS(kabsch_motions(bad, F + 1), std::invalid_argument);
}

TEST_CASE("moments_cost is the summed squared residual under a given rigid transform", "[rigid]") {
  const RowMatrixX3d p = random_points(50, 11);
  const Eigen::Matrix4d T = make_transform(0.7, {1, 2, -1}, {0.5, -2.0, 1.0});
  RowMatrixX3d q = apply(T, p) + 0.05 * random_points(50, 12);
  PairMoments m;
  for (Index i = 0; i < p.rows(); ++i) m.add(p.row(i).transpose(), q.row(i).transpose());
  for (const Eigen::Matrix4d& S : {T, make_transform(-1.2, {0, 1, 1}, {3.0, 0.0, -1.0}), fit_rigid(m).transform}) {
    const double explicit_cost = (apply(S, p) - q).squaredNorm();
    CHECK(moments_cost(m, S) == Approx(explicit_cost).epsilon(1e-10));
  }
  // the best fit's cost is its rms residual over the points, and no transform does better
  const RigidFit best = fit_rigid(m);
  CHECK(moments_cost(m, best.transform) == Approx(best.rms * best.rms * 50).epsilon(1e-9));
  CHECK(moments_cost(m, best.transform) <= moments_cost(m, T));
  // an exact fit is zero, not a negative round-off
  PairMoments exact;
  const RowMatrixX3d moved = apply(T, p);
  for (Index i = 0; i < p.rows(); ++i) exact.add(p.row(i).transpose(), moved.row(i).transpose());
  CHECK(moments_cost(exact, T) >= 0.0);
  CHECK(moments_cost(exact, T) < 1e-10);
}

TEST_CASE("SE(3) log/exp round trip, including near identity and half turns", "[rigid]") {
  for (double angle : {0.0, 1e-9, 1e-5, 0.5, 2.5, 3.14159, M_PI - 1e-9}) {
    const Eigen::Matrix4d T = make_transform(angle, {0.2, 1, -0.4}, {0.3, -2, 1});
    const Vector6d xi = se3_log(T);
    CHECK(xi.allFinite());
    CHECK(xi.head<3>().norm() == Approx(angle).margin(1e-9));
    CHECK((se3_exp(xi) - T).cwiseAbs().maxCoeff() < 1e-8);
  }
  Vector6d xi;
  xi << 0.1, -0.2, 0.3, 1, 2, 3;
  CHECK((se3_log(se3_exp(xi)) - xi).norm() < 1e-12);
}

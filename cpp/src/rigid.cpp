#include "rigidseg/rigid.hpp"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rigidseg {

namespace {
Eigen::Matrix3d hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

// Smallest rotation taking unit vector a to unit vector b.
Eigen::Matrix3d rotation_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return Eigen::Quaterniond::FromTwoVectors(a, b).toRotationMatrix();
}
// The affine rank fit_rigid's eigenvalue test gives (2 or 3), read from the scatter's
// invariants where they decide it beyond round-off, else -1: most fits then need no
// eigendecomposition, and every decision is the one the eigenvalues would make.
// Bounds for eigenvalues 0 <= e0 <= e1 <= e2 of a PSD matrix with trace tr,
// c2 = e0 e1 + e0 e2 + e1 e2 and det = e0 e1 e2: tr / 3 <= e2 <= tr, e1 >= c2 / (3 tr),
// det / c2 <= e0 <= 3 det / c2. Margins of 1e-14 tr^k cover the invariants' round-off.
int clear_rank(const Eigen::Matrix3d& S, double coord_sq) {
  const double tr = S.trace();
  const double c2 = S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0) + S(0, 0) * S(2, 2) - S(0, 2) * S(2, 0) +
                    S(1, 1) * S(2, 2) - S(1, 2) * S(2, 1);
  const double tol_hi = 1e-12 * std::max(std::max(tr, 1e-300), 1e-6 * coord_sq);
  const double tol_lo = 1e-12 * std::max(std::max(tr / 3.0, 1e-300), 1e-6 * coord_sq);
  const double margin2 = 1e-14 * tr * tr, margin3 = 1e-14 * tr * tr * tr;
  if (!(c2 - margin2 > 6.0 * tol_hi * tr)) return -1;  // e1 > 2 tol: rank >= 2
  const double det = S.determinant();
  if (det - margin3 > 2.0 * tol_hi * (c2 + margin2)) return 3;
  if (3.0 * (det + margin3) < 0.5 * tol_lo * (c2 - margin2)) return 2;
  return -1;
}
}  // namespace

double moments_cost(const PairMoments& moments, const Eigen::Matrix4d& transform) {
  const Eigen::Matrix3d R = transform.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = transform.topRightCorner<3, 1>();
  // |R p + t - q|^2 = p.p + q.q + t.t + 2 t.(R p) - 2 t.q - 2 q.(R p); R^T R = I
  const double cost = moments.sum_pp.trace() + moments.sum_qq + moments.count * t.squaredNorm() +
                      2.0 * t.dot(R * moments.sum_p - moments.sum_q) - 2.0 * (R * moments.sum_pq).trace();
  return std::max(cost, 0.0);
}

RigidFit fit_rigid(const PairMoments& m) {
  RigidFit fit;
  if (m.count <= 0.0) return fit;
  const double n = m.count;
  const Eigen::Vector3d cp = m.sum_p / n;
  const Eigen::Vector3d cq = m.sum_q / n;
  // Centred cross-covariance and source scatter.
  const Eigen::Matrix3d cov = m.sum_pq / n - cp * cq.transpose();
  const Eigen::Matrix3d scatter = m.sum_pp / n - cp * cp.transpose();

  const double coord_sq = (m.sum_pp.trace() / n);
  int rank = clear_rank(scatter, coord_sq);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  if (rank < 0) {
    es.compute(scatter);
    const Eigen::Vector3d ev = es.eigenvalues().cwiseMax(0.0);  // ascending
    // Affine rank of the source: eigenvalues that are not round-off relative to the
    // largest spread (and to the coordinates' magnitude, so a point far from the origin
    // is still rank 0).
    const double scale_sq = std::max(ev(2), 1e-300);
    const double tol = 1e-12 * std::max(scale_sq, 1e-6 * coord_sq);
    rank = 0;
    for (int i = 0; i < 3; ++i) rank += ev(i) > tol ? 1 : 0;
    if (ev(2) <= 1e-24 * std::max(coord_sq, 1e-300)) rank = 0;
  }
  fit.rank = rank;

  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (rank == 1) {
    const Eigen::Vector3d a = es.eigenvectors().col(2);
    // Target direction: the covariance maps the source direction to the target spread.
    Eigen::Vector3d b = cov.transpose() * a;
    if (b.norm() > 0.0) R = rotation_between(a, b.normalized());
  } else if (rank >= 2) {
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Matrix3d& U = svd.matrixU();
    const Eigen::Matrix3d& V = svd.matrixV();
    Eigen::Vector3d d(1.0, 1.0, (V * U.transpose()).determinant() < 0.0 ? -1.0 : 1.0);
    R = V * d.asDiagonal() * U.transpose();
  }
  const Eigen::Vector3d t = cq - R * cp;
  fit.transform.setIdentity();
  fit.transform.topLeftCorner<3, 3>() = R;
  fit.transform.topRightCorner<3, 1>() = t;
  // sum |R p + t - q|^2 expanded in the moments:
  //   sum |Rp|^2 + n|t|^2 + sum|q|^2 + 2 t.R sum p - 2 sum q.(Rp) - 2 t.sum q
  const double sum_rp_sq = m.sum_pp.trace();
  const double sum_q_rp = (R * m.sum_pq).trace();  // sum q^T R p = tr(R sum p q^T)
  double sse = sum_rp_sq + n * t.squaredNorm() + m.sum_qq + 2.0 * t.dot(R * m.sum_p) -
               2.0 * sum_q_rp - 2.0 * t.dot(m.sum_q);
  fit.rms = std::sqrt(std::max(sse, 0.0) / n);
  return fit;
}

RigidFit fit_rigid(const PairMoments& moments, const Eigen::Vector3d& origin) {
  RigidFit fit = fit_rigid(moments);
  const Eigen::Matrix3d R = fit.transform.topLeftCorner<3, 3>();
  fit.transform.topRightCorner<3, 1>() += origin - R * origin;  // Tr(o) T' Tr(-o)
  return fit;
}

RigidFit fit_rigid(const Eigen::Ref<const RowMatrixX3d>& source,
                   const Eigen::Ref<const RowMatrixX3d>& target) {
  if (source.rows() != target.rows()) {
    throw std::invalid_argument("fit_rigid: source has " + std::to_string(source.rows()) +
                                " points, target has " + std::to_string(target.rows()));
  }
  if (source.rows() == 0) throw std::invalid_argument("fit_rigid: no points");
  // Centre first (numerically better than raw moments for far-off coordinates).
  const Eigen::RowVector3d origin = source.colwise().mean();
  PairMoments m;
  for (Index i = 0; i < source.rows(); ++i) {
    m.add((source.row(i) - origin).transpose(), (target.row(i) - origin).transpose());
  }
  RigidFit fit = fit_rigid(m);
  // Undo the shift: T = Tr(origin) T' Tr(-origin).
  const Eigen::Matrix3d R = fit.transform.topLeftCorner<3, 3>();
  const Eigen::Vector3d o = origin.transpose();
  fit.transform.topRightCorner<3, 1>() += o - R * o;
  // Exact residual from the points.
  double sse = 0.0;
  for (Index i = 0; i < source.rows(); ++i) {
    const Eigen::Vector3d p = source.row(i).transpose(), q = target.row(i).transpose();
    sse += (R * p + fit.transform.topRightCorner<3, 1>() - q).squaredNorm();
  }
  fit.rms = std::sqrt(sse / static_cast<double>(source.rows()));
  return fit;
}

Eigen::Vector3d so3_log(const Eigen::Matrix3d& R) {
  const double cos_theta = std::clamp((R.trace() - 1.0) * 0.5, -1.0, 1.0);
  const Eigen::Vector3d axis_sin(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double sin_theta = 0.5 * axis_sin.norm();
  const double theta = std::atan2(sin_theta, cos_theta);
  if (theta < 1e-6) {
    // theta / (2 sin theta) ~ 1/2 + theta^2/12
    return (0.5 + theta * theta / 12.0) * axis_sin;
  }
  if (cos_theta > -0.99) {
    return (theta / (2.0 * sin_theta)) * axis_sin;
  }
  // Near a half turn the antisymmetric part vanishes: read the axis from the symmetric
  // part, R + R^T = 2 cos I + 2 (1 - cos) a a^T, and its sign from the antisymmetric one.
  const Eigen::Matrix3d S = (R + R.transpose()) * 0.5 - cos_theta * Eigen::Matrix3d::Identity();
  int k = 0;
  S.diagonal().maxCoeff(&k);
  Eigen::Vector3d a = S.col(k) / std::sqrt(std::max(S(k, k) * (1.0 - cos_theta), 1e-300));
  a.normalize();
  if (a.dot(axis_sin) < 0.0) a = -a;
  return theta * a;
}

Vector6d se3_log(const Eigen::Matrix4d& T) {
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  const Eigen::Vector3d w = so3_log(R);
  const double theta = w.norm();
  const Eigen::Matrix3d W = hat(w);
  // V^-1 = I - W/2 + c W^2, c = (1 - theta sin / (2 (1 - cos))) / theta^2
  double c;
  if (theta < 1e-4) {
    c = 1.0 / 12.0 + theta * theta / 720.0;
  } else {
    c = (1.0 - theta * std::sin(theta) / (2.0 * (1.0 - std::cos(theta)))) / (theta * theta);
  }
  const Eigen::Vector3d u = t - 0.5 * (W * t) + c * (W * (W * t));
  Vector6d xi;
  xi << w, u;
  return xi;
}

Eigen::Matrix4d se3_exp(const Vector6d& xi) {
  const Eigen::Vector3d w = xi.head<3>(), u = xi.tail<3>();
  const double theta = w.norm();
  const Eigen::Matrix3d W = hat(w);
  double a, b, c;  // R = I + a W + b W^2, V = I + b W + c W^2
  if (theta < 1e-4) {
    const double t2 = theta * theta;
    a = 1.0 - t2 / 6.0;
    b = 0.5 - t2 / 24.0;
    c = 1.0 / 6.0 - t2 / 120.0;
  } else {
    a = std::sin(theta) / theta;
    b = (1.0 - std::cos(theta)) / (theta * theta);
    c = (theta - std::sin(theta)) / (theta * theta * theta);
  }
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Eigen::Matrix3d::Identity() + a * W + b * W * W;
  T.topRightCorner<3, 1>() = (Eigen::Matrix3d::Identity() + b * W + c * W * W) * u;
  return T;
}

Eigen::Matrix4d rigid_inverse(const Eigen::Matrix4d& T) {
  Eigen::Matrix4d inv = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d Rt = T.topLeftCorner<3, 3>().transpose();
  inv.topLeftCorner<3, 3>() = Rt;
  inv.topRightCorner<3, 1>() = -Rt * T.topRightCorner<3, 1>();
  return inv;
}

KabschMoments kabsch_moments(const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& targets,
                             const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
                             const Eigen::Ref<const Eigen::VectorXd>& weights) {
  const Index n = source.rows(), K = num_clusters;
  if (labels.size() != n) throw std::invalid_argument("kabsch_moments: labels must have one entry per source point");
  if (n == 0 || targets.rows() % n != 0)
    throw std::invalid_argument("kabsch_moments: targets must hold whole frames of the " + std::to_string(n) +
                                " source points, got " + std::to_string(targets.rows()) + " rows");
  if (weights.size() != 0 && weights.size() != n)
    throw std::invalid_argument("kabsch_moments: weights must be empty or one per source point");
  if (K < 1 || labels.minCoeff() < 0 || labels.maxCoeff() >= K)
    throw std::invalid_argument("kabsch_moments: labels must lie in [0, num_clusters)");
  const Index F = targets.rows() / n;
  const bool weighted = weights.size() != 0;
  KabschMoments m;
  m.mass = Eigen::VectorXd::Zero(K);
  m.source_sum = RowMatrixX3d::Zero(K, 3);
  m.target_sum.setZero(K, 3 * F);
  m.cross.setZero(3 * K, 3 * F);
  // pass 1: weights and source sums (each sum in point order: w p, then added)
  for (Index i = 0; i < n; ++i) {
    const Index c = labels[i];
    const double w = weighted ? weights[i] : 1.0;
    m.mass[c] += w;
    for (int a = 0; a < 3; ++a) m.source_sum(c, a) += w * source(i, a);
  }
  RowMatrixX3d centroid(K, 3);
  for (Index c = 0; c < K; ++c) centroid.row(c) = m.source_sum.row(c) / (m.mass[c] > 0.0 ? m.mass[c] : 1.0);
  RowMatrixX3d centred(n, 3);  // w (p - c_p) of every point
  for (Index i = 0; i < n; ++i) {
    const Index c = labels[i];
    const double w = weighted ? weights[i] : 1.0;
    for (int a = 0; a < 3; ++a) centred(i, a) = (source(i, a) - centroid(c, a)) * w;
  }
  // pass 2: target sums and the cross moments, frame by frame. Each frame's sums are its
  // own columns and still run over the points in order, so the frames can go in
  // parallel with the same result; under about 1e5 point-frames a team costs more.
#pragma omp parallel for schedule(static) if (n * F > 100000)
  for (Index f = 0; f < F; ++f)
    for (Index i = 0; i < n; ++i) {
      const Index c = labels[i];
      const double w = weighted ? weights[i] : 1.0;
      for (int b = 0; b < 3; ++b) {
        const double q = targets(f * n + i, b);
        m.target_sum(c, 3 * f + b) += w * q;
        for (int a = 0; a < 3; ++a) m.cross(3 * c + a, 3 * f + b) += centred(i, a) * q;
      }
    }
  return m;
}

KabschMotions kabsch_motions(const KabschMoments& m, Index F) {
  const Index K = m.mass.size();
  if (F < 1 || m.source_sum.rows() != K || m.target_sum.rows() != K || m.target_sum.cols() != 3 * F ||
      m.cross.rows() != 3 * K || m.cross.cols() != 3 * F)
    throw std::invalid_argument("kabsch_motions: moments must be mass (K), source_sum (K, 3), target_sum (K, 3F) "
                                "and cross (3K, 3F) for F = " + std::to_string(F));
  KabschMotions out;
  out.rotations.resize(F * K, 9);
  out.translations.resize(F * K, 3);
  const Index M = F * K;
  // a team only pays for itself on many fits (waking one costs more than a few hundred)
#pragma omp parallel for schedule(static) if (M > 4096)
  for (Index i = 0; i < M; ++i) {
    const Index f = i / K, c = i % K;
    const double mass = m.mass[c] > 0.0 ? m.mass[c] : 1.0;
    const Eigen::Matrix3d H = m.cross.block<3, 3>(3 * c, 3 * f);
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d V = svd.matrixV();
    if ((V * svd.matrixU().transpose()).determinant() < 0.0) V.col(2) *= -1.0;
    const Eigen::Matrix3d R = V * svd.matrixU().transpose();
    const Eigen::Vector3d cp = m.source_sum.row(c).transpose() / mass;
    const Eigen::Vector3d cq = m.target_sum.block<1, 3>(c, 3 * f).transpose() / mass;
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(out.rotations.row(i).data()) = R;
    out.translations.row(i) = (cq - R * cp).transpose();
  }
  return out;
}

}  // namespace rigidseg

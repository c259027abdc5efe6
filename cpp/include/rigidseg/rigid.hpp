#pragma once
/// @file rigid.hpp
/// Closed-form rigid fits (the SVD form of Horn's absolute orientation) and the SE(3)
/// exponential and logarithm. Pure functions, thread-safe.
#include <Eigen/Core>

#include "rigidseg/types.hpp"

namespace rigidseg {

using Vector6d = Eigen::Matrix<double, 6, 1>;

/// Result of a rigid fit.
struct RigidFit {
  Eigen::Matrix4d transform = Eigen::Matrix4d::Identity();  ///< maps source to target
  double rms = 0.0;  ///< root mean square residual |T p - q| over the points
  int rank = 0;      ///< affine rank of the source points: 0 (one point), 1 (collinear), 2, 3
};

/// Accumulated first and second moments of a set of point pairs (p_i, q_i): enough to
/// fit the rigid transform, so callers can sum them over any subset in one pass.
struct PairMoments {
  double count = 0.0;
  Eigen::Vector3d sum_p = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_q = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sum_pq = Eigen::Matrix3d::Zero();  ///< sum p q^T
  Eigen::Matrix3d sum_pp = Eigen::Matrix3d::Zero();  ///< sum p p^T
  double sum_qq = 0.0;                                ///< sum |q|^2
  void add(const Eigen::Vector3d& p, const Eigen::Vector3d& q) {
    add_source(p);
    add_target(p, q);
  }
  /// The sums of add that read the source point only (count, sum_p, sum_pp): the same for
  /// every target frame, so callers fitting one source to many frames sum them once.
  void add_source(const Eigen::Vector3d& p) {
    count += 1.0;
    sum_p += p;
    sum_pp.noalias() += p * p.transpose();
  }
  /// The sums of add that read the target point (sum_q, sum_pq, sum_qq).
  void add_target(const Eigen::Vector3d& p, const Eigen::Vector3d& q) {
    sum_q += q;
    sum_pq.noalias() += p * q.transpose();
    sum_qq += q.squaredNorm();
  }
  /// This set's target sums with @p source's count, sum_p and sum_pp.
  void take_source(const PairMoments& source) {
    count = source.count;
    sum_p = source.sum_p;
    sum_pp = source.sum_pp;
  }
  /// The moments of the union of two pair sets.
  PairMoments& operator+=(const PairMoments& other) {
    count += other.count;
    sum_p += other.sum_p;
    sum_q += other.sum_q;
    sum_pq += other.sum_pq;
    sum_pp += other.sum_pp;
    sum_qq += other.sum_qq;
    return *this;
  }
};

/// Summed squared residual sum_i |R p_i + t - q_i|^2 of the pairs under a rigid
/// @p transform (R orthonormal), from their moments: exact up to the round-off of terms
/// of the size of the squared coordinates, and clamped at zero.
double moments_cost(const PairMoments& moments, const Eigen::Matrix4d& transform);

/// Best rigid transform (least squares) from accumulated moments.
///
/// Degenerate sources get documented, finite answers:
/// - rank 0 (a single point, or all points equal): identity rotation, the translation
///   moves the centroid onto the target centroid;
/// - rank 1 (collinear points, e.g. a two-point one-ring): the smallest rotation that
///   turns the source line onto the fitted target direction (the spin about the line
///   is not observable and is taken as zero);
/// - rank 2 (planar, including three points) and 3: the SVD solution with the
///   reflection guard (det R = +1).
/// The rms residual is computed from the moments (exact up to round-off).
RigidFit fit_rigid(const PairMoments& moments);

/// Same, for moments accumulated from points shifted by -origin (p - o, q - o), which
/// keeps the moments well conditioned far from the world origin; the returned
/// transform acts on unshifted points.
RigidFit fit_rigid(const PairMoments& moments, const Eigen::Vector3d& origin);

/// Best rigid transform mapping @p source onto @p target (row i to row i).
/// @param source @c size = [#P, 3]
/// @param target @c size = [#P, 3]
/// @throws std::invalid_argument if the sizes differ or there are no points
RigidFit fit_rigid(const Eigen::Ref<const RowMatrixX3d>& source,
                   const Eigen::Ref<const RowMatrixX3d>& target);

/// Per-cluster moments of a Kabsch fit from one source frame to many target frames, in
/// one pass over the points and without transposing the frames (kabsch_motions
/// finishes the fit: centroids, then one 3x3 SVD per cluster and frame). Sums run over
/// the points in index order.
struct KabschMoments {
  Eigen::VectorXd mass;  ///< @c size = [K]: sum of the weights
  RowMatrixX3d source_sum;  ///< @c size = [K, 3]: sum of w p
  /// @c size = [K, 3F]: sum of w q, frame f in columns 3f .. 3f+2
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> target_sum;
  /// @c size = [3K, 3F]: row 3c+a, column 3f+b holds sum over the cluster of
  /// w (p - c_p)_a q_b, with c_p the cluster's weighted source centroid
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> cross;
};

/// Kabsch moments of every cluster.
/// @param source  @c size = [n, 3]
/// @param targets @c size = [F n, 3], frame-major (frame f in rows f n .. f n + n - 1)
/// @param labels  @c size = [n], in [0, K)
/// @param num_clusters K
/// @param weights @c size = [n] or empty (all 1)
/// @throws std::invalid_argument on inconsistent sizes or labels out of range
KabschMoments kabsch_moments(const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& targets,
                             const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
                             const Eigen::Ref<const Eigen::VectorXd>& weights);

/// Every cluster's rigid motion in every frame from its Kabsch moments: with
/// H = U S V^T the SVD of the centred cross moments, R = V diag(1, 1, det(V U^T)) U^T
/// (no reflection) and t = c_q - R c_p. A cluster of zero mass gets R = I and t = 0.
struct KabschMotions {
  RowMatrixXd rotations;     ///< @c size = [F K, 9]: row f K + c, row-major R
  RowMatrixX3d translations;  ///< @c size = [F K, 3]
};

/// Rigid motions from kabsch_moments (or blend_bone_moments) of @p num_frames frames.
/// @throws std::invalid_argument if the moments' sizes disagree
KabschMotions kabsch_motions(const KabschMoments& moments, Index num_frames);

/// SE(3) logarithm: the twist (omega, u) with T = exp([omega]x, u), where omega is the
/// rotation vector (|omega| in [0, pi]) and u = V(omega)^-1 t [Murray, Li, Sastry 94].
/// Accurate near the identity and near half turns.
Vector6d se3_log(const Eigen::Matrix4d& transform);

/// SE(3) exponential, the inverse of se3_log.
Eigen::Matrix4d se3_exp(const Vector6d& twist);

/// SO(3) logarithm as a rotation vector.
Eigen::Vector3d so3_log(const Eigen::Matrix3d& rotation);

/// Inverse of a rigid transform (R^T, -R^T t).
Eigen::Matrix4d rigid_inverse(const Eigen::Matrix4d& transform);

}  // namespace rigidseg

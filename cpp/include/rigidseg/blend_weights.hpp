#pragma once
/// @file blend_weights.hpp
/// Linear-blend-skinning weights of every vertex over a few candidate bones: the weight
/// step of a skinning decomposition (Le and Deng's SSDR, 2012), used by
/// rigidseg/skinning_assign.py to give vertices near articulations to the bone that
/// dominates their motion (the paper's future work: better vertex assignment there).
///
/// For vertex v with rest position p and trajectory y_f, and bones j with motions
/// (R_fj, t_fj), the weights minimize
///   sum_f || sum_j w_j (R_fj p + t_fj) - y_f ||^2  subject to  w >= 0,  sum_j w_j = 1,
/// with at most @c max_influences of them nonzero. The sum-to-one constraint is a
/// heavy penalty row (1e3 times the candidates' rms prediction norm), the
/// non-negativity an exact active-set solve (Lawson-Hanson on the normal equations,
/// Bro and de Jong's formulation); past @c max_influences the largest weights are kept
/// and solved again.
///
/// The normal equations of a vertex do not need its predictions frame by frame: with
/// the per-frame products of two bones' motions summed over the frames once per bone
/// pair (sum_f R_fa^T R_fb, sum_f R_fa^T t_fb, sum_f t_fa . t_fb), a vertex's Gram
/// entry is a quadratic form in its rest position, so only the right-hand side reads the
/// frames.
///
/// Thread-safety: pure function; vertices run in parallel (OpenMP), each on its own row,
/// so results do not depend on the thread count.
#include <Eigen/Core>

#include "rigidseg/rigid.hpp"
#include "rigidseg/types.hpp"

namespace rigidseg {

/// Row-major dense matrix of doubles.
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Non-negative least squares on the normal equations: argmin w^T G w - 2 h^T w, w >= 0.
///
/// @param gram  @c size = [c, c], symmetric positive semi-definite (A^T A)
/// @param rhs   @c size = [c] (A^T b)
/// @return w, @c size = [c]
Eigen::VectorXd nnls_normal(const Eigen::MatrixXd& gram, const Eigen::VectorXd& rhs);

/// Blend weights of every vertex over its candidate bones (see the file comment).
///
/// @param rest          @c size = [n, 3], the reference frame
/// @param targets       @c size = [F * n, 3], the vertices in each frame, frame-major
/// @param rotations     @c size = [F * K, 9], bone j's rotation in frame f at row f*K+j, row-major 3x3
/// @param translations  @c size = [F * K, 3]
/// @param indptr        @c size = [n + 1], candidate lists in CSR form
/// @param candidates    bone indices in [0, K)
/// @param max_influences at least 1
/// @return weights, @c size = [n, K]; each row sums to 1 (to the penalty's precision)
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
RowMatrixXd blend_weights(const Eigen::Ref<const RowMatrixX3d>& rest, const Eigen::Ref<const RowMatrixX3d>& targets,
                          const Eigen::Ref<const RowMatrixXd>& rotations,
                          const Eigen::Ref<const RowMatrixX3d>& translations, const Eigen::Ref<const VectorXi>& indptr,
                          const Eigen::Ref<const VectorXi>& candidates, Index max_influences);

/// Kabsch moments of every bone for the bone step of the skinning decomposition.
///
/// For each vertex v and bone j with weight w = weights(v, j) > 1e-6: the point p_v
/// (rest) with Kabsch weight w^2 and, in frame f, the target
///   q = (y_fv - sum_i weights(v, i) (R_fi p_v + t_fi)) / w + (R_fj p_v + t_fj),
/// i.e. what the other bones leave of the vertex, divided by its weight: the rigid fit
/// of bone j to these minimizes the blend's squared error over its vertices with the
/// other bones fixed. Each frame's sums run in vertex order, frames in parallel
/// (OpenMP): results do not depend on the thread count.
///
/// @param rest          @c size = [n, 3]
/// @param targets       @c size = [F * n, 3], frame-major
/// @param rotations     @c size = [F * K, 9] (as blend_weights)
/// @param translations  @c size = [F * K, 3]
/// @param weights       @c size = [n, K]
/// @return the moments of kabsch_moments, one cluster per bone
/// @throws std::invalid_argument on inconsistent sizes
KabschMoments blend_bone_moments(const Eigen::Ref<const RowMatrixX3d>& rest,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Eigen::Ref<const RowMatrixXd>& rotations,
                                 const Eigen::Ref<const RowMatrixX3d>& translations,
                                 const Eigen::Ref<const RowMatrixXd>& weights);

}  // namespace rigidseg

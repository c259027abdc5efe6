#pragma once
/// @file motion_costs.hpp
/// How badly rigid motions explain vertices over frames: the data cost of boundary
/// refinement, D[v, c] = sum_f || R_fc p_v + t_fc - q_fv ||^2.

#include "rigidseg/types.hpp"

namespace rigidseg {

/// Every vertex's cost under every given motion, summed over the frames.
///
/// Each entry is the sum over frames f = 0 .. F-1, in order, of the squared residual
/// R_fc p_v + t_fc - q_fv, evaluated directly (not expanded into products whose terms
/// cancel). An entry depends only on its vertex's positions and its motion: computing
/// some motions, all of them, on any number of threads gives the same bits.
///
/// @param frames       @c size = [F n, 3], frame-major (frame f in rows f n .. f n + n - 1)
/// @param num_vertices n (> 0, dividing the rows of @p frames)
/// @param reference    frame of the positions p, in [0, F)
/// @param rotations    @c size = [F C, 9]: row f C + c, row-major R_fc
/// @param translations @c size = [F C, 3]
/// @return @c size = [n, C]
/// @throws std::invalid_argument on inconsistent sizes or a reference out of range
RowMatrixXd motion_costs(const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
                         const Eigen::Ref<const RowMatrixXd>& rotations,
                         const Eigen::Ref<const RowMatrixX3d>& translations);

/// Every vertex's cost under its own cluster's motion: entry v of the result is
/// motion_costs(...)(v, labels[v]), to the bit.
///
/// @param labels @c size = [n], in [0, C)
/// @return @c size = [n]
/// @throws std::invalid_argument as motion_costs, or on labels out of range
Eigen::VectorXd own_motion_costs(const Eigen::Ref<const RowMatrixX3d>& frames, Index num_vertices, Index reference,
                                 const Eigen::Ref<const RowMatrixXd>& rotations,
                                 const Eigen::Ref<const RowMatrixX3d>& translations,
                                 const Eigen::Ref<const VectorXi>& labels);

}  // namespace rigidseg

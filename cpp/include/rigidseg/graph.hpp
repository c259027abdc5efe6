#pragma once
/// @file graph.hpp
/// The weighted vertex graph of a cluster and its Laplacians (paper Section 5.1.2).
#include <Eigen/SparseCore>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// Edge weights w_ij = 1 / (d_ij + eps) from motion distances (paper Eq. 1; eps keeps
/// identical motions finite and sets the scale under which motions count as equal).
/// @throws std::invalid_argument if eps <= 0 or a distance is negative or not finite
Eigen::VectorXd motion_weights(const Eigen::Ref<const Eigen::VectorXd>& distances, double eps);

/// Symmetric normalized Laplacian L_sym = I - D^-1/2 W D^-1/2 of a weighted graph.
/// Its eigenpairs (lambda, x) give those of L_rw = I - D^-1 W as (lambda, D^-1/2 x),
/// i.e. the generalized problem L u = lambda D u of Shi and Malik.
/// @param edges   @c size = [#E, 2], indices in [0, num_vertices)
/// @param weights @c size = [#E], positive
/// @param degree  output, @c size = [#V]: D_ii = sum_j w_ij
/// @throws std::invalid_argument if a vertex has no incident edge (degree 0)
Eigen::SparseMatrix<double> normalized_laplacian(const Eigen::Ref<const RowMatrixX2i>& edges,
                                                 const Eigen::Ref<const Eigen::VectorXd>& weights,
                                                 Index num_vertices, Eigen::VectorXd& degree);

}  // namespace rigidseg

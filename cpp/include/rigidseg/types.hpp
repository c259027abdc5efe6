#pragma once
/// @file types.hpp
/// Fixed boundary types shared by the core and the bindings: float64 coordinates and
/// int64 indices, row-major, so that C-contiguous numpy arrays map without copies.
#include <Eigen/Core>
#include <cstdint>

namespace rigidseg {

using Index = std::int64_t;
/// Points, one per row: @c size = [#points, 3].
using RowMatrixX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
/// Triangles as vertex indices: @c size = [#faces, 3].
using RowMatrixX3i = Eigen::Matrix<Index, Eigen::Dynamic, 3, Eigen::RowMajor>;
/// Undirected edges as vertex index pairs: @c size = [#edges, 2].
using RowMatrixX2i = Eigen::Matrix<Index, Eigen::Dynamic, 2, Eigen::RowMajor>;
/// Row-major 4x4 transforms stacked: @c size = [#transforms, 16].
using RowMatrixX16d = Eigen::Matrix<double, Eigen::Dynamic, 16, Eigen::RowMajor>;
using VectorXi = Eigen::Matrix<Index, Eigen::Dynamic, 1>;
/// A dense row-major table, e.g. frames x pairs.
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace rigidseg

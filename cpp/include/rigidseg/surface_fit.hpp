#pragma once
/// @file surface_fit.hpp
/// Rigid motions of clusters fitted to a frame's own surface, and the cost of moving a
/// vertex with a cluster's motion, for unconstrained sequences.
///
/// A registration (register.hpp) smooths the motion across articulations: its rigidity
/// term makes neighbouring patches agree. Trajectories tracked through it therefore blur
/// the boundaries between parts. Here each cluster of a segmentation is instead aligned
/// rigidly onto the target frame's surface (ICP; the cluster's points start at the
/// motion fitted to the tracked trajectories), so a vertex near a boundary is judged by
/// where the surface really is.
///
/// The residual of a point y against its nearest target vertex q (normal n) is
/// r = y - q, weighted as  r^T M r,  M = n n^T + w_t (I - n n^T): the point-to-plane
/// distance, plus a small tangential part (w_t) so that the sliding of symmetric
/// surfaces (cylinders, planes) stays determined; optionally plus w_p ||y - p||^2 with p
/// the point's tracked position (its registration), which pins the tangential motion
/// to the registration's.
///
/// Thread-safety: pure functions; OpenMP inside the nearest-neighbour queries.
#include <vector>

#include <Eigen/Core>

#include "rigidseg/knn.hpp"
#include "rigidseg/types.hpp"

namespace rigidseg {

/// Options of the surface fit and costs.
struct SurfaceFitOptions {
  int iterations = 4;               ///< ICP rounds per cluster (correspondences re-estimated each)
  double tangential_weight = 0.1;   ///< w_t above, in [0, 1]
  double tracked_weight = 1e-3;     ///< w_p above, >= 0 (0: surface only)
  double normal_cos = 0.5;          ///< pairs whose normals' cosine is below this are rejected
  double reject_factor = 3.0;       ///< pairs farther than this times the median distance are rejected
  /// cost of a point whose moved normal disagrees with its target's (cosine below
  /// normal_cos), in squared length units; also the cap of any point's cost
  double mismatch_cost = 1.0;
};

/// A target frame: its vertices (in a kd-tree) and unit vertex normals.
struct SurfaceTarget {
  /// @param vertices @c size = [#T, 3]
  /// @param normals  @c size = [#T, 3], unit
  SurfaceTarget(const Eigen::Ref<const RowMatrixX3d>& vertices, const Eigen::Ref<const RowMatrixX3d>& normals);
  KdTree tree;
  RowMatrixX3d normals;
};

/// Fit every cluster's rigid motion onto the target surface, in place.
///
/// @param points     reference positions, @c size = [#V, 3]
/// @param normals    their unit normals, @c size = [#V, 3]
/// @param labels     cluster per point in [0, K), or negative (ignored), @c size = [#V]
/// @param target     the frame to align onto
/// @param tracked    tracked positions of the points in the target frame, @c size = [#V, 3],
///                   or 0 rows (then w_p is ignored)
/// @param rotations  in: initial rotations, out: fitted, @c size = [K, 9] row-major 3x3
/// @param translations in/out, @c size = [K, 3]
/// Clusters with fewer than 6 accepted pairs keep their initial motion.
/// @throws std::invalid_argument on inconsistent sizes
void fit_surface_motions(const Eigen::Ref<const RowMatrixX3d>& points,
                         const Eigen::Ref<const RowMatrixX3d>& normals, const Eigen::Ref<const VectorXi>& labels,
                         const SurfaceTarget& target, const Eigen::Ref<const RowMatrixX3d>& tracked,
                         Eigen::Ref<Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor>> rotations,
                         Eigen::Ref<RowMatrixX3d> translations, const SurfaceFitOptions& options);

/// Cost of moving point @c vertex[i] with cluster @c cluster[i]'s motion:
/// min(r^T M r + w_p ||y - p||^2, mismatch_cost), or mismatch_cost when the normals disagree.
/// @return @c size = [#pairs]
/// @throws std::invalid_argument on inconsistent sizes or out-of-range indices
Eigen::VectorXd surface_costs(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& normals, const Eigen::Ref<const VectorXi>& vertex,
                              const Eigen::Ref<const VectorXi>& cluster, const SurfaceTarget& target,
                              const Eigen::Ref<const RowMatrixX3d>& tracked,
                              const Eigen::Ref<const Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor>>& rotations,
                              const Eigen::Ref<const RowMatrixX3d>& translations, const SurfaceFitOptions& options);

}  // namespace rigidseg

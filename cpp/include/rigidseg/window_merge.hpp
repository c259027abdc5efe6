#pragma once
/// @file window_merge.hpp
/// The per-window merges of the time-varying segmentation (Python:
/// rigidseg.dynamic.window_merge.merge_static, which documents the tests): in one window,
/// adjacent clusters that one rigid motion explains almost as well as their own two
/// merge, the pair adding the least cost per vertex first, until no pair qualifies.
///
/// Every decision is a comparison of sums of the clusters' rigid-fit residuals, kept in
/// MergingClusterMoments across merges. The sums are taken in the order NumPy takes them
/// (sequentially over frames for per-cluster totals, NumPy's pairwise order for the few
/// totals the Python formulation reduces with ndarray.sum), so the merges are the same as
/// the Python formulation's.
///
/// Thread-safety: pure function, one thread.
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// The tests of merge_static and their constants (see the Python docstring).
struct StaticMergeOptions {
  double ratio = 1.25;          ///< union cost at most this times the two own costs (>= 1)
  double floor = 0.0;           ///< the tolerance: squared length per vertex and frame
  double worst_frame_sq = 2.25;  ///< (worst-frame factor)^2: the tolerance's bound in any one frame
  bool bridges = true;          ///< two clusters moving together merge across a thinner band
  double bridge_ratio = 10.0;   ///< one motion for the three at most this times their own costs
  double soft_ratio = 0.0;      ///< the soft test's ratio (0: off)
  double mean_edge = 1.0;       ///< the length unit of the soft test's constants
  double soft_level = 2.1e-3;   ///< both deform at least this much (own rms residual) ...
  double soft_combined = 2.8e-3;  ///< ... or the two together do
  double soft_extra_sq = 4.9e-5;  ///< (SOFT_EXTRA * mean_edge)^2: the union adds at most this per vertex and frame
  double soft_combined_gate = 5.0;  ///< the gate of the pairs that qualify by soft_combined only
  double gate = 0.0;            ///< each side within this times its own cost under the union's motion (0: off)
};

/// The merges of one window.
struct StaticMerges {
  VectorXi root;                           ///< @c size = [K]: the cluster each cluster's vertices ended in
  std::vector<std::pair<Index, Index>> merges;  ///< (kept, gone) clusters, in order
};

/// Merge adjacent clusters that do not move against each other over one window.
///
/// @param reference  @c size = [#V, 3], the window's first frame
/// @param targets    @c size = [m * #V, 3], its other frames, frame-major
/// @param labels     @c size = [#V], clusters 0..K-1, negative: no cluster
/// @param num_clusters K
/// @param adjacency  @c size = [P, 2], the pairs a < b of clusters that share a mesh edge, ascending
/// @param options    the tests and their constants
/// @return each cluster's final cluster and the merges; a merge keeps the larger cluster
///         (equal sizes: the lower index)
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
StaticMerges merge_static(const Eigen::Ref<const RowMatrixX3d>& reference,
                          const Eigen::Ref<const RowMatrixX3d>& targets, const Eigen::Ref<const VectorXi>& labels,
                          Index num_clusters, const Eigen::Ref<const RowMatrixX2i>& adjacency,
                          const StaticMergeOptions& options);

/// NumPy's sum of @p n doubles @p stride apart (ndarray.sum's pairwise summation: eight
/// partial sums in blocks of up to 128, halves above), so that C++ reproduces a sum the
/// Python formulation of an algorithm takes.
double numpy_sum(const double* values, Index n, Index stride = 1);

}  // namespace rigidseg

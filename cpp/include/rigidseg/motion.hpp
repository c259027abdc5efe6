#pragma once
/// @file motion.hpp
/// Per-vertex and per-cluster rigid motions over a time window, and the distances
/// between motions that weight the segmentation graph (paper Sections 5.1.1, 5.2, 6.3.2).
///
/// A window at frame k holds the reference positions (frame k) and @c m target frames
/// (k+1 .. k+m). Targets are passed stacked, @c size = [m * #V, 3], frame-major, which
/// is a (m, #V, 3) C-contiguous numpy array reshaped without a copy.
///
/// Thread-safety: all functions are pure; they use OpenMP threads internally.
#include <vector>

#include "rigidseg/mesh.hpp"
#include "rigidseg/rigid.hpp"
#include "rigidseg/types.hpp"

namespace rigidseg {

/// How two rigid motions are compared (paper Section 6.3.2).
enum class DistanceKind {
  Log,        ///< |log(Ti^-1 Tj)|^2 on SE(3), the paper's choice [MSZ94]
  Frobenius,  ///< |Ri - Rj|_F^2 + |ti - tj|^2 of the relative motion
  Residual    ///< cross residual: how badly each motion moves the other's points
};

/// How translations enter a distance.
struct DistanceOptions {
  DistanceKind kind = DistanceKind::Log;
  /// Length unit: translations are divided by it so that one threshold fits every model
  /// scale (rotations are in radians, already scale-free).
  double length_unit = 1.0;
  /// Express the relative motion about the edge midpoint (or the clusters' shared
  /// boundary) rather than about the world origin. Without it a pure rotation
  /// difference turns into a translation proportional to the distance to the origin.
  bool local_frame = true;
};

/// Rigid motion of every vertex's closed one-ring from the reference to each target.
struct VertexMotions {
  Index num_vertices = 0;
  Index num_frames = 0;
  /// transforms[f * num_vertices + v]: one-ring of v from the reference to target f
  std::vector<Eigen::Matrix4d> transforms;
  /// rms[f * num_vertices + v]: the fit's rms residual
  std::vector<double> rms;
};

/// Fit the rigid motion of each closed one-ring {v} + N(v) (paper Section 5.1.1).
/// Isolated vertices (no neighbours) get the identity rotation and their displacement.
/// @param reference @c size = [#V, 3]
/// @param targets   @c size = [m * #V, 3]
/// @throws std::invalid_argument on inconsistent sizes
VertexMotions fit_vertex_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Adjacency& rings);

/// As above, for the vertices with @p fit[v] set only (the others keep the identity and
/// rms 0): each one-ring's fit depends on its own vertices alone, so the fitted ones are
/// those of a call on every vertex.
/// @param fit @c size = [#V]
VertexMotions fit_vertex_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                 const Eigen::Ref<const RowMatrixX3d>& targets,
                                 const Adjacency& rings, const std::vector<char>& fit);

/// edge_motion_distances of @p edges, fitting the one-rings of their endpoints only.
Eigen::VectorXd window_edge_distances(const Eigen::Ref<const RowMatrixX3d>& reference,
                                      const Eigen::Ref<const RowMatrixX3d>& targets, const Adjacency& rings,
                                      const Eigen::Ref<const RowMatrixX2i>& edges,
                                      const DistanceOptions& options);

/// Squared distance between two rigid motions @p a and @p b (same source frame),
/// with translations expressed about @p center when options.local_frame is set.
/// For DistanceKind::Residual, use edge_motion_distances (it needs the points).
double transform_distance_sq(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b,
                             const Eigen::Vector3d& center, const DistanceOptions& options);

/// d_ij = sum over the window's target frames of the distance between the one-ring
/// motions of the edge's two vertices (paper Eq. 1, before inversion).
/// @param edges @c size = [#E, 2]
/// @return @c size = [#E], dimensionless (rotations in radians, lengths in length_unit)
Eigen::VectorXd edge_motion_distances(const Eigen::Ref<const RowMatrixX3d>& reference,
                                      const Eigen::Ref<const RowMatrixX3d>& targets,
                                      const VertexMotions& motions,
                                      const Eigen::Ref<const RowMatrixX2i>& edges,
                                      const DistanceOptions& options);

/// Rigid motion of every cluster over the window (Horn's fit on all its vertices).
struct ClusterMotions {
  Index num_clusters = 0;
  Index num_frames = 0;
  /// moments[c * num_frames + f], additive: the union of clusters sums them
  std::vector<PairMoments> moments;
  /// transforms[c * num_frames + f]
  std::vector<Eigen::Matrix4d> transforms;
  /// rms residual |T p - q| over the cluster's vertices, [c * num_frames + f]
  std::vector<double> rms;
  /// mean residual distance |T p - q| (the paper's residual error), [c * num_frames + f]
  std::vector<double> mean_residual;
};

/// Fit each cluster's rigid motion to each target frame.
/// @param labels @c size = [#V], values in [0, num_clusters) or negative (ignored)
ClusterMotions fit_cluster_motions(const Eigen::Ref<const RowMatrixX3d>& reference,
                                   const Eigen::Ref<const RowMatrixX3d>& targets,
                                   const Eigen::Ref<const VectorXi>& labels,
                                   Index num_clusters);

/// Distance between the motions of cluster pairs, summed over the window's frames: the
/// merge criterion of Section 5.2. For DistanceKind::Residual it is the squared rms
/// residual of the union's own rigid fit (in length units).
/// @param pairs   @c size = [#P, 2] cluster indices
/// @param centers @c size = [#P, 3] where each pair's relative motion is expressed
///                (e.g. the centroid of the vertices on their shared boundary)
Eigen::VectorXd cluster_pair_distances(const ClusterMotions& motions,
                                       const Eigen::Ref<const RowMatrixX2i>& pairs,
                                       const Eigen::Ref<const RowMatrixX3d>& centers,
                                       const DistanceOptions& options);

/// Each cluster's rigid-fit moments to each target frame, [c * m + f], summed in vertex
/// order about the reference's mean (so that the moments of a union are the sum).
/// @param labels @c size = [#V], values in [0, num_clusters) or negative (ignored)
/// @throws std::invalid_argument on inconsistent sizes or labels out of range
std::vector<PairMoments> cluster_moments(const Eigen::Ref<const RowMatrixX3d>& reference,
                                         const Eigen::Ref<const RowMatrixX3d>& targets,
                                         const Eigen::Ref<const VectorXi>& labels,
                                         Index num_clusters);

/// Rms residual of the best rigid fit of the union of two moment sets.
/// A pair (a, a) doubles the moments, which fits a's own motion and gives a's residual.
double union_rms(const PairMoments& a, const PairMoments& b);

/// Frame by frame, the mean squared residual of each pair's union rigid fit: the
/// per-frame terms of cluster_pair_distances with DistanceKind::Residual and unit length,
/// from one pass over the vertices per frame.
/// @param pairs @c size = [#P, 2] cluster indices; (c, c) gives cluster c's own residual
/// @return @c size = [m, #P]
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
RowMatrixXd cluster_pair_residuals(const Eigen::Ref<const RowMatrixX3d>& reference,
                                   const Eigen::Ref<const RowMatrixX3d>& targets,
                                   const Eigen::Ref<const VectorXi>& labels,
                                   Index num_clusters,
                                   const Eigen::Ref<const RowMatrixX2i>& pairs);

/// For each (vertex, cluster) pair, how badly the cluster's rigid motion over the window
/// moves the vertex: sum over the target frames of |R_cf p_v + t_cf - q_fv|^2, with each
/// cluster's motion to each frame fitted on all its vertices (as fit_cluster_motions).
/// @param labels   @c size = [#V], values in [0, num_clusters) or negative (ignored)
/// @param vertices @c size = [#P] vertex indices
/// @param clusters @c size = [#P] cluster indices
/// @return @c size = [#P], squared lengths summed over the frames
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
Eigen::VectorXd vertex_cluster_costs(const Eigen::Ref<const RowMatrixX3d>& reference,
                                     const Eigen::Ref<const RowMatrixX3d>& targets,
                                     const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
                                     const Eigen::Ref<const VectorXi>& vertices,
                                     const Eigen::Ref<const VectorXi>& clusters);

/// One sweep of boundary reassignment: the vertices that a neighbouring cluster's window
/// motion explains clearly better than their own cluster's, and where each goes.
///
/// A vertex's candidates are the clusters across its edges. With the errors of
/// vertex_cluster_costs, a candidate c is better when cost(v, c) < @p factor * own and
/// own - cost(v, c) > @p min_gain (gains under round-off do not count); a vertex moves to
/// its better candidate of lowest cost (equal costs: the lower cluster).
/// @param labels @c size = [#V], values in [0, num_clusters) or negative (ignored)
/// @return @c size = [#M, 2] rows (vertex, cluster), by ascending vertex
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
RowMatrixX2i boundary_moves(const Eigen::Ref<const RowMatrixX3d>& reference,
                            const Eigen::Ref<const RowMatrixX3d>& targets, const Eigen::Ref<const VectorXi>& labels,
                            Index num_clusters, const Eigen::Ref<const RowMatrixX2i>& edges, double factor,
                            double min_gain);

/// Rigid-fit moments of clusters that only merge, as in the per-window merges of the
/// time-varying segmentation. A merge re-sums the kept cluster's moments over its
/// vertices in vertex order, so every residual equals, to the last bit, what
/// cluster_pair_residuals gives on the merged labels, without a pass over the mesh.
class MergingClusterMoments {
 public:
  /// @param labels @c size = [#V], values in [0, num_clusters) or negative (ignored);
  ///        cluster c of the labels is slot c here, and keeps that slot when it merges.
  /// @throws std::invalid_argument on inconsistent sizes or labels out of range
  MergingClusterMoments(const Eigen::Ref<const RowMatrixX3d>& reference,
                        const Eigen::Ref<const RowMatrixX3d>& targets,
                        const Eigen::Ref<const VectorXi>& labels, Index num_clusters);

  /// Slot @p gone joins slot @p keep (and is empty afterwards).
  /// @throws std::invalid_argument on slots out of range or equal
  void merge(Index keep, Index gone);

  /// As cluster_pair_residuals, for pairs of slots: @c size = [m, #P].
  RowMatrixXd pair_residuals(const Eigen::Ref<const RowMatrixX2i>& pairs) const;

  /// Frame by frame, the mean squared residual of one rigid fit to the union of the
  /// slots in @p group: @c size = [m].
  Eigen::VectorXd group_residual(const std::vector<Index>& group) const;

  /// Each side's squared residual under the best rigid fit to the union of slots @p a
  /// and @p b, frame by frame, summed over the frames: (cost of a, cost of b).
  /// @throws std::invalid_argument on slots out of range
  Eigen::Vector2d side_costs(Index a, Index b) const;

  Index num_frames() const { return m_; }

 private:
  void check_slot(Index c) const;
  /// The moments of @p vertices in every frame, summed in their order into frames[0 .. m).
  void sum_into(const std::vector<Index>& vertices, PairMoments* frames) const;

  RowMatrixX3d reference_;
  RowMatrixX3d targets_;
  Eigen::Vector3d origin_;
  Index n_ = 0, m_ = 0;
  std::vector<std::vector<Index>> members_;  ///< each slot's vertices, ascending
  std::vector<PairMoments> moments_;         ///< [slot * m + f]
};

}  // namespace rigidseg

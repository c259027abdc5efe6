#pragma once
/// @file transfer.hpp
/// Vertex maps between consecutive frames (paper Section 4.2), label transfer with the
/// backward fill and component splitting (Section 5.3, reversed for the global mode of
/// Section 5.4), and the transport of points along a chain of registrations (the time
/// window).
///
/// Thread-safety: all functions are pure; they use OpenMP threads internally.
#include "rigidseg/types.hpp"

namespace rigidseg {

/// The two nearest-vertex maps of a registered pair.
struct VertexMaps {
  VectorXi forward;                 ///< vertex of F'_k -> nearest vertex of F_k+1, [#V_k]
  Eigen::VectorXd forward_dist_sq;  ///< squared distances, [#V_k]
  VectorXi backward;                ///< vertex of F_k+1 -> nearest vertex of F'_k, [#V_k+1]
  Eigen::VectorXd backward_dist_sq; ///< squared distances, [#V_k+1]
};

/// Forward and backward maps between the registered frame F'_k and the next frame.
/// @param registered @c size = [#V_k, 3] (F'_k)
/// @param next       @c size = [#V_k+1, 3] (F_k+1)
/// @throws std::invalid_argument if either is empty
VertexMaps vertex_maps(const Eigen::Ref<const RowMatrixX3d>& registered,
                       const Eigen::Ref<const RowMatrixX3d>& next);

/// Result of a label transfer.
struct TransferResult {
  /// label per destination vertex, in [0, num_labels); every label's vertices connected
  VectorXi labels;
  Index num_labels = 0;
  /// parent[l]: the source label that label l came from (l itself for kept labels,
  /// -1 for a label created on a destination component no source label reached)
  VectorXi parent;
  Index scattered = 0;  ///< destination vertices labelled by the scatter map
  Index gathered = 0;   ///< destination vertices labelled by the gather (fill) map
  Index split = 0;      ///< labels created by splitting across mesh components
  Index absorbed = 0;   ///< vertices of stray islands given to an adjacent label
};

/// Transfer labels from a source frame to a destination frame.
///
/// 1. Scatter: every source vertex i votes for label[i] at destination vertex
///    scatter[i]; a destination vertex takes its majority label (ties: smallest label).
/// 2. Gather: every destination vertex j still unlabelled takes label[gather[j]].
/// 3. Connectivity: each label is cut into connected pieces on the destination mesh.
///    Within one mesh component, the label's largest piece keeps it and smaller pieces
///    (stray islands of the maps) are absorbed by the adjacent labels, vertex by vertex
///    from their border (so the absorbing label stays connected). A label present on
///    several mesh components is split: its piece on the component holding most of its
///    vertices keeps the label, each other component's piece gets a new label
///    (num_labels, num_labels + 1, ...) whose parent is the original label.
///
/// Frame k -> k+1 (Section 5.3): scatter = forward map, gather = backward map.
/// Frame k+1 -> k, global mode (Section 5.4): scatter = backward map, gather = forward map.
///
/// @param source_labels @c size = [#Vs], labels >= 0 (negative = unlabelled, no vote)
/// @param scatter       @c size = [#Vs], source -> destination vertex
/// @param gather        @c size = [#Vd], destination -> source vertex
/// @param dest_edges    @c size = [#E, 2], edges of the destination mesh
/// @throws std::invalid_argument on sizes or indices out of range
TransferResult transfer_labels(const Eigen::Ref<const VectorXi>& source_labels,
                               const Eigen::Ref<const VectorXi>& scatter,
                               const Eigen::Ref<const VectorXi>& gather,
                               const Eigen::Ref<const RowMatrixX2i>& dest_edges);

/// Move points along a displacement field sampled at vertices: each point p becomes
/// p + sum_j w_j d_j over its @p k nearest vertices, w_j proportional to
/// 1 / (|p - v_j|^2 + eps^2) (eps = 1e-9 times the vertices' bounding box diagonal), so a
/// point sitting on a vertex takes exactly that vertex's displacement. This chains the
/// registrations of a time window: the positions of frame k's vertices in frame k+2 are
/// transport_points(F'_k, F_k+1, F'_k+1 - F_k+1).
/// @param points        @c size = [#P, 3]
/// @param vertices      @c size = [#V, 3]
/// @param displacements @c size = [#V, 3]
/// @throws std::invalid_argument unless 1 <= k <= #V and the sizes agree
RowMatrixX3d transport_points(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& vertices,
                              const Eigen::Ref<const RowMatrixX3d>& displacements, int k = 4);

/// Move points along a displacement field sampled at vertices, with linear precision:
/// each point takes the displacement of a weighted least-squares affine fit over its
/// @p k nearest vertices (weights 1 / (d^2 + h^2), h^2 the median over all points of
/// the squared distance to the k-th neighbour), with a ridge of @p ridge * trace / 3 on
/// the linear part for the directions the neighbours do not span (the surface normal).
/// A rigid or affine field is reproduced at points on the surface, which
/// transport_points() is not; a point sitting on a vertex takes that vertex's
/// displacement. This is how the window positions of an unconstrained sequence are
/// chained (rigidseg.unconstrained.chain_window).
/// @param points        @c size = [#P, 3]
/// @param vertices      @c size = [#V, 3]
/// @param displacements @c size = [#V, 3]
/// @throws std::invalid_argument unless the sizes agree and ridge >= 0
RowMatrixX3d transport_affine(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& vertices,
                              const Eigen::Ref<const RowMatrixX3d>& displacements, int k = 8,
                              double ridge = 1e-2);

}  // namespace rigidseg

#pragma once
/// @file mesh.hpp
/// Mesh connectivity: unique edges, one-rings (CSR), connected components.
/// All functions are pure and thread-safe.
#include <vector>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// Compressed one-ring adjacency: the neighbours of vertex @c v are
/// `neighbors[offsets[v] .. offsets[v+1])`, sorted ascending.
struct Adjacency {
  std::vector<Index> offsets;    ///< @c size = #V + 1
  std::vector<Index> neighbors;  ///< @c size = 2 #E
  Index num_vertices() const { return static_cast<Index>(offsets.size()) - 1; }
};

/// Unique undirected edges of a triangle mesh, each as (i, j) with i < j, sorted
/// lexicographically.
/// @param faces  @c size = [#F, 3], indices in [0, num_vertices)
/// @throws std::invalid_argument if an index is out of range
RowMatrixX2i mesh_edges(const Eigen::Ref<const RowMatrixX3i>& faces, Index num_vertices);

/// One-ring adjacency from an edge list (edges may be in any order, no duplicates).
/// @throws std::invalid_argument if an index is out of range
Adjacency vertex_adjacency(const Eigen::Ref<const RowMatrixX2i>& edges, Index num_vertices);

/// The k-ring neighbourhoods of a one-ring adjacency: the neighbours of @c v become every
/// vertex reached from @c v by a path of 1 .. @p rings edges (v itself excluded), sorted.
/// rings = 1 returns a copy. The per-vertex rigid fits of noisy input (registered
/// unconstrained sequences) use it: the fit's noise falls with the neighbourhood size.
/// @throws std::invalid_argument unless rings >= 1
Adjacency ring_neighbourhoods(const Adjacency& one_ring, int rings);

/// Split a labelling into connected pieces: two vertices share a piece iff they share a
/// label and are joined by a path of edges inside that label. Vertices whose label is
/// negative are ignored (piece -1).
/// @param labels @c size = [#V]
/// @return piece index per vertex, numbered 0.. in order of each piece's smallest vertex
VectorXi connected_pieces(const Eigen::Ref<const VectorXi>& labels,
                          const Eigen::Ref<const RowMatrixX2i>& edges);

/// Keep each label on its largest connected piece: one at a time, the smallest other
/// piece joins the neighbouring label it shares the most edges with (equal counts: the
/// lowest label), or takes the new label @p next_id when it has no neighbour; pieces are
/// found again after each move. Equal sizes: the piece with the lowest index (of
/// connected_pieces) keeps its label, and goes first among strays.
/// @param labels @c size = [#V], changed in place; negative labels are ignored
/// @return the next unused label after the new ones taken
/// @throws std::invalid_argument if an edge index is out of range
Index join_stray_pieces(Eigen::Ref<VectorXi> labels, const Eigen::Ref<const RowMatrixX2i>& edges, Index next_id);

}  // namespace rigidseg

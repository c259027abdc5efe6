#pragma once
/// @file graph_cut.hpp
/// Graph-cut label refinement on a mesh: one round of alpha expansions with a Potts
/// smoothness term, and the connectivity repair that follows every round
/// (rigidseg/boundary.py and rigidseg/surface.py compute the data costs and drive the
/// rounds). Each expansion is one minimum s-t cut (min_cut.hpp).
///
/// Both functions are deterministic functions of their inputs: ties go to the lowest
/// vertex, piece and label index.
///
/// Thread-safety: pure functions.
#include <Eigen/Core>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// Row-major (n, K) data costs: @c cost(v, c) is the cost of giving vertex v label c.
using CostMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using BoolVector = Eigen::Matrix<bool, Eigen::Dynamic, 1>;

/// Make every label's vertices connected on the mesh without adding labels.
///
/// Each label keeps its largest connected piece (ties: the piece holding the lowest
/// vertex); every other piece joins the label, among those of its neighbouring vertices,
/// whose cost summed over the piece is lowest (ties: the lowest label), all pieces of a
/// pass at once, until nothing moves. Pieces moved at once can swap labels back and forth;
/// after 20 passes the rest moves one piece at a time (the smallest first), which always
/// ends connected (except a label on two mesh components, which cannot be).
///
/// @param labels @c size = [n], in [0, K)
/// @param edges  @c size = [#E, 2], vertex indices in [0, n)
/// @param cost   @c size = [n, K]
/// @return the repaired labels, @c size = [n]
/// @throws std::invalid_argument on inconsistent sizes or indices out of range
VectorXi enforce_connected(const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const RowMatrixX2i>& edges,
                           const Eigen::Ref<const CostMatrix>& cost);

/// One alpha expansion: the switch of some of the @p free vertices to label @p alpha that
/// minimizes the data costs plus @p smoothness per edge whose ends differ (the other
/// vertices keep their labels), found by one minimum cut. The energy is scaled to
/// integers: 1000 units per @p smoothness, unary differences capped at 100 times
/// @p smoothness; the result is optimal to that precision.
///
/// @param labels     @c size = [n], in [0, K)
/// @param alpha      in [0, K)
/// @param cost       @c size = [n, K]
/// @param edges      @c size = [#E, 2]
/// @param smoothness Potts weight per cut edge, > 0
/// @param free       @c size = [n]; none of them labelled alpha
/// @param edge_weights @c size = [#E] (each edge's Potts weight is smoothness times its
///                   weight, e.g. a length, so the cut's cost measures the boundary's
///                   length whatever the triangulation) or empty (1 per edge)
/// @return 1 for the vertices that switch, @c size = [n]
/// @throws std::invalid_argument on inconsistent sizes, indices out of range,
///         smoothness <= 0 or a free vertex labelled alpha
BoolVector alpha_expansion(const Eigen::Ref<const VectorXi>& labels, Index alpha,
                           const Eigen::Ref<const CostMatrix>& cost, const Eigen::Ref<const RowMatrixX2i>& edges,
                           double smoothness, const Eigen::Ref<const BoolVector>& free,
                           const Eigen::Ref<const Eigen::VectorXd>& edge_weights = Eigen::VectorXd());

/// One round of graph-cut reassignment, then enforce_connected.
///
/// For alpha = 0 .. K-1 in turn (on the labels as the previous expansions left them):
/// the vertices that are @p valid, not labelled alpha and within @p band rings of
/// alpha's vertices may switch to alpha (one alpha_expansion).
///
/// @param labels     @c size = [n], in [0, K)
/// @param cost       @c size = [n, K]
/// @param edges      @c size = [#E, 2]
/// @param smoothness Potts weight per cut edge, > 0
/// @param band       rings around alpha's vertices that may switch, >= 0
/// @param valid      @c size = [n]; vertices that are not valid never switch
/// @param edge_weights as alpha_expansion
/// @return the new labels, @c size = [n]
/// @throws std::invalid_argument on inconsistent sizes, indices out of range,
///         smoothness <= 0 or band < 0
VectorXi expansion_round(const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const CostMatrix>& cost,
                         const Eigen::Ref<const RowMatrixX2i>& edges, double smoothness, int band,
                         const Eigen::Ref<const BoolVector>& valid,
                         const Eigen::Ref<const Eigen::VectorXd>& edge_weights = Eigen::VectorXd());

}  // namespace rigidseg

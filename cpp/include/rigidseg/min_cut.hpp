#pragma once
/// @file min_cut.hpp
/// Minimum s-t cuts (max-flow, Dinic's algorithm) for the graph-cut label refinements
/// (alpha expansions; rigidseg/boundary.py builds the graphs).
///
/// Thread-safety: pure function.
#include <Eigen/Core>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// The source side of a minimum s-t cut of a directed graph.
///
/// The source side returned is the set of nodes reachable from the source in the
/// residual graph of a maximum flow: the smallest source side of any minimum cut, the
/// same whichever maximum flow is found (so the result does not depend on the algorithm).
///
/// @param num_nodes   nodes 0 .. num_nodes-1
/// @param source      in [0, num_nodes)
/// @param sink        in [0, num_nodes), != source
/// @param tails       arc tails, @c size = [#A]
/// @param heads       arc heads, @c size = [#A] (parallel arcs add up; self-loops are ignored)
/// @param capacities  non-negative integer capacities, @c size = [#A]
/// @param flow_value  if not null, receives the maximum flow's value
/// @return 1 for the nodes on the source side, @c size = [num_nodes]
/// @throws std::invalid_argument on inconsistent sizes, indices out of range or a negative capacity
Eigen::Matrix<bool, Eigen::Dynamic, 1> min_cut_source_side(Index num_nodes, Index source, Index sink,
                                                          const Eigen::Ref<const VectorXi>& tails,
                                                          const Eigen::Ref<const VectorXi>& heads,
                                                          const Eigen::Ref<const VectorXi>& capacities,
                                                          Index* flow_value = nullptr);

}  // namespace rigidseg

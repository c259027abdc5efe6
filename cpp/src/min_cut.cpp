// Dinic's max-flow and the residual-reachable source side (see min_cut.hpp).
#include "rigidseg/min_cut.hpp"

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <vector>

namespace rigidseg {

namespace {

struct Arc {
  Index to;
  Index rev;  // index of the reverse arc in the head's list
  Index cap;  // residual capacity
};

class FlowGraph {
 public:
  explicit FlowGraph(Index n) : arcs_(static_cast<size_t>(n)), level_(n), next_(n) {}

  void add(Index u, Index v, Index cap) {
    if (u == v || cap == 0) return;
    auto& au = arcs_[static_cast<size_t>(u)];
    auto& av = arcs_[static_cast<size_t>(v)];
    au.push_back({v, static_cast<Index>(av.size()), cap});
    av.push_back({u, static_cast<Index>(au.size()) - 1, 0});
  }

  Index max_flow(Index s, Index t) {
    Index total = 0;
    while (levels(s, t)) {
      std::fill(next_.begin(), next_.end(), 0);
      total += blocking_flow(s, t);
    }
    return total;
  }

  /// Nodes reachable from s through arcs with residual capacity.
  Eigen::Matrix<bool, Eigen::Dynamic, 1> reachable(Index s) const {
    const Index n = static_cast<Index>(arcs_.size());
    Eigen::Matrix<bool, Eigen::Dynamic, 1> seen = Eigen::Matrix<bool, Eigen::Dynamic, 1>::Constant(n, false);
    std::vector<Index> queue{s};
    seen[s] = true;
    for (size_t h = 0; h < queue.size(); ++h)
      for (const Arc& a : arcs_[static_cast<size_t>(queue[h])])
        if (a.cap > 0 && !seen[a.to]) {
          seen[a.to] = true;
          queue.push_back(a.to);
        }
    return seen;
  }

 private:
  bool levels(Index s, Index t) {
    std::fill(level_.begin(), level_.end(), -1);
    std::vector<Index> queue{s};
    level_[static_cast<size_t>(s)] = 0;
    for (size_t h = 0; h < queue.size(); ++h) {
      const Index u = queue[h];
      for (const Arc& a : arcs_[static_cast<size_t>(u)])
        if (a.cap > 0 && level_[static_cast<size_t>(a.to)] < 0) {
          level_[static_cast<size_t>(a.to)] = level_[static_cast<size_t>(u)] + 1;
          queue.push_back(a.to);
        }
    }
    return level_[static_cast<size_t>(t)] >= 0;
  }

  // Augmenting paths along the level graph, found iteratively (paths can be thousands of
  // nodes long: no recursion).
  Index blocking_flow(Index s, Index t) {
    Index total = 0;
    std::vector<std::pair<Index, Index>> path;  // (node, arc index) from s
    Index u = s;
    while (true) {
      if (u == t) {
        Index f = std::numeric_limits<Index>::max();
        for (const auto& [node, ai] : path) f = std::min(f, arcs_[static_cast<size_t>(node)][static_cast<size_t>(ai)].cap);
        for (const auto& [node, ai] : path) {
          Arc& a = arcs_[static_cast<size_t>(node)][static_cast<size_t>(ai)];
          a.cap -= f;
          arcs_[static_cast<size_t>(a.to)][static_cast<size_t>(a.rev)].cap += f;
        }
        total += f;
        path.clear();
        u = s;
        continue;
      }
      auto& list = arcs_[static_cast<size_t>(u)];
      Index& i = next_[static_cast<size_t>(u)];
      while (i < static_cast<Index>(list.size())) {
        const Arc& a = list[static_cast<size_t>(i)];
        if (a.cap > 0 && level_[static_cast<size_t>(a.to)] == level_[static_cast<size_t>(u)] + 1) break;
        ++i;
      }
      if (i == static_cast<Index>(list.size())) {  // dead end: retreat
        if (u == s) break;
        level_[static_cast<size_t>(u)] = -1;
        u = path.back().first;
        path.pop_back();
        ++next_[static_cast<size_t>(u)];
        continue;
      }
      path.emplace_back(u, i);
      u = list[static_cast<size_t>(i)].to;
    }
    return total;
  }

  std::vector<std::vector<Arc>> arcs_;
  std::vector<Index> level_;
  std::vector<Index> next_;
};

}  // namespace

Eigen::Matrix<bool, Eigen::Dynamic, 1> min_cut_source_side(Index num_nodes, Index source, Index sink,
                                                          const Eigen::Ref<const VectorXi>& tails,
                                                          const Eigen::Ref<const VectorXi>& heads,
                                                          const Eigen::Ref<const VectorXi>& capacities,
                                                          Index* flow_value) {
  if (num_nodes < 2) throw std::invalid_argument("min_cut_source_side: need at least 2 nodes");
  if (source < 0 || source >= num_nodes || sink < 0 || sink >= num_nodes || source == sink)
    throw std::invalid_argument("min_cut_source_side: source and sink must be distinct nodes");
  if (tails.size() != heads.size() || tails.size() != capacities.size())
    throw std::invalid_argument("min_cut_source_side: tails, heads and capacities differ in length");
  const Index m = tails.size();
  if (m && (tails.minCoeff() < 0 || tails.maxCoeff() >= num_nodes || heads.minCoeff() < 0 ||
            heads.maxCoeff() >= num_nodes))
    throw std::invalid_argument("min_cut_source_side: an arc end is out of range");
  if (m && capacities.minCoeff() < 0) throw std::invalid_argument("min_cut_source_side: a capacity is negative");
  FlowGraph g(num_nodes);
  for (Index e = 0; e < m; ++e) g.add(tails[e], heads[e], capacities[e]);
  const Index flow = g.max_flow(source, sink);
  if (flow_value) *flow_value = flow;
  return g.reachable(source);
}

}  // namespace rigidseg

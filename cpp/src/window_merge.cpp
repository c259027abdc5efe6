#include "rigidseg/window_merge.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <stdexcept>
#include <string>

#include "rigidseg/motion.hpp"

namespace rigidseg {

double numpy_sum(const double* values, Index n, Index stride) {
  if (n < 8) {
    double res = 0.0;
    for (Index i = 0; i < n; ++i) res += values[i * stride];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int j = 0; j < 8; ++j) r[j] = values[j * stride];
    Index i = 8;
    for (; i < n - (n % 8); i += 8)
      for (int j = 0; j < 8; ++j) r[j] += values[(i + j) * stride];
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += values[i * stride];
    return res;
  }
  Index half = n / 2;
  half -= half % 8;
  return numpy_sum(values, half, stride) + numpy_sum(values + half * stride, n - half, stride);
}

namespace {

using Pairs = std::vector<std::pair<Index, Index>>;

// Per pair: the union's cost over the window, the two own costs summed, the worst frame's
// extra cost (merge_static's pair_costs).
struct PairCosts {
  std::vector<double> union_cost, parts, worst;
};

// The passing pairs of the merge test (merge_static's _static).
struct StaticTest {
  std::vector<char> ok, within;
  std::vector<double> per_vertex;
};

class WindowMerger {
 public:
  WindowMerger(const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
               const Eigen::Ref<const VectorXi>& labels, Index K, const Eigen::Ref<const RowMatrixX2i>& adjacency,
               const StaticMergeOptions& options)
      : moments_(reference, targets, labels, K),
        K_(K),
        m_(moments_.num_frames()),
        options_(options),
        alive_(static_cast<size_t>(K), 1),
        size_(static_cast<size_t>(K), 0.0),
        touch_(static_cast<size_t>(K * K), 0),
        fitted_(static_cast<size_t>(K * K), 0),
        residual_(static_cast<size_t>(K * K * m_), 0.0) {
    for (Index v = 0; v < labels.size(); ++v)
      if (labels[v] >= 0) size_[static_cast<size_t>(labels[v])] += 1.0;
    for (Index p = 0; p < adjacency.rows(); ++p) {
      const Index a = adjacency(p, 0), b = adjacency(p, 1);
      if (a < 0 || a >= K || b < 0 || b >= K || a == b)
        throw std::invalid_argument("merge_static: adjacency pair " + std::to_string(p) + " is out of range [0, " +
                                    std::to_string(K) + ") or joins a cluster to itself");
      touch_[static_cast<size_t>(a * K + b)] = touch_[static_cast<size_t>(b * K + a)] = 1;
    }
    root_.resize(K);
    std::iota(root_.data(), root_.data() + K, Index(0));
  }

  StaticMerges run() {
    StaticMerges out;
    while (true) {
      slots_.clear();
      for (Index s = 0; s < K_; ++s)
        if (alive_[static_cast<size_t>(s)]) slots_.push_back(s);
      const std::vector<Index> group = next_group();
      if (group.empty()) break;
      Index keep = group[0];
      for (const Index g : group)  // the largest; equal sizes: the lowest index
        if (size_[static_cast<size_t>(slots_[g])] > size_[static_cast<size_t>(slots_[keep])] ||
            (size_[static_cast<size_t>(slots_[g])] == size_[static_cast<size_t>(slots_[keep])] && g < keep))
          keep = g;
      forget(group);
      for (const Index g : group)
        if (g != keep) {
          merge(slots_[keep], slots_[g]);
          out.merges.emplace_back(slots_[keep], slots_[g]);
        }
    }
    out.root = root_;
    return out;
  }

 private:
  // Per frame, the mean squared residual of one fit to each pair's union (slot pairs),
  // kept until a merge changes one side: [p * m + f].
  std::vector<double> residuals(const Pairs& slot_pairs) {
    Pairs todo;
    for (const auto& [a, b] : slot_pairs)
      if (!fitted_[static_cast<size_t>(a * K_ + b)]) todo.emplace_back(a, b);
    if (!todo.empty()) {
      RowMatrixX2i rows(static_cast<Index>(todo.size()), 2);
      for (size_t i = 0; i < todo.size(); ++i) rows.row(static_cast<Index>(i)) << todo[i].first, todo[i].second;
      const RowMatrixXd fits = moments_.pair_residuals(rows);  // (m, T)
      for (size_t i = 0; i < todo.size(); ++i) {
        const auto [a, b] = todo[i];
        for (Index f = 0; f < m_; ++f) residual_[static_cast<size_t>((a * K_ + b) * m_ + f)] = fits(f, static_cast<Index>(i));
        fitted_[static_cast<size_t>(a * K_ + b)] = 1;
      }
    }
    std::vector<double> out(slot_pairs.size() * static_cast<size_t>(m_));
    for (size_t p = 0; p < slot_pairs.size(); ++p) {
      const auto [a, b] = slot_pairs[p];
      for (Index f = 0; f < m_; ++f)
        out[p * static_cast<size_t>(m_) + static_cast<size_t>(f)] = residual_[static_cast<size_t>((a * K_ + b) * m_ + f)];
    }
    return out;
  }

  // The clusters' own costs in each frame, own_[f * k + i] (dense indices).
  void own_costs() {
    const Index k = static_cast<Index>(slots_.size());
    Pairs self;
    for (const Index s : slots_) self.emplace_back(s, s);
    const std::vector<double> msq = residuals(self);
    own_.assign(static_cast<size_t>(m_ * k), 0.0);
    for (Index i = 0; i < k; ++i)
      for (Index f = 0; f < m_; ++f)
        own_[static_cast<size_t>(f * k + i)] = sz(i) * msq[static_cast<size_t>(i * m_ + f)];
  }

  PairCosts pair_costs(const Pairs& pairs) {
    const Index k = static_cast<Index>(slots_.size());
    Pairs slot_pairs;
    for (const auto& [a, b] : pairs) slot_pairs.emplace_back(slots_[a], slots_[b]);
    const std::vector<double> msq = residuals(slot_pairs);
    PairCosts c;
    c.union_cost.assign(pairs.size(), 0.0);
    c.parts.assign(pairs.size(), 0.0);
    c.worst.assign(pairs.size(), 0.0);
    for (size_t p = 0; p < pairs.size(); ++p) {
      const auto [a, b] = pairs[p];
      const double n_union = sz(a) + sz(b);
      for (Index f = 0; f < m_; ++f) {
        const double union_f = n_union * msq[p * static_cast<size_t>(m_) + static_cast<size_t>(f)];
        const double parts_f = own_[static_cast<size_t>(f * k + a)] + own_[static_cast<size_t>(f * k + b)];
        c.union_cost[p] += union_f;
        c.parts[p] += parts_f;
        c.worst[p] = std::max(c.worst[p], union_f - parts_f);
      }
    }
    return c;
  }

  StaticTest static_test(const Pairs& pairs, const PairCosts& c) const {
    StaticTest t;
    const double frames = static_cast<double>(m_);
    for (size_t p = 0; p < pairs.size(); ++p) {
      const double n_union = sz(pairs[p].first) + sz(pairs[p].second);
      const double extra = c.union_cost[p] - c.parts[p];
      const bool within =
          extra <= n_union * frames * options_.floor && c.worst[p] <= n_union * options_.floor * options_.worst_frame_sq;
      t.within.push_back(within);
      t.ok.push_back(c.union_cost[p] <= options_.ratio * c.parts[p] || within);
      t.per_vertex.push_back(extra / n_union);
    }
    return t;
  }

  // The passing pairs in order of the extra cost per vertex, least first.
  static std::vector<size_t> by_extra_cost(const StaticTest& t) {
    std::vector<size_t> order;
    for (size_t p = 0; p < t.ok.size(); ++p)
      if (t.ok[p]) order.push_back(p);
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return t.per_vertex[a] < t.per_vertex[b]; });
    return order;
  }

  std::vector<Index> next_group() {
    const Index k = static_cast<Index>(slots_.size());
    Pairs pairs;
    for (Index i = 0; i < k; ++i)
      for (Index j = i + 1; j < k; ++j)
        if (touches(i, j)) pairs.emplace_back(i, j);
    if (k < 2 || pairs.empty()) return {};
    own_costs();
    const PairCosts c = pair_costs(pairs);
    StaticTest t = static_test(pairs, c);
    const double inf = std::numeric_limits<double>::infinity();
    std::vector<double> limit(pairs.size(), options_.gate > 0 ? options_.gate : inf);
    if (options_.soft_ratio > 0) soft_test(pairs, c, t, limit);
    for (const size_t p : by_extra_cost(t)) {
      const auto [a, b] = pairs[p];
      if (t.within[p] || std::isinf(limit[p])) return {a, b};
      const std::pair<Index, Index> key(slots_[a], slots_[b]);
      auto it = factors_.find(key);
      if (it == factors_.end()) it = factors_.emplace(key, side_factor(a, b)).first;
      if (it->second <= limit[p]) return {a, b};
    }
    return options_.bridges ? bridge(pairs) : std::vector<Index>{};
  }

  // merge_static's _soft: pairs that pass the soft test join ok; those qualifying by their
  // summed own residual only get the tighter gate.
  void soft_test(const Pairs& pairs, const PairCosts& c, StaticTest& t, std::vector<double>& limit) const {
    const Index k = static_cast<Index>(slots_.size());
    const double frames = static_cast<double>(m_);
    std::vector<double> level(static_cast<size_t>(k));
    for (Index i = 0; i < k; ++i) {
      double total = 0.0;  // over the frames in order (ndarray.sum(axis=0))
      for (Index f = 0; f < m_; ++f) total += own_[static_cast<size_t>(f * k + i)];
      level[static_cast<size_t>(i)] = std::sqrt(total / std::max(sz(i) * frames, 1.0)) / options_.mean_edge;
    }
    for (size_t p = 0; p < pairs.size(); ++p) {
      const auto [a, b] = pairs[p];
      const double n_union = sz(a) + sz(b);
      const bool both = std::min(level[static_cast<size_t>(a)], level[static_cast<size_t>(b)]) >= options_.soft_level;
      const bool combined =
          std::sqrt(c.parts[p] / std::max(n_union * frames, 1.0)) / options_.mean_edge >= options_.soft_combined;
      const bool small = (c.union_cost[p] - c.parts[p]) / n_union <= frames * options_.soft_extra_sq;
      const bool passed = (both || combined) && c.union_cost[p] <= options_.soft_ratio * c.parts[p] && small;
      if (!passed || t.ok[p]) continue;
      if (!both) limit[p] = std::min(limit[p], options_.soft_combined_gate);
      t.ok[p] = 1;
    }
  }

  // The gate: the larger of the two sides' costs under the union's motion over their own,
  // both raised by the tolerance once over the window per vertex.
  double side_factor(Index a, Index b) const {
    const Index k = static_cast<Index>(slots_.size());
    const Eigen::Vector2d under = moments_.side_costs(slots_[a], slots_[b]);
    double factor = 0.0;
    const Index sides[2] = {a, b};
    for (int s = 0; s < 2; ++s) {
      const double own = numpy_sum(own_.data() + sides[s], m_, k);  // ndarray.sum of a column
      const double extra = options_.floor * static_cast<double>(static_cast<Index>(sz(sides[s])));
      factor = std::max(factor, (under[s] + extra) / (own + extra));
    }
    return factor;
  }

  // merge_static's _bridge: two clusters that do not touch, with a common neighbour
  // smaller than both, that pass the merge test, if one motion explains the three within
  // bridge_ratio.
  std::vector<Index> bridge(const Pairs& pairs) {
    const Index k = static_cast<Index>(slots_.size());
    std::vector<std::vector<Index>> around(static_cast<size_t>(k));
    for (const auto& [a, b] : pairs) {
      around[static_cast<size_t>(a)].push_back(b);
      around[static_cast<size_t>(b)].push_back(a);
    }
    std::map<std::pair<Index, Index>, Index> via;  // (a, c) -> the lowest common neighbour b
    for (Index b = 0; b < k; ++b) {
      std::vector<Index>& nb = around[static_cast<size_t>(b)];
      std::sort(nb.begin(), nb.end());
      for (size_t i = 0; i < nb.size(); ++i)
        for (size_t j = i + 1; j < nb.size(); ++j)
          if (!touches(nb[i], nb[j])) via.emplace(std::make_pair(nb[i], nb[j]), b);
    }
    Pairs bridged;
    std::vector<Index> middle;
    for (const auto& [ac, b] : via)
      if (sz(b) < std::min(sz(ac.first), sz(ac.second))) {
        bridged.push_back(ac);
        middle.push_back(b);
      }
    if (bridged.empty()) return {};
    const PairCosts c = pair_costs(bridged);
    const StaticTest t = static_test(bridged, c);
    for (const size_t q : by_extra_cost(t)) {
      const std::vector<Index> group = {bridged[q].first, bridged[q].second, middle[q]};
      if (group_ratio(group) <= options_.bridge_ratio) return group;
    }
    return {};
  }

  // One motion for the union of the group against their own motions, over the window.
  double group_ratio(const std::vector<Index>& group) const {
    const Index k = static_cast<Index>(slots_.size());
    double together = 0.0;
    for (const Index g : group) together += sz(g);
    std::vector<Index> slots;
    std::vector<double> own;  // column by column, as NumPy lays out own[:, group]
    for (const Index g : group) {
      slots.push_back(slots_[g]);
      for (Index f = 0; f < m_; ++f) own.push_back(own_[static_cast<size_t>(f * k + g)]);
    }
    double union_cost = 0.0;
    const Eigen::VectorXd msq = moments_.group_residual(slots);
    for (Index f = 0; f < m_; ++f) union_cost += together * msq[f];
    return union_cost / std::max(numpy_sum(own.data(), static_cast<Index>(own.size())), 1e-300);
  }

  void forget(const std::vector<Index>& group) {
    for (auto it = factors_.begin(); it != factors_.end();) {
      bool touched = false;
      for (const Index g : group) touched = touched || it->first.first == slots_[g] || it->first.second == slots_[g];
      it = touched ? factors_.erase(it) : std::next(it);
    }
  }

  void merge(Index keep, Index gone) {
    moments_.merge(keep, gone);
    for (Index s = 0; s < K_; ++s) {
      char& kept = touch_[static_cast<size_t>(keep * K_ + s)];
      kept = kept || touch_[static_cast<size_t>(gone * K_ + s)];
      touch_[static_cast<size_t>(s * K_ + keep)] = kept;
      touch_[static_cast<size_t>(gone * K_ + s)] = touch_[static_cast<size_t>(s * K_ + gone)] = 0;
    }
    touch_[static_cast<size_t>(keep * K_ + keep)] = 0;
    for (const Index s : {keep, gone})
      for (Index o = 0; o < K_; ++o) fitted_[static_cast<size_t>(s * K_ + o)] = fitted_[static_cast<size_t>(o * K_ + s)] = 0;
    size_[static_cast<size_t>(keep)] += size_[static_cast<size_t>(gone)];
    size_[static_cast<size_t>(gone)] = 0.0;
    for (Index s = 0; s < K_; ++s)
      if (root_[s] == gone) root_[s] = keep;
    alive_[static_cast<size_t>(gone)] = 0;
  }

  double sz(Index dense) const { return size_[static_cast<size_t>(slots_[dense])]; }
  bool touches(Index a, Index b) const { return touch_[static_cast<size_t>(slots_[a] * K_ + slots_[b])] != 0; }

  MergingClusterMoments moments_;
  Index K_, m_;
  StaticMergeOptions options_;
  std::vector<char> alive_;
  std::vector<double> size_;
  std::vector<char> touch_, fitted_;
  std::vector<double> residual_;
  VectorXi root_;
  std::vector<Index> slots_;  // the clusters left, ascending: dense index i is slot slots_[i]
  std::vector<double> own_;   // own_costs' [f * k + i]
  std::map<std::pair<Index, Index>, double> factors_;  // gate factors by slot pair
};

}  // namespace

StaticMerges merge_static(const Eigen::Ref<const RowMatrixX3d>& reference,
                          const Eigen::Ref<const RowMatrixX3d>& targets, const Eigen::Ref<const VectorXi>& labels,
                          Index num_clusters, const Eigen::Ref<const RowMatrixX2i>& adjacency,
                          const StaticMergeOptions& options) {
  if (!(options.ratio >= 1.0)) throw std::invalid_argument("merge_static: ratio must be >= 1");
  return WindowMerger(reference, targets, labels, num_clusters, adjacency, options).run();
}

}  // namespace rigidseg

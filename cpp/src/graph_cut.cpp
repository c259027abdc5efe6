#include "rigidseg/graph_cut.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "rigidseg/mesh.hpp"
#include "rigidseg/min_cut.hpp"

namespace rigidseg {

namespace {

void check_inputs(const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const RowMatrixX2i>& edges,
                  const Eigen::Ref<const CostMatrix>& cost, const char* where) {
  const Index n = labels.size();
  if (cost.rows() != n)
    throw std::invalid_argument(std::string(where) + ": cost must have one row per vertex (" + std::to_string(n) +
                                "), got " + std::to_string(cost.rows()));
  if (n && (labels.minCoeff() < 0 || labels.maxCoeff() >= cost.cols()))
    throw std::invalid_argument(std::string(where) + ": labels must lie in [0, " + std::to_string(cost.cols()) +
                                ")");
  if (edges.size() && (edges.minCoeff() < 0 || edges.maxCoeff() >= n))
    throw std::invalid_argument(std::string(where) + ": an edge vertex is out of range");
}

void check_edge_weights(const Eigen::Ref<const Eigen::VectorXd>& w, const Eigen::Ref<const RowMatrixX2i>& edges,
                        const char* what) {
  if (w.size() != 0 && w.size() != edges.rows())
    throw std::invalid_argument(std::string(what) + ": edge_weights must be empty or hold one weight per edge (" +
                                std::to_string(edges.rows()) + "), got " + std::to_string(w.size()));
  for (Index e = 0; e < w.size(); ++e)
    if (!(w[e] >= 0.0) || !std::isfinite(w[e]))
      throw std::invalid_argument(std::string(what) + ": edge_weights must be finite and >= 0");
}

// The connected pieces of each label (components of the edges inside a label, numbered
// by first vertex), their sizes and labels, and each label's main piece: its largest,
// the lowest-numbered among equals.
struct Pieces {
  VectorXi piece;
  Index count = 0;
  std::vector<Index> size, label, main_of;
  Pieces(const VectorXi& lab, const Eigen::Ref<const RowMatrixX2i>& edges, Index num_labels)
      : piece(connected_pieces(lab, edges)), main_of(static_cast<size_t>(num_labels), -1) {
    count = piece.size() ? piece.maxCoeff() + 1 : 0;
    size.assign(static_cast<size_t>(count), 0);
    label.assign(static_cast<size_t>(count), -1);
    for (Index v = 0; v < piece.size(); ++v) {
      ++size[static_cast<size_t>(piece[v])];
      label[static_cast<size_t>(piece[v])] = lab[v];
    }
    for (Index p = 0; p < count; ++p) {
      Index& best = main_of[static_cast<size_t>(label[static_cast<size_t>(p)])];
      if (best < 0 || size[static_cast<size_t>(p)] > size[static_cast<size_t>(best)]) best = p;
    }
  }
  bool stray(Index p) const { return main_of[static_cast<size_t>(label[static_cast<size_t>(p)])] != p; }
};

// Vertices within `rings` rings of `mask` (the mask included).
std::vector<char> dilate(const std::vector<char>& mask, const Adjacency& adjacency, int rings) {
  std::vector<char> out = mask;
  std::vector<Index> front;
  for (size_t v = 0; v < out.size(); ++v)
    if (out[v]) front.push_back(static_cast<Index>(v));
  for (int r = 0; r < rings && !front.empty(); ++r) {
    std::vector<Index> next;
    for (const Index v : front)
      for (Index k = adjacency.offsets[static_cast<size_t>(v)]; k < adjacency.offsets[static_cast<size_t>(v) + 1]; ++k) {
        const Index w = adjacency.neighbors[static_cast<size_t>(k)];
        if (!out[static_cast<size_t>(w)]) {
          out[static_cast<size_t>(w)] = 1;
          next.push_back(w);
        }
      }
    front.swap(next);
  }
  return out;
}

// One alpha expansion restricted to the vertices `free` (none labelled alpha): which of
// them switch to alpha. The sums run in the order of the NumPy version this replaced
// (edges with one free end, first end then second, then edges with both ends free), so
// the integer capacities, hence the cut, are the same.
std::vector<Index> expand(const Eigen::Ref<const VectorXi>& lab, Index alpha, const Eigen::Ref<const CostMatrix>& cost,
                          const Eigen::Ref<const RowMatrixX2i>& edges, const std::vector<char>& free, double lam0,
                          const Eigen::Ref<const Eigen::VectorXd>& edge_weights) {
  const bool weighted = edge_weights.size() > 0;
  const double lam = lam0;  // the integer scale; each edge's own weight is lam0 * edge_weights[e]
  const Index n = lab.size();
  std::vector<Index> idx, local(static_cast<size_t>(n), -1);
  for (Index v = 0; v < n; ++v)
    if (free[static_cast<size_t>(v)]) {
      local[static_cast<size_t>(v)] = static_cast<Index>(idx.size());
      idx.push_back(v);
    }
  const Index m = static_cast<Index>(idx.size());
  std::vector<double> c0(static_cast<size_t>(m)), c1(static_cast<size_t>(m));  // keep / switch
  for (Index i = 0; i < m; ++i) {
    const Index v = idx[static_cast<size_t>(i)];
    c0[static_cast<size_t>(i)] = cost(v, lab[v]);
    c1[static_cast<size_t>(i)] = cost(v, alpha);
  }
  const Index E = edges.rows();
  // edges with one free end: unary terms on the free end (adding 0 changes nothing)
  for (int pass = 0; pass < 2; ++pass)
    for (Index e = 0; e < E; ++e) {
      const Index a = edges(e, pass), b = edges(e, 1 - pass);
      if (!free[static_cast<size_t>(a)] || free[static_cast<size_t>(b)]) continue;
      const size_t i = static_cast<size_t>(local[static_cast<size_t>(a)]);
      const double w = weighted ? lam0 * edge_weights[e] : lam0;
      if (lab[a] != lab[b]) c0[i] += w;
      if (lab[b] != alpha) c1[i] += w;
    }
  // edges with both ends free: A = lam [l_u != l_v], B = C = lam, D = 0
  std::vector<Index> tails, heads;
  std::vector<double> pair;
  for (Index e = 0; e < E; ++e) {
    const Index u = edges(e, 0), v = edges(e, 1);
    if (!free[static_cast<size_t>(u)] || !free[static_cast<size_t>(v)]) continue;
    const double w = weighted ? lam0 * edge_weights[e] : lam0;
    const double a_term = lab[u] != lab[v] ? w : 0.0;
    const Index bu = local[static_cast<size_t>(u)], bv = local[static_cast<size_t>(v)];
    c1[static_cast<size_t>(bu)] += w - a_term;  // (C - A) x_u
    c0[static_cast<size_t>(bv)] += w;           // (D - C) x_v
    tails.push_back(bu);
    heads.push_back(bv);
    pair.push_back(2.0 * w - a_term);  // (B + C - A - D) (1 - x_u) x_v -> arc u -> v
  }
  // normalise the unaries, clip hopeless differences, scale to integers
  const double cap = 100.0 * lam, scale = 1000.0 / lam;
  bool any_keep = false, all_switch_cost = true;
  std::vector<Index> q0(static_cast<size_t>(m)), q1(static_cast<size_t>(m));
  for (size_t i = 0; i < static_cast<size_t>(m); ++i) {
    const double base = std::min(c0[i], c1[i]);
    q0[i] = static_cast<Index>(std::nearbyint(std::min(c0[i] - base, cap) * scale));
    q1[i] = static_cast<Index>(std::nearbyint(std::min(c1[i] - base, cap) * scale));
    any_keep = any_keep || q0[i] != 0;
    all_switch_cost = all_switch_cost && q1[i] > 0;
  }
  // No vertex prefers alpha and every one is tied to the source: nothing switches (most
  // expansions of the late rounds; building the flow graph is what costs).
  if (!any_keep && all_switch_cost) return {};
  const Index s = m, t = m + 1;
  std::vector<Index> at, ah, ac;
  at.reserve(static_cast<size_t>(2 * m) + tails.size());
  ah.reserve(at.capacity());
  ac.reserve(at.capacity());
  auto arc = [&](Index a, Index b, Index c) {
    if (c <= 0) return;
    at.push_back(a);
    ah.push_back(b);
    ac.push_back(c);
  };
  for (Index i = 0; i < m; ++i) arc(s, i, q1[static_cast<size_t>(i)]);
  for (Index i = 0; i < m; ++i) arc(i, t, q0[static_cast<size_t>(i)]);
  for (size_t k = 0; k < tails.size(); ++k) arc(tails[k], heads[k], static_cast<Index>(std::nearbyint(pair[k] * scale)));
  const Eigen::Map<const VectorXi> tails_v(at.data(), static_cast<Index>(at.size()));
  const Eigen::Map<const VectorXi> heads_v(ah.data(), static_cast<Index>(ah.size()));
  const Eigen::Map<const VectorXi> caps_v(ac.data(), static_cast<Index>(ac.size()));
  const BoolVector source_side = min_cut_source_side(m + 2, s, t, tails_v, heads_v, caps_v);
  std::vector<Index> switched;
  for (Index i = 0; i < m; ++i)
    if (!source_side[i]) switched.push_back(idx[static_cast<size_t>(i)]);
  return switched;
}

}  // namespace

VectorXi enforce_connected(const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const RowMatrixX2i>& edges,
                           const Eigen::Ref<const CostMatrix>& cost) {
  check_inputs(labels, edges, cost, "enforce_connected");
  VectorXi lab = labels;
  const Index n = lab.size(), K = cost.cols(), E = edges.rows();
  for (int pass = 0; pass < 20; ++pass) {
    const Pieces pieces(lab, edges, K);
    const VectorXi& piece = pieces.piece;
    const Index P = pieces.count;
    std::vector<Index> stray;
    for (Index p = 0; p < P; ++p)
      if (pieces.stray(p)) stray.push_back(p);
    if (stray.empty()) return lab;
    std::vector<Index> row_of(static_cast<size_t>(P), -1);  // stray piece -> row
    for (size_t r = 0; r < stray.size(); ++r) row_of[static_cast<size_t>(stray[r])] = static_cast<Index>(r);
    // each stray piece's summed cost per label (in vertex order) and its neighbouring labels
    CostMatrix piece_cost = CostMatrix::Zero(static_cast<Index>(stray.size()), K);
    for (Index v = 0; v < n; ++v) {
      const Index r = row_of[static_cast<size_t>(piece[v])];
      if (r >= 0) piece_cost.row(r) += cost.row(v);
    }
    std::vector<char> adjacent(stray.size() * static_cast<size_t>(K), 0);
    for (Index e = 0; e < E; ++e) {
      const Index a = edges(e, 0), b = edges(e, 1);
      if (lab[a] == lab[b]) continue;
      const Index ra = row_of[static_cast<size_t>(piece[a])], rb = row_of[static_cast<size_t>(piece[b])];
      if (ra >= 0) adjacent[static_cast<size_t>(ra * K + lab[b])] = 1;
      if (rb >= 0) adjacent[static_cast<size_t>(rb * K + lab[a])] = 1;
    }
    std::vector<Index> target(stray.size(), -1);
    bool changed = false;
    for (size_t r = 0; r < stray.size(); ++r) {
      for (Index c = 0; c < K; ++c)
        if (adjacent[r * static_cast<size_t>(K) + static_cast<size_t>(c)] &&
            (target[r] < 0 || piece_cost(static_cast<Index>(r), c) < piece_cost(static_cast<Index>(r), target[r])))
          target[r] = c;
      changed = changed || target[r] >= 0;  // an isolated mesh component has none
    }
    if (!changed) return lab;
    for (Index v = 0; v < n; ++v) {
      const Index r = row_of[static_cast<size_t>(piece[v])];
      if (r >= 0 && target[static_cast<size_t>(r)] >= 0) lab[v] = target[static_cast<size_t>(r)];
    }
  }
  // Still not connected after 20 passes: the pieces moved all at once can swap labels back
  // and forth (two stray pieces side by side, each joining the other's label). Then one
  // piece at a time, the smallest first: each move joins a piece to a neighbouring one, so
  // the number of pieces falls and this ends.
  while (true) {
    const Pieces pieces(lab, edges, K);
    const VectorXi& piece = pieces.piece;
    const Index P = pieces.count;
    // stray pieces with a neighbouring label (a whole mesh component has none)
    std::vector<char> touches(static_cast<size_t>(P), 0);
    for (Index e = 0; e < E; ++e)
      if (lab[edges(e, 0)] != lab[edges(e, 1)]) {
        touches[static_cast<size_t>(piece[edges(e, 0)])] = 1;
        touches[static_cast<size_t>(piece[edges(e, 1)])] = 1;
      }
    Index pick = -1;
    for (Index p = 0; p < P; ++p)
      if (pieces.stray(p) && touches[static_cast<size_t>(p)] &&
          (pick < 0 || pieces.size[static_cast<size_t>(p)] < pieces.size[static_cast<size_t>(pick)]))
        pick = p;
    if (pick < 0) return lab;
    Eigen::RowVectorXd summed = Eigen::RowVectorXd::Zero(K);
    std::vector<char> adjacent(static_cast<size_t>(K), 0);
    for (Index v = 0; v < n; ++v)
      if (piece[v] == pick) summed += cost.row(v);
    for (Index e = 0; e < E; ++e) {
      const Index a = edges(e, 0), b = edges(e, 1);
      if (lab[a] == lab[b]) continue;
      if (piece[a] == pick) adjacent[static_cast<size_t>(lab[b])] = 1;
      if (piece[b] == pick) adjacent[static_cast<size_t>(lab[a])] = 1;
    }
    Index to = -1;
    for (Index c = 0; c < K; ++c)
      if (adjacent[static_cast<size_t>(c)] && (to < 0 || summed[c] < summed[to])) to = c;
    for (Index v = 0; v < n; ++v)
      if (piece[v] == pick) lab[v] = to;
  }
}

BoolVector alpha_expansion(const Eigen::Ref<const VectorXi>& labels, Index alpha,
                           const Eigen::Ref<const CostMatrix>& cost, const Eigen::Ref<const RowMatrixX2i>& edges,
                           double smoothness, const Eigen::Ref<const BoolVector>& free,
                           const Eigen::Ref<const Eigen::VectorXd>& edge_weights) {
  check_inputs(labels, edges, cost, "alpha_expansion");
  check_edge_weights(edge_weights, edges, "alpha_expansion");
  const Index n = labels.size();
  if (free.size() != n)
    throw std::invalid_argument("alpha_expansion: free must have one entry per vertex (" + std::to_string(n) +
                                "), got " + std::to_string(free.size()));
  if (alpha < 0 || alpha >= cost.cols())
    throw std::invalid_argument("alpha_expansion: alpha must lie in [0, " + std::to_string(cost.cols()) + ")");
  if (!(smoothness > 0.0)) throw std::invalid_argument("alpha_expansion: smoothness must be > 0");
  std::vector<char> f(static_cast<size_t>(n));
  bool any = false;
  for (Index v = 0; v < n; ++v) {
    if (free[v] && labels[v] == alpha)
      throw std::invalid_argument("alpha_expansion: free vertex " + std::to_string(v) + " is already labelled alpha");
    any |= (f[static_cast<size_t>(v)] = free[v]) != 0;
  }
  BoolVector out = BoolVector::Zero(n);
  if (!any) return out;
  for (const Index v : expand(labels, alpha, cost, edges, f, smoothness, edge_weights)) out[v] = true;
  return out;
}

VectorXi expansion_round(const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const CostMatrix>& cost,
                         const Eigen::Ref<const RowMatrixX2i>& edges, double smoothness, int band,
                         const Eigen::Ref<const BoolVector>& valid, const Eigen::Ref<const Eigen::VectorXd>& edge_weights) {
  check_inputs(labels, edges, cost, "expansion_round");
  check_edge_weights(edge_weights, edges, "expansion_round");
  const Index n = labels.size(), K = cost.cols();
  if (valid.size() != n)
    throw std::invalid_argument("expansion_round: valid must have one entry per vertex (" + std::to_string(n) +
                                "), got " + std::to_string(valid.size()));
  if (!(smoothness > 0.0)) throw std::invalid_argument("expansion_round: smoothness must be > 0");
  if (band < 0) throw std::invalid_argument("expansion_round: band must be >= 0");
  const Adjacency adjacency = vertex_adjacency(edges, n);
  VectorXi lab = labels;
  std::vector<char> inside(static_cast<size_t>(n));
  for (Index alpha = 0; alpha < K; ++alpha) {
    bool any = false;
    for (Index v = 0; v < n; ++v) any |= (inside[static_cast<size_t>(v)] = lab[v] == alpha);
    if (!any) continue;
    std::vector<char> free = dilate(inside, adjacency, band);
    bool any_free = false;
    for (Index v = 0; v < n; ++v) {
      char& f = free[static_cast<size_t>(v)];
      f = f && !inside[static_cast<size_t>(v)] && valid[v];
      any_free |= f != 0;
    }
    if (!any_free) continue;
    for (const Index v : expand(lab, alpha, cost, edges, free, smoothness, edge_weights)) lab[v] = alpha;
  }
  return enforce_connected(lab, edges, cost);
}

}  // namespace rigidseg

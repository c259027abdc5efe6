#include "rigidseg/mesh.hpp"

#include <algorithm>
#include <map>
#include <numeric>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <utility>

namespace rigidseg {

namespace {
void check_index(Index v, Index n, const char* what) {
  if (v < 0 || v >= n) {
    throw std::invalid_argument(std::string(what) + " index " + std::to_string(v) +
                                " out of range: must satisfy 0 <= index < " + std::to_string(n));
  }
}

// Union-find with path halving; small and cache friendly.
struct DisjointSets {
  std::vector<Index> parent;
  explicit DisjointSets(Index n) : parent(static_cast<size_t>(n)) {
    std::iota(parent.begin(), parent.end(), Index{0});
  }
  Index find(Index x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  }
  void unite(Index a, Index b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;  // the smaller index stays root: deterministic numbering
  }
};
}  // namespace

RowMatrixX2i mesh_edges(const Eigen::Ref<const RowMatrixX3i>& faces, Index num_vertices) {
  std::vector<std::pair<Index, Index>> pairs;
  pairs.reserve(static_cast<size_t>(faces.rows()) * 3);
  for (Index f = 0; f < faces.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      Index a = faces(f, c), b = faces(f, (c + 1) % 3);
      check_index(a, num_vertices, "face vertex");
      check_index(b, num_vertices, "face vertex");
      if (a == b) continue;  // degenerate face corner: no edge
      if (a > b) std::swap(a, b);
      pairs.emplace_back(a, b);
    }
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  RowMatrixX2i edges(static_cast<Index>(pairs.size()), 2);
  for (size_t e = 0; e < pairs.size(); ++e) {
    edges(static_cast<Index>(e), 0) = pairs[e].first;
    edges(static_cast<Index>(e), 1) = pairs[e].second;
  }
  return edges;
}

Adjacency vertex_adjacency(const Eigen::Ref<const RowMatrixX2i>& edges, Index num_vertices) {
  Adjacency adj;
  adj.offsets.assign(static_cast<size_t>(num_vertices) + 1, 0);
  for (Index e = 0; e < edges.rows(); ++e) {
    check_index(edges(e, 0), num_vertices, "edge vertex");
    check_index(edges(e, 1), num_vertices, "edge vertex");
    ++adj.offsets[edges(e, 0) + 1];
    ++adj.offsets[edges(e, 1) + 1];
  }
  for (Index v = 0; v < num_vertices; ++v) adj.offsets[v + 1] += adj.offsets[v];
  adj.neighbors.resize(static_cast<size_t>(adj.offsets.back()));
  std::vector<Index> fill(adj.offsets.begin(), adj.offsets.end() - 1);
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = edges(e, 0), b = edges(e, 1);
    adj.neighbors[fill[a]++] = b;
    adj.neighbors[fill[b]++] = a;
  }
  for (Index v = 0; v < num_vertices; ++v) {
    std::sort(adj.neighbors.begin() + adj.offsets[v], adj.neighbors.begin() + adj.offsets[v + 1]);
  }
  return adj;
}

Adjacency ring_neighbourhoods(const Adjacency& one_ring, int rings) {
  if (rings < 1) throw std::invalid_argument("ring_neighbourhoods: rings must be >= 1, got " + std::to_string(rings));
  if (rings == 1) return one_ring;
  const Index n = one_ring.num_vertices();
  std::vector<std::vector<Index>> lists(static_cast<size_t>(n));
#pragma omp parallel
  {
    std::vector<int> depth(static_cast<size_t>(n), -1);  // per thread, reset after each vertex
    std::vector<Index> seen;
#pragma omp for schedule(dynamic, 256)
    for (Index v = 0; v < n; ++v) {
      seen.clear();
      seen.push_back(v);
      depth[v] = 0;
      for (size_t head = 0; head < seen.size(); ++head) {
        const Index u = seen[head];
        if (depth[u] == rings) continue;
        for (Index k = one_ring.offsets[u]; k < one_ring.offsets[u + 1]; ++k) {
          const Index w = one_ring.neighbors[k];
          if (depth[w] < 0) {
            depth[w] = depth[u] + 1;
            seen.push_back(w);
          }
        }
      }
      for (const Index u : seen) depth[u] = -1;
      std::vector<Index>& out = lists[static_cast<size_t>(v)];
      out.assign(seen.begin() + 1, seen.end());
      std::sort(out.begin(), out.end());
    }
  }
  Adjacency adj;
  adj.offsets.assign(static_cast<size_t>(n) + 1, 0);
  for (Index v = 0; v < n; ++v) adj.offsets[v + 1] = adj.offsets[v] + static_cast<Index>(lists[v].size());
  adj.neighbors.reserve(static_cast<size_t>(adj.offsets.back()));
  for (auto& l : lists) adj.neighbors.insert(adj.neighbors.end(), l.begin(), l.end());
  return adj;
}

VectorXi connected_pieces(const Eigen::Ref<const VectorXi>& labels,
                          const Eigen::Ref<const RowMatrixX2i>& edges) {
  const Index n = labels.size();
  DisjointSets sets(n);
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = edges(e, 0), b = edges(e, 1);
    check_index(a, n, "edge vertex");
    check_index(b, n, "edge vertex");
    if (labels[a] >= 0 && labels[a] == labels[b]) sets.unite(a, b);
  }
  VectorXi pieces = VectorXi::Constant(n, -1);
  std::vector<Index> root_piece(static_cast<size_t>(n), -1);
  Index next = 0;
  for (Index v = 0; v < n; ++v) {
    if (labels[v] < 0) continue;
    const Index r = sets.find(v);
    if (root_piece[r] < 0) root_piece[r] = next++;
    pieces[v] = root_piece[r];
  }
  return pieces;
}

Index join_stray_pieces(Eigen::Ref<VectorXi> labels, const Eigen::Ref<const RowMatrixX2i>& edges, Index next_id) {
  const Index n = labels.size();
  while (true) {
    const VectorXi pieces = connected_pieces(labels, edges);
    const Index num = n ? pieces.maxCoeff() + 1 : 0;
    std::vector<Index> size(static_cast<size_t>(num), 0), piece_label(static_cast<size_t>(num), -1);
    for (Index v = 0; v < n; ++v) {
      if (pieces[v] < 0) continue;
      ++size[static_cast<size_t>(pieces[v])];
      piece_label[static_cast<size_t>(pieces[v])] = labels[v];
    }
    // each label's largest piece keeps it (equal sizes: the lowest piece)
    std::unordered_map<Index, Index> keeper;
    for (Index p = 0; p < num; ++p) {
      auto it = keeper.find(piece_label[static_cast<size_t>(p)]);
      if (it == keeper.end()) {
        keeper.emplace(piece_label[static_cast<size_t>(p)], p);
      } else if (size[static_cast<size_t>(p)] > size[static_cast<size_t>(it->second)]) {
        it->second = p;
      }
    }
    Index stray = -1;  // the smallest piece that does not keep its label (equal sizes: the lowest)
    for (Index p = 0; p < num; ++p) {
      if (keeper[piece_label[static_cast<size_t>(p)]] == p) continue;
      if (stray < 0 || size[static_cast<size_t>(p)] < size[static_cast<size_t>(stray)]) stray = p;
    }
    if (stray < 0) return next_id;
    // the neighbouring label sharing most edges with it (equal counts: the lowest label)
    std::map<Index, Index> shared;
    for (Index e = 0; e < edges.rows(); ++e) {
      const Index a = pieces[edges(e, 0)], b = pieces[edges(e, 1)];
      if (a == stray && b != stray && b >= 0) ++shared[piece_label[static_cast<size_t>(b)]];
      if (b == stray && a != stray && a >= 0) ++shared[piece_label[static_cast<size_t>(a)]];
    }
    Index target = next_id;
    if (shared.empty()) {
      ++next_id;
    } else {
      Index most = -1;
      for (const auto& [label, count] : shared)
        if (count > most) {
          most = count;
          target = label;
        }
    }
    for (Index v = 0; v < n; ++v)
      if (pieces[v] == stray) labels[v] = target;
  }
}

}  // namespace rigidseg

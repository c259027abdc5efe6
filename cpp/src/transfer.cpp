#include "rigidseg/transfer.hpp"

#include <algorithm>
#include <deque>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include "rigidseg/knn.hpp"
#include "rigidseg/mesh.hpp"

namespace rigidseg {

VertexMaps vertex_maps(const Eigen::Ref<const RowMatrixX3d>& registered,
                       const Eigen::Ref<const RowMatrixX3d>& next) {
  if (registered.rows() < 1 || next.rows() < 1)
    throw std::invalid_argument("vertex_maps needs #V >= 1 in both frames, got " +
                                std::to_string(registered.rows()) + " and " + std::to_string(next.rows()));
  VertexMaps maps;
  const KdTree next_tree(next);
  next_tree.nearest(registered, maps.forward, maps.forward_dist_sq);
  const KdTree reg_tree(registered);
  reg_tree.nearest(next, maps.backward, maps.backward_dist_sq);
  return maps;
}

namespace {
void check_map(const Eigen::Ref<const VectorXi>& map, Index range, const char* what) {
  if (map.size() == 0) return;
  if (map.minCoeff() < 0 || map.maxCoeff() >= range)
    throw std::invalid_argument(std::string("transfer_labels: ") + what + " must hold indices in [0, " +
                                std::to_string(range) + ")");
}
}  // namespace

TransferResult transfer_labels(const Eigen::Ref<const VectorXi>& source_labels,
                               const Eigen::Ref<const VectorXi>& scatter,
                               const Eigen::Ref<const VectorXi>& gather,
                               const Eigen::Ref<const RowMatrixX2i>& dest_edges) {
  const Index Vs = source_labels.size();
  const Index Vd = gather.size();
  if (scatter.size() != Vs)
    throw std::invalid_argument("transfer_labels: scatter has " + std::to_string(scatter.size()) +
                                " entries, source_labels " + std::to_string(Vs));
  check_map(scatter, Vd, "scatter");
  check_map(gather, Vs, "gather");
  if (dest_edges.size() > 0 && (dest_edges.minCoeff() < 0 || dest_edges.maxCoeff() >= Vd))
    throw std::invalid_argument("transfer_labels: dest_edges must hold indices in [0, " + std::to_string(Vd) + ")");

  TransferResult res;
  Index L = Vs > 0 ? std::max<Index>(0, source_labels.maxCoeff() + 1) : 0;

  // 1. scatter with majority vote
  VectorXi labels = VectorXi::Constant(Vd, -1);
  {
    std::vector<std::pair<Index, Index>> votes;  // (dest, label)
    votes.reserve(static_cast<size_t>(Vs));
    for (Index i = 0; i < Vs; ++i)
      if (source_labels[i] >= 0) votes.emplace_back(scatter[i], source_labels[i]);
    std::sort(votes.begin(), votes.end());
    size_t a = 0;
    while (a < votes.size()) {
      size_t b = a;
      const Index dest = votes[a].first;
      Index best = -1, best_count = 0;
      while (b < votes.size() && votes[b].first == dest) {
        size_t c = b;
        while (c < votes.size() && votes[c].first == dest && votes[c].second == votes[b].second) ++c;
        const Index count = static_cast<Index>(c - b);
        if (count > best_count) {  // labels ascend: ties keep the smallest
          best_count = count;
          best = votes[b].second;
        }
        b = c;
      }
      labels[dest] = best;
      ++res.scattered;
      a = b;
    }
  }
  // 2. gather
  for (Index j = 0; j < Vd; ++j) {
    if (labels[j] >= 0) continue;
    const Index l = source_labels[gather[j]];
    if (l >= 0) {
      labels[j] = l;
      ++res.gathered;
    }
  }

  // 3. connectivity
  const VectorXi comp = connected_pieces(VectorXi::Zero(Vd), dest_edges);
  const VectorXi piece = connected_pieces(labels, dest_edges);
  const Index num_pieces = Vd > 0 ? piece.maxCoeff() + 1 : 0;
  std::vector<Index> piece_size(static_cast<size_t>(std::max<Index>(num_pieces, 0)), 0);
  std::vector<Index> piece_label(piece_size.size(), -1), piece_comp(piece_size.size(), -1);
  for (Index v = 0; v < Vd; ++v) {
    if (piece[v] < 0) continue;
    const size_t p = static_cast<size_t>(piece[v]);
    ++piece_size[p];
    piece_label[p] = labels[v];
    piece_comp[p] = comp[v];
  }
  // per (label, component): the largest piece; per label: vertices per component
  std::map<std::pair<Index, Index>, Index> best_piece;
  std::map<std::pair<Index, Index>, Index> count_lc;
  for (size_t p = 0; p < piece_size.size(); ++p) {
    const auto key = std::make_pair(piece_label[p], piece_comp[p]);
    auto it = best_piece.find(key);
    if (it == best_piece.end() || piece_size[p] > piece_size[static_cast<size_t>(it->second)])
      best_piece[key] = static_cast<Index>(p);
    count_lc[key] += piece_size[p];
  }
  // the component that keeps each label: the one holding most of its vertices
  std::map<Index, std::pair<Index, Index>> keep;  // label -> (count, comp)
  for (const auto& [key, cnt] : count_lc) {
    auto it = keep.find(key.first);
    if (it == keep.end() || cnt > it->second.first) keep[key.first] = {cnt, key.second};
  }
  std::vector<Index> parent;
  for (Index l = 0; l < L; ++l) parent.push_back(l);
  std::vector<Index> piece_new(piece_size.size(), -1);
  for (const auto& [key, p] : best_piece) {
    const Index l = key.first, c = key.second;
    if (keep[l].second == c) {
      piece_new[static_cast<size_t>(p)] = l;
    } else {
      piece_new[static_cast<size_t>(p)] = L++;
      parent.push_back(l);
      ++res.split;
    }
  }
  VectorXi out = VectorXi::Constant(Vd, -1);
  for (Index v = 0; v < Vd; ++v)
    if (piece[v] >= 0) out[v] = piece_new[static_cast<size_t>(piece[v])];

  // absorb islands (and unlabelled vertices) from their border, breadth first
  const Adjacency adj = vertex_adjacency(dest_edges, Vd);
  std::deque<Index> queue;
  for (Index v = 0; v < Vd; ++v) {
    if (out[v] >= 0) continue;
    for (Index k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k)
      if (out[adj.neighbors[static_cast<size_t>(k)]] >= 0) {
        queue.push_back(v);
        break;
      }
  }
  while (!queue.empty()) {
    const Index v = queue.front();
    queue.pop_front();
    if (out[v] >= 0) continue;
    // the most frequent label among labelled neighbours (ties: smallest)
    std::map<Index, Index> cnt;
    for (Index k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k) {
      const Index w = adj.neighbors[static_cast<size_t>(k)];
      if (out[w] >= 0) ++cnt[out[w]];
    }
    Index best = -1, bc = 0;
    for (const auto& [l, c] : cnt)
      if (c > bc) {
        bc = c;
        best = l;
      }
    out[v] = best;
    ++res.absorbed;
    for (Index k = adj.offsets[static_cast<size_t>(v)]; k < adj.offsets[static_cast<size_t>(v) + 1]; ++k) {
      const Index w = adj.neighbors[static_cast<size_t>(k)];
      if (out[w] < 0) queue.push_back(w);
    }
  }
  // components no label reached: one new label each
  std::map<Index, Index> comp_label;
  for (Index v = 0; v < Vd; ++v) {
    if (out[v] >= 0) continue;
    auto it = comp_label.find(comp[v]);
    if (it == comp_label.end()) {
      it = comp_label.emplace(comp[v], L++).first;
      parent.push_back(-1);
    }
    out[v] = it->second;
  }
  res.labels = out;
  res.num_labels = L;
  res.parent = Eigen::Map<const VectorXi>(parent.data(), static_cast<Index>(parent.size()));
  return res;
}

RowMatrixX3d transport_points(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& vertices,
                              const Eigen::Ref<const RowMatrixX3d>& displacements, int k) {
  if (displacements.rows() != vertices.rows())
    throw std::invalid_argument("transport_points: displacements has " + std::to_string(displacements.rows()) +
                                " rows, vertices " + std::to_string(vertices.rows()));
  if (k < 1 || k > vertices.rows())
    throw std::invalid_argument("transport_points: k must satisfy 1 <= k <= #V = " +
                                std::to_string(vertices.rows()) + ", got " + std::to_string(k));
  const KdTree tree(vertices);
  RowMatrixXi idx;
  RowMatrixXd d_sq;
  tree.k_nearest(points, k, idx, d_sq);
  const double diag = (vertices.colwise().maxCoeff() - vertices.colwise().minCoeff()).norm();
  const double eps_sq = std::max(1e-300, (1e-9 * diag) * (1e-9 * diag));
  RowMatrixX3d out(points.rows(), 3);
#pragma omp parallel for schedule(static)
  for (Index p = 0; p < points.rows(); ++p) {
    Eigen::RowVector3d acc = Eigen::RowVector3d::Zero();
    double wsum = 0.0;
    for (int j = 0; j < k; ++j) {
      const double w = 1.0 / (d_sq(p, j) + eps_sq);
      acc += w * displacements.row(idx(p, j));
      wsum += w;
    }
    out.row(p) = points.row(p) + acc / wsum;
  }
  return out;
}

RowMatrixX3d transport_affine(const Eigen::Ref<const RowMatrixX3d>& points,
                              const Eigen::Ref<const RowMatrixX3d>& vertices,
                              const Eigen::Ref<const RowMatrixX3d>& displacements, int k, double ridge) {
  if (displacements.rows() != vertices.rows())
    throw std::invalid_argument("transport_affine: displacements has " + std::to_string(displacements.rows()) +
                                " rows, vertices " + std::to_string(vertices.rows()));
  if (vertices.rows() < 1) throw std::invalid_argument("transport_affine: no vertices");
  if (!(ridge >= 0.0)) throw std::invalid_argument("transport_affine: ridge must be >= 0");
  k = std::max(1, std::min<int>(k, static_cast<int>(vertices.rows())));
  const KdTree tree(vertices);
  RowMatrixXi idx;
  RowMatrixXd d_sq;
  tree.k_nearest(points, k, idx, d_sq);
  RowMatrixX3d out(points.rows(), 3);
  if (points.rows() == 0) return out;
  // one spacing for the whole field (median distance to the k-th neighbour)
  std::vector<double> far(static_cast<size_t>(points.rows()));
  for (Index p = 0; p < points.rows(); ++p) far[static_cast<size_t>(p)] = d_sq(p, k - 1);
  auto mid = far.begin() + static_cast<std::ptrdiff_t>(far.size() / 2);
  std::nth_element(far.begin(), mid, far.end());
  double h_sq = *mid;
  if (far.size() % 2 == 0) h_sq = 0.5 * (h_sq + *std::max_element(far.begin(), mid));
  h_sq = std::max(h_sq, 1e-300);
#pragma omp parallel for schedule(static)
  for (Index p = 0; p < points.rows(); ++p) {
    const Eigen::RowVector3d q = points.row(p);
    if (d_sq(p, 0) <= 1e-18 * h_sq) {  // on a vertex: that vertex's displacement
      out.row(p) = q + displacements.row(idx(p, 0));
      continue;
    }
    double wsum = 0.0;
    Eigen::RowVector3d xm = Eigen::RowVector3d::Zero(), dm = Eigen::RowVector3d::Zero();
    for (int j = 0; j < k; ++j) {
      const double w = 1.0 / (d_sq(p, j) + h_sq);
      wsum += w;
      xm += w * (vertices.row(idx(p, j)) - q);
      dm += w * displacements.row(idx(p, j));
    }
    xm /= wsum;
    dm /= wsum;
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero(), B = Eigen::Matrix3d::Zero();
    for (int j = 0; j < k; ++j) {
      const double w = 1.0 / (d_sq(p, j) + h_sq) / wsum;
      const Eigen::RowVector3d x = vertices.row(idx(p, j)) - q - xm;
      const Eigen::RowVector3d d = displacements.row(idx(p, j)) - dm;
      C.noalias() += w * x.transpose() * x;
      B.noalias() += w * x.transpose() * d;
    }
    C.diagonal().array() += ridge * C.trace() / 3.0 + 1e-300;
    const Eigen::Matrix3d A = C.ldlt().solve(B);
    out.row(p) = q + dm - xm * A;
  }
  return out;
}

}  // namespace rigidseg

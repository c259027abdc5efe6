#include "rigidseg/spectral.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <Spectra/SymEigsShiftSolver.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <stdexcept>

#include "rigidseg/graph.hpp"
#include "rigidseg/mesh.hpp"

namespace rigidseg {

namespace {

// Shift-invert operator for Spectra with a sparse Cholesky (LDL^T) factorization:
// L_sym - sigma I is positive definite for sigma < 0, so LDL^T with AMD ordering is
// both faster and steadier than the LU that Spectra's SparseSymShiftSolve uses.
class LdltShiftSolve {
 public:
  using Scalar = double;
  explicit LdltShiftSolve(const Eigen::SparseMatrix<double>& mat) : mat_(mat) {}
  Eigen::Index rows() const { return mat_.rows(); }
  Eigen::Index cols() const { return mat_.cols(); }
  void set_shift(double sigma) {
    Eigen::SparseMatrix<double> shifted = mat_;
    for (Eigen::Index i = 0; i < shifted.rows(); ++i) shifted.coeffRef(i, i) -= sigma;
    solver_.compute(shifted);
    if (solver_.info() != Eigen::Success) {
      throw std::runtime_error("sparse LDL^T factorization of the shifted Laplacian failed");
    }
  }
  void perform_op(const double* x_in, double* y_out) const {
    Eigen::Map<const Eigen::VectorXd> x(x_in, mat_.rows());
    Eigen::Map<Eigen::VectorXd> y(y_out, mat_.rows());
    y.noalias() = solver_.solve(x);
  }

 private:
  const Eigen::SparseMatrix<double>& mat_;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver_;
};

// Uniform double in [0, 1) from a 64-bit engine, identical on every platform
// (std::uniform_real_distribution is implementation-defined).
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

VectorXi kmeans_once(const Eigen::Ref<const Eigen::MatrixXd>& X, int k, std::mt19937_64& rng,
                     int max_iterations, double& inertia) {
  const Index n = X.rows();
  const Index dim = X.cols();
  Eigen::MatrixXd centers(k, dim);
  // k-means++ seeding.
  Eigen::VectorXd dist_sq = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::infinity());
  Index first = static_cast<Index>(uniform01(rng) * static_cast<double>(n));
  centers.row(0) = X.row(std::min(first, n - 1));
  for (int c = 1; c < k; ++c) {
    for (Index i = 0; i < n; ++i) {
      dist_sq[i] = std::min(dist_sq[i], (X.row(i) - centers.row(c - 1)).squaredNorm());
    }
    const double total = dist_sq.sum();
    Index pick = n - 1;
    if (total > 0.0) {
      double target = uniform01(rng) * total, acc = 0.0;
      for (Index i = 0; i < n; ++i) {
        acc += dist_sq[i];
        if (acc > target) {
          pick = i;
          break;
        }
      }
    } else {
      pick = static_cast<Index>(uniform01(rng) * static_cast<double>(n));
      pick = std::min(pick, n - 1);
    }
    centers.row(c) = X.row(pick);
  }
  VectorXi labels = VectorXi::Constant(n, -1);
  for (int it = 0; it < max_iterations; ++it) {
    bool changed = false;
    inertia = 0.0;
    for (Index i = 0; i < n; ++i) {
      int best = 0;
      double best_d = std::numeric_limits<double>::infinity();
      for (int c = 0; c < k; ++c) {
        const double d = (X.row(i) - centers.row(c)).squaredNorm();
        if (d < best_d) {
          best_d = d;
          best = c;
        }
      }
      inertia += best_d;
      if (labels[i] != best) {
        labels[i] = best;
        changed = true;
      }
    }
    if (!changed) break;
    Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(k, dim);
    Eigen::VectorXd counts = Eigen::VectorXd::Zero(k);
    for (Index i = 0; i < n; ++i) {
      sums.row(labels[i]) += X.row(i);
      counts[labels[i]] += 1.0;
    }
    for (int c = 0; c < k; ++c) {
      if (counts[c] > 0) centers.row(c) = sums.row(c) / counts[c];
    }
  }
  return labels;
}

// Each vertex's piece after merges recorded as owner[piece] = the piece it joined.
VectorXi follow_owners(const VectorXi& pieces, const std::vector<Index>& owner) {
  VectorXi out(pieces.size());
  for (Index v = 0; v < pieces.size(); ++v) {
    Index p = pieces[v];
    while (owner[p] != p) p = owner[p];
    out[v] = p;
  }
  return out;
}

// Merge pieces smaller than min_size into the adjacent piece whose motion is closest
// (smallest mean edge distance across their shared edges), smallest piece first.
VectorXi absorb_small_pieces(const VectorXi& pieces, Index num_pieces,
                             const Eigen::Ref<const RowMatrixX2i>& edges,
                             const Eigen::Ref<const Eigen::VectorXd>& distances,
                             const Eigen::Ref<const Eigen::VectorXd>& mass, double min_size) {
  std::vector<Index> owner(static_cast<size_t>(num_pieces));
  std::iota(owner.begin(), owner.end(), Index{0});
  std::vector<double> size(static_cast<size_t>(num_pieces), 0.0);
  for (Index v = 0; v < pieces.size(); ++v) size[pieces[v]] += mass[v];
  // Shared boundary per piece pair: (sum of distances, number of edges).
  std::vector<std::map<Index, std::pair<double, Index>>> border(static_cast<size_t>(num_pieces));
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = pieces[edges(e, 0)], b = pieces[edges(e, 1)];
    if (a == b) continue;
    auto& ab = border[a][b];
    ab.first += distances[e];
    ab.second += 1;
    auto& ba = border[b][a];
    ba.first += distances[e];
    ba.second += 1;
  }
  std::vector<bool> alive(static_cast<size_t>(num_pieces), true);
  Index remaining = num_pieces;
  while (remaining > 1) {
    Index smallest = -1;
    for (Index p = 0; p < num_pieces; ++p) {
      if (alive[p] && size[p] < min_size && (smallest < 0 || size[p] < size[smallest])) smallest = p;
    }
    if (smallest < 0) break;
    Index target = -1;
    double best_mean = std::numeric_limits<double>::infinity();
    Index best_count = 0;
    for (const auto& [q, stats] : border[smallest]) {
      const double mean = stats.first / static_cast<double>(stats.second);
      if (mean < best_mean || (mean == best_mean && stats.second > best_count)) {
        best_mean = mean;
        best_count = stats.second;
        target = q;
      }
    }
    if (target < 0) {  // no neighbour (cannot happen in a connected graph)
      size[smallest] = min_size;
      continue;
    }
    // Fold `smallest` into `target`.
    owner[smallest] = target;
    size[target] += size[smallest];
    alive[smallest] = false;
    --remaining;
    for (const auto& [q, stats] : border[smallest]) {
      border[q].erase(smallest);
      if (q == target) continue;
      auto& tq = border[target][q];
      tq.first += stats.first;
      tq.second += stats.second;
      auto& qt = border[q][target];
      qt.first += stats.first;
      qt.second += stats.second;
    }
    border[target].erase(smallest);
    border[smallest].clear();
  }
  return follow_owners(pieces, owner);
}

// Median of a copy (the input order is kept).
double median_of(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid), values.end());
  return values[mid];
}

// Join adjacent pieces whose shared boundary shows no motion discontinuity (see
// SpectralOptions::min_cut_contrast), the lowest contrast first. Medians, not means:
// a piece that still contains other articulations has a few large distances inside
// it, which must not hide the contrast of this boundary.
VectorXi join_low_contrast(const VectorXi& pieces, Index num_pieces,
                           const Eigen::Ref<const RowMatrixX2i>& edges,
                           const Eigen::Ref<const Eigen::VectorXd>& distances, double min_contrast,
                           Index* joins) {
  std::vector<Index> owner(static_cast<size_t>(num_pieces));
  std::iota(owner.begin(), owner.end(), Index{0});
  std::vector<std::vector<double>> inner(static_cast<size_t>(num_pieces));
  std::map<std::pair<Index, Index>, std::vector<double>> cut;
  for (Index e = 0; e < edges.rows(); ++e) {
    Index a = pieces[edges(e, 0)], b = pieces[edges(e, 1)];
    if (a == b) {
      inner[a].push_back(distances[e]);
    } else {
      if (a > b) std::swap(a, b);
      cut[{a, b}].push_back(distances[e]);
    }
  }
  *joins = 0;
  const double floor = 1e-12;
  while (!cut.empty()) {
    double lowest = std::numeric_limits<double>::infinity();
    std::pair<Index, Index> best{-1, -1};
    for (const auto& [ab, c] : cut) {
      std::vector<double> both = inner[ab.first];
      both.insert(both.end(), inner[ab.second].begin(), inner[ab.second].end());
      const double contrast = median_of(c) / std::max(median_of(std::move(both)), floor);
      if (contrast < lowest) {
        lowest = contrast;
        best = ab;
      }
    }
    if (!(lowest < min_contrast)) break;
    const auto [a, b] = best;  // fold b into a
    std::vector<double> joined = std::move(cut[best]);
    cut.erase(best);
    owner[b] = a;
    inner[a].insert(inner[a].end(), inner[b].begin(), inner[b].end());
    inner[a].insert(inner[a].end(), joined.begin(), joined.end());
    inner[b].clear();
    std::map<std::pair<Index, Index>, std::vector<double>> updated;
    for (auto& [xy, c] : cut) {
      Index x = xy.first == b ? a : xy.first, y = xy.second == b ? a : xy.second;
      if (x > y) std::swap(x, y);
      auto& u = updated[{x, y}];
      u.insert(u.end(), c.begin(), c.end());
    }
    cut.swap(updated);
    ++*joins;
  }
  return follow_owners(pieces, owner);
}

// Renumber pieces 0.. by decreasing size (ties: smallest vertex first).
Index relabel_by_size(VectorXi& labels) {
  std::map<Index, std::pair<Index, Index>> stats;  // label -> (size, first vertex)
  for (Index v = 0; v < labels.size(); ++v) {
    auto it = stats.find(labels[v]);
    if (it == stats.end()) stats.emplace(labels[v], std::make_pair(Index{1}, v));
    else ++it->second.first;
  }
  std::vector<std::pair<Index, std::pair<Index, Index>>> order(stats.begin(), stats.end());
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
    if (a.second.first != b.second.first) return a.second.first > b.second.first;
    return a.second.second < b.second.second;
  });
  std::map<Index, Index> remap;
  for (size_t i = 0; i < order.size(); ++i) remap[order[i].first] = static_cast<Index>(i);
  for (Index v = 0; v < labels.size(); ++v) labels[v] = remap[labels[v]];
  return static_cast<Index>(order.size());
}

}  // namespace

int eigengap_choice(const Eigen::Ref<const Eigen::VectorXd>& lambda, int max_k, EigengapMode mode,
                    double* score) {
  const int upper = std::min<int>(max_k, static_cast<int>(lambda.size()) - 1);
  int best_k = 2;
  double best = -std::numeric_limits<double>::infinity();
  const double floor = 1e-12;  // eigenvalues below this are numerically zero
  for (int k = 2; k <= upper; ++k) {
    const double s = mode == EigengapMode::Relative
                         ? std::max(lambda[k], floor) / std::max(lambda[k - 1], floor)
                         : lambda[k] - lambda[k - 1];
    if (s > best) {
      best = s;
      best_k = k;
    }
  }
  if (score) *score = upper >= 2 ? best : 0.0;
  return best_k;
}

VectorXi kmeans(const Eigen::Ref<const Eigen::MatrixXd>& points, int k, std::uint64_t seed,
                int restarts, int max_iterations, double* inertia) {
  if (k < 1 || k > points.rows()) {
    throw std::invalid_argument("k must satisfy 1 <= k <= number of points (" +
                                std::to_string(points.rows()) + "), got " + std::to_string(k));
  }
  std::mt19937_64 rng(seed);
  VectorXi best;
  double best_inertia = std::numeric_limits<double>::infinity();
  for (int r = 0; r < std::max(1, restarts); ++r) {
    double value = 0.0;
    VectorXi labels = kmeans_once(points, k, rng, max_iterations, value);
    if (value < best_inertia) {
      best_inertia = value;
      best = labels;
    }
  }
  if (inertia) *inertia = best_inertia;
  return best;
}

SpectralResult spectral_split(const Eigen::Ref<const RowMatrixX2i>& edges,
                              const Eigen::Ref<const Eigen::VectorXd>& weights,
                              const Eigen::Ref<const Eigen::VectorXd>& edge_distances,
                              Index n, const SpectralOptions& opt) {
  if (edge_distances.size() != edges.rows()) {
    throw std::invalid_argument("edge_distances must have one entry per edge");
  }
  if (opt.max_clusters < 2) throw std::invalid_argument("max_clusters must be >= 2");
  if (opt.num_clusters < 0) throw std::invalid_argument("num_clusters must be >= 0");
  if (!(opt.shift < 0.0)) throw std::invalid_argument("shift must be < 0");
  SpectralResult result;
  result.labels = VectorXi::Zero(n);
  if (opt.vertex_mass.size() != 0 && opt.vertex_mass.size() != n) {
    throw std::invalid_argument("vertex_mass must be empty or hold one value per vertex");
  }
  const Eigen::VectorXd mass = opt.vertex_mass.size() == n ? opt.vertex_mass : Eigen::VectorXd::Ones(n);
  const double min_size = opt.min_cluster_size;
  const int wanted = opt.num_clusters > 0 ? opt.num_clusters : opt.max_clusters;
  if (mass.sum() < 2.0 * min_size || n < 3 || (opt.num_clusters > 0 && opt.num_clusters > n)) {
    result.message = "too small to split";
    return result;
  }
  Eigen::VectorXd degree;
  const Eigen::SparseMatrix<double> L = normalized_laplacian(edges, weights, n, degree);
  const int nev = static_cast<int>(std::min<Index>(wanted + 1, n - 1));
  Eigen::MatrixXd vectors;
  if (n <= opt.dense_below) {
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es{Eigen::MatrixXd(L)};
    result.eigenvalues = es.eigenvalues().head(nev);
    vectors = es.eigenvectors().leftCols(nev);
  } else {
    LdltShiftSolve op(L);
    const int ncv = static_cast<int>(std::min<Index>(n, std::max(2 * nev + 1, 20)));
    Spectra::SymEigsShiftSolver<LdltShiftSolve> eigs(op, nev, ncv, opt.shift);
    eigs.init();
    eigs.compute(Spectra::SortRule::LargestMagn, 1000, 1e-10, Spectra::SortRule::SmallestAlge);
    if (eigs.info() != Spectra::CompInfo::Successful) {
      result.converged = false;
      result.message = "eigensolver did not converge; cluster left whole";
      return result;
    }
    result.eigenvalues = eigs.eigenvalues();
    vectors = eigs.eigenvectors();
  }
  int k;
  if (opt.num_clusters > 0) {
    k = opt.num_clusters;
    result.best_score = std::numeric_limits<double>::infinity();
  } else {
    k = eigengap_choice(result.eigenvalues, opt.max_clusters, opt.eigengap_mode, &result.best_score);
    if (!(result.best_score >= opt.eigengap_threshold)) {
      result.message = "eigengap below threshold";
      return result;
    }
  }
  if (k <= 1) return result;
  // Shi-Malik: generalized eigenvectors u = D^-1/2 x of L u = lambda D u.
  Eigen::MatrixXd U = degree.cwiseSqrt().cwiseInverse().asDiagonal() * vectors.leftCols(k);
  // Scale-free k-means: give every eigenvector the same spread.
  for (int c = 0; c < k; ++c) {
    const double norm = U.col(c).norm();
    if (norm > 0.0) U.col(c) /= norm;
  }
  const VectorXi assignment =
      kmeans(U, k, opt.seed, opt.kmeans_restarts, opt.kmeans_max_iterations, nullptr);
  VectorXi pieces = connected_pieces(assignment, edges);
  const Index num_pieces = pieces.maxCoeff() + 1;
  result.pieces_before_absorption = num_pieces;
  VectorXi merged = absorb_small_pieces(pieces, num_pieces, edges, edge_distances, mass, min_size);
  if (opt.min_cut_contrast > 0.0) {
    merged = join_low_contrast(merged, num_pieces, edges, edge_distances, opt.min_cut_contrast,
                               &result.pieces_joined_by_contrast);
  }
  result.num_pieces = relabel_by_size(merged);
  result.labels = merged;
  result.chosen_k = k;
  if (result.num_pieces == 1) result.message = "all pieces absorbed or joined";
  return result;
}

}  // namespace rigidseg

#include "rigidseg/graph.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace rigidseg {

Eigen::VectorXd motion_weights(const Eigen::Ref<const Eigen::VectorXd>& distances, double eps) {
  if (!(eps > 0.0) || !std::isfinite(eps)) {
    throw std::invalid_argument("eps must be positive and finite, got " + std::to_string(eps));
  }
  Eigen::VectorXd w(distances.size());
  for (Index e = 0; e < distances.size(); ++e) {
    const double d = distances[e];
    if (!(d >= 0.0) || !std::isfinite(d)) {
      throw std::invalid_argument("edge " + std::to_string(e) +
                                  " has a negative or non-finite motion distance");
    }
    w[e] = 1.0 / (d + eps);
  }
  return w;
}

Eigen::SparseMatrix<double> normalized_laplacian(const Eigen::Ref<const RowMatrixX2i>& edges,
                                                 const Eigen::Ref<const Eigen::VectorXd>& weights,
                                                 Index n, Eigen::VectorXd& degree) {
  if (weights.size() != edges.rows()) {
    throw std::invalid_argument("weights has " + std::to_string(weights.size()) +
                                " entries for " + std::to_string(edges.rows()) + " edges");
  }
  degree = Eigen::VectorXd::Zero(n);
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = edges(e, 0), b = edges(e, 1);
    if (a < 0 || a >= n || b < 0 || b >= n || a == b) {
      throw std::invalid_argument("edge " + std::to_string(e) + " is a loop or out of range [0, " +
                                  std::to_string(n) + ")");
    }
    degree[a] += weights[e];
    degree[b] += weights[e];
  }
  for (Index v = 0; v < n; ++v) {
    if (!(degree[v] > 0.0)) {
      throw std::invalid_argument("vertex " + std::to_string(v) +
                                  " has no incident edge: the graph must be connected");
    }
  }
  const Eigen::VectorXd inv_sqrt = degree.cwiseSqrt().cwiseInverse();
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<size_t>(n + 2 * edges.rows()));
  for (Index v = 0; v < n; ++v) triplets.emplace_back(v, v, 1.0);
  for (Index e = 0; e < edges.rows(); ++e) {
    const Index a = edges(e, 0), b = edges(e, 1);
    const double value = -weights[e] * inv_sqrt[a] * inv_sqrt[b];
    triplets.emplace_back(a, b, value);
    triplets.emplace_back(b, a, value);
  }
  Eigen::SparseMatrix<double> L(n, n);
  L.setFromTriplets(triplets.begin(), triplets.end());
  return L;
}

}  // namespace rigidseg

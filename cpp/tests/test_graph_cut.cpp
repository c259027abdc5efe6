// Tests of graph_cut.hpp: alpha expansions against brute force over every switch of
// small random graphs; the connectivity repair on a hand-made strip; the round's
// invariants and input checks.
#include <catch2/catch.hpp>

#include <random>
#include <set>
#include <vector>

#include "rigidseg/graph_cut.hpp"
#include "rigidseg/mesh.hpp"

using namespace rigidseg;

namespace {

double energy(const VectorXi& lab, const CostMatrix& cost, const RowMatrixX2i& edges, double lam) {
  double e = 0.0;
  for (Index v = 0; v < lab.size(); ++v) e += cost(v, lab[v]);
  for (Index k = 0; k < edges.rows(); ++k) e += lab[edges(k, 0)] != lab[edges(k, 1)] ? lam : 0.0;
  return e;
}

// a path 0 - 1 - ... - (n-1)
RowMatrixX2i path_edges(Index n) {
  RowMatrixX2i e(n - 1, 2);
  for (Index i = 0; i + 1 < n; ++i) e.row(i) << i, i + 1;
  return e;
}

Index pieces_of(const VectorXi& lab, const RowMatrixX2i& edges) { return connected_pieces(lab, edges).maxCoeff() + 1; }

}  // namespace

TEST_CASE("alpha_expansion is optimal among every switch of the free vertices", "[graph_cut]") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> unit(0.0, 3.0);
  for (int trial = 0; trial < 60; ++trial) {
    const Index n = 9, K = 3, alpha = trial % 3;
    std::vector<std::pair<Index, Index>> list;
    for (Index i = 0; i < n; ++i)
      for (Index j = i + 1; j < n; ++j)
        if (rng() % 100 < 35) list.emplace_back(i, j);
    RowMatrixX2i edges(static_cast<Index>(list.size()), 2);
    for (size_t k = 0; k < list.size(); ++k) edges.row(static_cast<Index>(k)) << list[k].first, list[k].second;
    VectorXi lab(n);
    CostMatrix cost(n, K);
    BoolVector free(n);
    for (Index v = 0; v < n; ++v) {
      lab[v] = static_cast<Index>(rng() % K);
      for (Index c = 0; c < K; ++c) cost(v, c) = unit(rng);
      free[v] = lab[v] != alpha && rng() % 10 < 8;
    }
    const double lam = 0.7;
    const BoolVector sw = alpha_expansion(lab, alpha, cost, edges, lam, free);
    VectorXi got = lab;
    for (Index v = 0; v < n; ++v) {
      if (sw[v]) {
        REQUIRE(free[v]);
        got[v] = alpha;
      }
    }
    std::vector<Index> idx;
    for (Index v = 0; v < n; ++v)
      if (free[v]) idx.push_back(v);
    double best = 1e300;
    for (unsigned bits = 0; bits < (1u << idx.size()); ++bits) {
      VectorXi l2 = lab;
      for (size_t i = 0; i < idx.size(); ++i)
        if (bits & (1u << i)) l2[idx[i]] = alpha;
      best = std::min(best, energy(l2, cost, edges, lam));
    }
    // capacities are integers: 1/1000 of the smoothness per term
    CHECK(energy(got, cost, edges, lam) <= best + 0.01);
  }
}

TEST_CASE("enforce_connected: strays join their cheapest neighbour, main pieces stay", "[graph_cut]") {
  // path of 10: 0 0 0 1 1 0 0 1 1 1 -> label 0 has pieces {0,1,2} (main) and {5,6}
  const Index n = 10;
  const RowMatrixX2i edges = path_edges(n);
  VectorXi lab(n);
  lab << 0, 0, 0, 1, 1, 0, 0, 1, 1, 1;
  CostMatrix cost = CostMatrix::Zero(n, 2);
  // label 1 has pieces {3,4} and {7,8,9} (main); {3,4} can only join label 0
  VectorXi out = enforce_connected(lab, edges, cost);
  VectorXi expect(n);
  expect << 0, 0, 0, 0, 0, 1, 1, 1, 1, 1;  // {5,6} joins 1 (its only neighbour label), {3,4} joins 0
  CHECK(out == expect);
  CHECK(pieces_of(out, edges) == 2);
  // a label split into two equal pieces keeps the one with the lowest vertex
  VectorXi tie(6);
  tie << 0, 1, 1, 0, 2, 2;
  const RowMatrixX2i e6 = path_edges(6);
  CostMatrix c6 = CostMatrix::Zero(6, 3);
  c6(3, 2) = 1.0;  // vertex 3 (label 0's second piece) is cheaper under label 1
  const VectorXi out6 = enforce_connected(tie, e6, c6);
  CHECK(out6[0] == 0);
  CHECK(out6[3] == 1);
  CHECK(pieces_of(out6, e6) == 3);
}

TEST_CASE("expansion_round keeps labels connected, adds none, and moves only valid vertices", "[graph_cut]") {
  // a 12 x 6 grid, three vertical bands with ragged boundaries and random costs
  const Index W = 12, H = 6, n = W * H;
  std::vector<std::pair<Index, Index>> list;
  for (Index y = 0; y < H; ++y)
    for (Index x = 0; x < W; ++x) {
      if (x + 1 < W) list.emplace_back(y * W + x, y * W + x + 1);
      if (y + 1 < H) list.emplace_back(y * W + x, (y + 1) * W + x);
    }
  RowMatrixX2i edges(static_cast<Index>(list.size()), 2);
  for (size_t k = 0; k < list.size(); ++k) edges.row(static_cast<Index>(k)) << list[k].first, list[k].second;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  VectorXi lab(n);
  CostMatrix cost(n, 3);
  BoolVector valid(n);
  for (Index v = 0; v < n; ++v) {
    const Index x = v % W;
    lab[v] = std::min<Index>(2, (x + static_cast<Index>(rng() % 3)) / 4);
    const Index truth = x / 4;
    for (Index c = 0; c < 3; ++c) cost(v, c) = c == truth ? 0.1 * unit(rng) : 1.0 + unit(rng);
    valid[v] = v % 7 != 0;
  }
  const VectorXi out = expansion_round(lab, cost, edges, 0.05, 2, valid);
  CHECK(pieces_of(out, edges) == 3);
  std::set<Index> used(out.data(), out.data() + n);
  CHECK(used.size() <= 3);
  Index right = 0, before = 0;
  for (Index v = 0; v < n; ++v) {
    right += out[v] == (v % W) / 4;
    before += lab[v] == (v % W) / 4;
  }
  CHECK(right > before);  // the data costs pull the boundaries to the true columns
  CHECK_THROWS_AS(expansion_round(lab, cost, edges, 0.0, 2, valid), std::invalid_argument);
  CHECK_THROWS_AS(expansion_round(lab, cost, edges, 0.1, -1, valid), std::invalid_argument);
  CHECK_THROWS_AS(expansion_round(lab, cost.topRows(n - 1), edges, 0.1, 2, valid), std::invalid_argument);
  VectorXi bad = lab;
  bad[0] = 3;
  CHECK_THROWS_AS(enforce_connected(bad, edges, cost), std::invalid_argument);
}

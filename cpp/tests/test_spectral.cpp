#include <catch2/catch.hpp>

#include <random>

#include "rigidseg/spectral.hpp"

using namespace rigidseg;

namespace {
// A grid graph (w x h) whose columns < cut and >= cut are joined by weak edges.
struct Grid {
  RowMatrixX2i edges;
  Eigen::VectorXd weights, distances;
  Index n;
};
Grid make_grid(int w, int h, std::vector<int> cuts, double weak) {
  std::vector<std::array<Index, 2>> e;
  std::vector<double> wt;
  auto id = [h](int x, int y) { return static_cast<Index>(x * h + y); };
  auto is_cut = [&](int x) { return std::find(cuts.begin(), cuts.end(), x) != cuts.end(); };
  for (int x = 0; x < w; ++x)
    for (int y = 0; y < h; ++y) {
      if (x + 1 < w) {
        e.push_back({id(x, y), id(x + 1, y)});
        wt.push_back(is_cut(x + 1) ? weak : 1.0);
      }
      if (y + 1 < h) {
        e.push_back({id(x, y), id(x, y + 1)});
        wt.push_back(1.0);
      }
    }
  Grid g;
  g.n = static_cast<Index>(w) * h;
  g.edges.resize(static_cast<Index>(e.size()), 2);
  g.weights.resize(static_cast<Index>(e.size()));
  g.distances.resize(static_cast<Index>(e.size()));
  for (size_t i = 0; i < e.size(); ++i) {
    g.edges.row(static_cast<Index>(i)) << e[i][0], e[i][1];
    g.weights[static_cast<Index>(i)] = wt[i];
    g.distances[static_cast<Index>(i)] = 1.0 / wt[i];
  }
  return g;
}
}  // namespace

TEST_CASE("three weakly joined blocks give three clusters at the cuts", "[spectral]") {
  for (int width : {12, 60}) {
    for (bool dense : {true, false}) {  // the dense eigensolver and Spectra's Lanczos
      const Grid g = make_grid(width, 10, {width / 3, 2 * width / 3}, 1e-5);
      SpectralOptions opt;
      opt.min_cluster_size = 5;
      opt.dense_below = dense ? static_cast<int>(g.n) : 0;
      const SpectralResult r = spectral_split(g.edges, g.weights, g.distances, g.n, opt);
      REQUIRE(r.converged);
      CHECK(r.chosen_k == 3);
      CHECK(r.num_pieces == 3);
      // Every column lies in one cluster and clusters change only at the cuts.
      for (int x = 0; x < width; ++x) {
        const Index block = x < width / 3 ? 0 : (x < 2 * width / 3 ? 1 : 2);
        for (int y = 0; y < 10; ++y) {
          CHECK(r.labels[x * 10 + y] == r.labels[(block * (width / 3)) * 10]);
        }
      }
      // Residual check of the eigenvalues: they are ascending and start at 0.
      CHECK(r.eigenvalues[0] == Approx(0.0).margin(1e-8));
      for (Index i = 1; i < r.eigenvalues.size(); ++i) CHECK(r.eigenvalues[i] >= r.eigenvalues[i - 1] - 1e-12);
    }
  }
}

TEST_CASE("the dense and the Lanczos eigensolver agree", "[spectral]") {
  // weak but unequal joints: the eigengap decides k, so both solvers must agree on it
  const Grid g = make_grid(15, 10, {5, 10}, 0.02);
  SpectralOptions dense, lanczos;
  dense.min_cluster_size = lanczos.min_cluster_size = 5;
  dense.dense_below = static_cast<int>(g.n);
  lanczos.dense_below = 0;
  const SpectralResult a = spectral_split(g.edges, g.weights, g.distances, g.n, dense);
  const SpectralResult b = spectral_split(g.edges, g.weights, g.distances, g.n, lanczos);
  REQUIRE(a.eigenvalues.size() == b.eigenvalues.size());
  for (Index i = 0; i < a.eigenvalues.size(); ++i) CHECK(a.eigenvalues[i] == Approx(b.eigenvalues[i]).margin(1e-9));
  CHECK(a.chosen_k == b.chosen_k);
  CHECK(a.num_pieces == 3);
  CHECK(b.num_pieces == 3);
  CHECK(a.labels == b.labels);
}

TEST_CASE("a uniform grid is left whole", "[spectral]") {
  // a strip's own spectrum has lambda_2 / lambda_1 = 4: only a gap far above that splits
  const Grid g = make_grid(40, 10, {}, 1.0);
  SpectralOptions opt;
  opt.eigengap_threshold = 20.0;
  const SpectralResult r = spectral_split(g.edges, g.weights, g.distances, g.n, opt);
  CHECK(r.num_pieces == 1);
  CHECK(r.best_score < opt.eigengap_threshold);
}

TEST_CASE("small pieces are absorbed and forced K is honoured", "[spectral]") {
  // Blocks of 50, 250 and 300 vertices; the 50-vertex block is under the minimum size
  // and must join its only neighbour, the middle block.
  const Grid g = make_grid(60, 10, {5, 30}, 1e-5);
  SpectralOptions opt;
  opt.min_cluster_size = 100;
  const SpectralResult r = spectral_split(g.edges, g.weights, g.distances, g.n, opt);
  CHECK(r.pieces_before_absorption == 3);
  CHECK(r.num_pieces == 2);
  CHECK(r.labels[0] == r.labels[10 * 10]);   // column 0 joined column 10 (middle)
  CHECK(r.labels[0] != r.labels[50 * 10]);   // not the right block
  // sizes are masses: the same block weighing 3 per vertex (150) is a part of its own
  opt.vertex_mass = Eigen::VectorXd::Ones(g.n);
  opt.vertex_mass.head(50).setConstant(3.0);
  const SpectralResult heavy = spectral_split(g.edges, g.weights, g.distances, g.n, opt);
  CHECK(heavy.num_pieces == 3);
  opt.vertex_mass.resize(0);
  opt.min_cluster_size = 1;
  opt.num_clusters = 2;
  const SpectralResult forced = spectral_split(g.edges, g.weights, g.distances, g.n, opt);
  CHECK(forced.chosen_k == 2);
  CHECK(forced.num_pieces == 2);
}

TEST_CASE("k-means is deterministic for a seed and finds separated blobs", "[spectral]") {
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 0.05);
  Eigen::MatrixXd X(300, 2);
  for (int i = 0; i < 300; ++i) X.row(i) << (i % 3) * 1.0 + g(rng), g(rng);
  const VectorXi a = kmeans(X, 3, 7, 4, 100);
  const VectorXi b = kmeans(X, 3, 7, 4, 100);
  CHECK(a == b);
  for (int i = 3; i < 300; ++i) CHECK(a[i] == a[i % 3]);
}

#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <random>
#include <stdexcept>
#include <utility>

#include "rigidseg/blend_weights.hpp"

using namespace rigidseg;

namespace {
// Random rotations and translations of K bones in F frames, as blend_weights takes them.
void random_bones(Index F, Index K, unsigned seed, RowMatrixXd& rotations, RowMatrixX3d& translations) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  rotations.resize(F * K, 9);
  translations.resize(F * K, 3);
  for (Index r = 0; r < F * K; ++r) {
    const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> R =
        Eigen::AngleAxisd(0.5 * g(rng), Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized()).toRotationMatrix();
    rotations.row(r) = Eigen::Map<const Eigen::Matrix<double, 1, 9>>(R.data());
    translations.row(r) << g(rng), g(rng), g(rng);
  }
}
}  // namespace

TEST_CASE("nnls_normal satisfies the KKT conditions and recovers a non-negative solution", "[blend]") {
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  for (int trial = 0; trial < 20; ++trial) {
    Eigen::MatrixXd A(15, 5);
    for (Index i = 0; i < A.size(); ++i) A.data()[i] = g(rng);
    Eigen::VectorXd b(15);
    for (Index i = 0; i < b.size(); ++i) b(i) = g(rng);
    const Eigen::MatrixXd G = A.transpose() * A;
    const Eigen::VectorXd h = A.transpose() * b;
    const Eigen::VectorXd w = nnls_normal(G, h);
    const Eigen::VectorXd grad = h - G * w;  // minus half the gradient of the objective
    for (Index i = 0; i < w.size(); ++i) {
      CHECK(w(i) >= 0.0);
      if (w(i) > 0)
        CHECK(std::abs(grad(i)) < 1e-9);
      else
        CHECK(grad(i) < 1e-9);
    }
  }
  Eigen::MatrixXd A(12, 4);
  for (Index i = 0; i < A.size(); ++i) A.data()[i] = g(rng);
  const Eigen::Vector4d truth(0.2, 0.0, 0.5, 0.3);
  const Eigen::VectorXd w = nnls_normal(A.transpose() * A, A.transpose() * (A * truth));
  CHECK((w - truth).cwiseAbs().maxCoeff() < 1e-9);
}

TEST_CASE("blend_weights recovers the weights of a linear-blend-skinned vertex", "[blend]") {
  const Index F = 6, K = 3, n = 4;
  RowMatrixXd rotations;
  RowMatrixX3d translations;
  random_bones(F, K, 7, rotations, translations);
  std::mt19937 rng(11);
  std::normal_distribution<double> g;
  RowMatrixX3d rest(n, 3);
  for (Index v = 0; v < n; ++v) rest.row(v) << g(rng), g(rng), g(rng);
  // true weights: vertex 0 on bone 0; 1 blends 0 and 1; 2 blends all three; 3 on bone 2
  Eigen::Matrix<double, 4, 3, Eigen::RowMajor> truth;
  truth << 1, 0, 0, 0.6, 0.4, 0, 0.2, 0.3, 0.5, 0, 0, 1;
  RowMatrixX3d targets = RowMatrixX3d::Zero(F * n, 3);
  for (Index f = 0; f < F; ++f)
    for (Index v = 0; v < n; ++v)
      for (Index j = 0; j < K; ++j) {
        const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(rotations.row(f * K + j).data());
        targets.row(f * n + v) +=
            truth(v, j) * (R * rest.row(v).transpose() + translations.row(f * K + j).transpose()).transpose();
      }
  VectorXi indptr(n + 1), candidates(3 * n);
  for (Index v = 0; v <= n; ++v) indptr(v) = 3 * v;
  for (Index v = 0; v < n; ++v) candidates.segment(3 * v, 3) << 2, 0, 1;  // order must not matter
  const RowMatrixXd w = blend_weights(rest, targets, rotations, translations, indptr, candidates, 4);
  CHECK((w - RowMatrixXd(truth)).cwiseAbs().maxCoeff() < 1e-5);
  for (Index v = 0; v < n; ++v) CHECK(std::abs(w.row(v).sum() - 1.0) < 1e-12);

  // one influence: every vertex entirely on one bone, the one that explains it best
  const RowMatrixXd one = blend_weights(rest, targets, rotations, translations, indptr, candidates, 1);
  for (Index v = 0; v < n; ++v) CHECK((one.row(v).array() == 1.0).count() == 1);
  CHECK(one(0, 0) == 1.0);
  CHECK(one(3, 2) == 1.0);

  // a vertex whose only candidate is bone 1 gets weight 1 there
  VectorXi single_ptr(n + 1), single(n);
  for (Index v = 0; v <= n; ++v) single_ptr(v) = v;
  single.setConstant(1);
  const RowMatrixXd fixed = blend_weights(rest, targets, rotations, translations, single_ptr, single, 4);
  CHECK((fixed.col(1).array() == 1.0).all());
}

TEST_CASE("blend_weights finds a two-bone blend among few or many candidates alike", "[blend]") {
  // 24 bones: the same vertex with 3, 16 and 24 candidates (small and large solves)
  const Index F = 8, K = 24;
  RowMatrixXd rotations;
  RowMatrixX3d translations;
  random_bones(F, K, 3, rotations, translations);
  RowMatrixX3d rest(1, 3);
  rest << 0.3, -0.7, 1.1;
  RowMatrixX3d targets = RowMatrixX3d::Zero(F, 3);
  for (Index f = 0; f < F; ++f)
    for (const auto& [j, w] : {std::pair<Index, double>{5, 0.7}, {2, 0.3}}) {
      const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(rotations.row(f * K + j).data());
      targets.row(f) += w * (R * rest.row(0).transpose() + translations.row(f * K + j).transpose()).transpose();
    }
  RowMatrixXd previous;
  for (const Index c : {Index(3), Index(16), Index(24)}) {
    VectorXi indptr(2), candidates(c);
    indptr << 0, static_cast<int>(c);
    candidates(0) = 5;  // the blend's bones first, then the others
    candidates(1) = 2;
    for (Index i = 2, j = 0; i < c; ++j)
      if (j != 2 && j != 5) candidates(i++) = static_cast<int>(j);
    const RowMatrixXd w = blend_weights(rest, targets, rotations, translations, indptr, candidates, 4);
    CHECK(std::abs(w(0, 5) - 0.7) < 1e-5);
    CHECK(std::abs(w(0, 2) - 0.3) < 1e-5);
    CHECK(std::abs(w.sum() - 1.0) < 1e-12);
    if (previous.size()) CHECK((w - previous).cwiseAbs().maxCoeff() < 1e-5);
    previous = w;
  }
}

TEST_CASE("blend_weights rejects inconsistent input", "[blend]") {
  RowMatrixXd rotations;
  RowMatrixX3d translations;
  random_bones(2, 2, 1, rotations, translations);
  const RowMatrixX3d rest = RowMatrixX3d::Zero(3, 3), targets = RowMatrixX3d::Zero(6, 3);
  VectorXi indptr(4), cand(3);
  indptr << 0, 1, 2, 3;
  cand << 0, 1, 0;
  CHECK_NOTHROW(blend_weights(rest, targets, rotations, translations, indptr, cand, 2));
  VectorXi bad = cand;
  bad(2) = 2;  // bone out of range
  CHECK_THROWS_AS(blend_weights(rest, targets, rotations, translations, indptr, bad, 2), std::invalid_argument);
  VectorXi empty_ptr(4);
  empty_ptr << 0, 1, 1, 3;  // vertex 1 has no candidate
  CHECK_THROWS_AS(blend_weights(rest, targets, rotations, translations, empty_ptr, cand, 2), std::invalid_argument);
  CHECK_THROWS_AS(blend_weights(rest, RowMatrixX3d::Zero(5, 3), rotations, translations, indptr, cand, 2),
                  std::invalid_argument);
  CHECK_THROWS_AS(blend_weights(rest, targets, rotations, translations, indptr, cand, 0), std::invalid_argument);
}

TEST_CASE("blend_bone_moments of one-bone vertices are the bones' Kabsch moments", "[blend]") {
  const Index F = 4, K = 3, n = 30;
  RowMatrixXd rotations;
  RowMatrixX3d translations;
  random_bones(F, K, 5, rotations, translations);
  std::mt19937 rng(2);
  std::normal_distribution<double> g;
  RowMatrixX3d rest(n, 3), targets(F * n, 3);
  for (Index i = 0; i < rest.size(); ++i) rest.data()[i] = g(rng);
  for (Index i = 0; i < targets.size(); ++i) targets.data()[i] = g(rng);
  VectorXi labels(n);
  RowMatrixXd weights = RowMatrixXd::Zero(n, K);
  for (Index v = 0; v < n; ++v) {
    labels(v) = v % K;
    weights(v, v % K) = 1.0;
  }
  const KabschMoments a = blend_bone_moments(rest, targets, rotations, translations, weights);
  const KabschMoments b = kabsch_moments(rest, targets, labels, K, Eigen::VectorXd());
  CHECK((a.mass - b.mass).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((a.source_sum - b.source_sum).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((a.target_sum - b.target_sum).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((a.cross - b.cross).cwiseAbs().maxCoeff() < 1e-12);
  CHECK_THROWS_AS(blend_bone_moments(rest, targets, rotations, translations, RowMatrixXd::Zero(n, K + 1)),
                  std::invalid_argument);
}

#include <catch2/catch.hpp>

#include <Eigen/Geometry>
#include <random>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "rigidseg/motion_costs.hpp"

using namespace rigidseg;

namespace {
// F frames of n random points and C random rigid motions per frame.
struct CostInput {
  RowMatrixX3d frames;
  RowMatrixXd rotations;
  RowMatrixX3d translations;
};
CostInput random_cost_input(Index n, Index F, Index C, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  CostInput in{RowMatrixX3d(F * n, 3), RowMatrixXd(F * C, 9), RowMatrixX3d(F * C, 3)};
  for (Index r = 0; r < F * n; ++r) in.frames.row(r) << N(rng), N(rng), N(rng);
  for (Index r = 0; r < F * C; ++r) {
    const Eigen::Matrix3d R = Eigen::AngleAxisd(N(rng), Eigen::Vector3d(N(rng), N(rng), N(rng)).normalized())
                                  .toRotationMatrix();
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) in.rotations(r, 3 * a + b) = R(a, b);
    in.translations.row(r) << N(rng), N(rng), N(rng);
  }
  return in;
}
}  // namespace

TEST_CASE("motion_costs is the summed squared residual of every vertex under every motion", "[motion_costs]") {
  const Index n = 37, F = 5, C = 4, reference = 2;
  const CostInput in = random_cost_input(n, F, C, 1);
  const RowMatrixXd D = motion_costs(in.frames, n, reference, in.rotations, in.translations);
  REQUIRE(D.rows() == n);
  REQUIRE(D.cols() == C);
  for (Index v = 0; v < n; ++v)
    for (Index c = 0; c < C; ++c) {
      double expected = 0.0;
      for (Index f = 0; f < F; ++f) {
        const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> R =
            Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(in.rotations.row(f * C + c).data());
        const Eigen::Vector3d p = in.frames.row(reference * n + v).transpose();
        expected += (R * p + in.translations.row(f * C + c).transpose() - in.frames.row(f * n + v).transpose())
                        .squaredNorm();
      }
      CHECK(D(v, c) == Approx(expected).epsilon(1e-12));
    }
}

TEST_CASE("motion_costs: a vertex moved exactly by a motion costs nothing under it", "[motion_costs]") {
  const Index n = 50, F = 4, C = 2;
  CostInput in = random_cost_input(n, F, C, 2);
  // every frame's vertices follow motion 1 of that frame from frame 0 (motion 1 of frame 0 is the identity)
  in.rotations.row(1) << 1, 0, 0, 0, 1, 0, 0, 0, 1;
  in.translations.row(1).setZero();
  for (Index f = 0; f < F; ++f) {
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> R(in.rotations.row(f * C + 1).data());
    for (Index v = 0; v < n; ++v)
      in.frames.row(f * n + v) = (R * in.frames.row(v).transpose()).transpose() + in.translations.row(f * C + 1);
  }
  const RowMatrixXd D = motion_costs(in.frames, n, 0, in.rotations, in.translations);
  CHECK(D.col(1).maxCoeff() < 1e-24);
  CHECK(D.col(0).minCoeff() > 1e-3);
}

TEST_CASE("motion_costs: an entry has the same bits whatever else is evaluated and on any number of threads",
          "[motion_costs]") {
  // 3000 x 40 x 3 is over the size at which vertex blocks run in parallel
  const Index n = 3000, F = 40, C = 3;
  const CostInput in = random_cost_input(n, F, C, 3);
  const RowMatrixXd all = motion_costs(in.frames, n, 0, in.rotations, in.translations);
  for (Index c = 0; c < C; ++c) {
    RowMatrixXd R(F, 9);
    RowMatrixX3d T(F, 3);
    for (Index f = 0; f < F; ++f) R.row(f) = in.rotations.row(f * C + c), T.row(f) = in.translations.row(f * C + c);
    const RowMatrixXd one = motion_costs(in.frames, n, 0, R, T);
    CHECK((one.col(0).array() == all.col(c).array()).all());
  }
  // the vertices 1000 .. 1999 alone: blocks start elsewhere, entries do not change
  const Index m = 1000;
  RowMatrixX3d sub(F * m, 3);
  for (Index f = 0; f < F; ++f) sub.middleRows(f * m, m) = in.frames.middleRows(f * n + 1000, m);
  const RowMatrixXd part = motion_costs(sub, m, 0, in.rotations, in.translations);
  CHECK((part.array() == all.middleRows(1000, m).array()).all());
#ifdef _OPENMP
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const RowMatrixXd serial = motion_costs(in.frames, n, 0, in.rotations, in.translations);
  omp_set_num_threads(threads);
  CHECK((serial.array() == all.array()).all());
#endif
}

TEST_CASE("own_motion_costs equals each vertex's entry under its own label, to the bit", "[motion_costs]") {
  const Index n = 3000, F = 40, C = 5;
  const CostInput in = random_cost_input(n, F, C, 4);
  VectorXi labels(n);
  for (Index v = 0; v < n; ++v) labels[v] = (v * 7) % C;
  const RowMatrixXd all = motion_costs(in.frames, n, 3, in.rotations, in.translations);
  const Eigen::VectorXd own = own_motion_costs(in.frames, n, 3, in.rotations, in.translations, labels);
  for (Index v = 0; v < n; ++v) CHECK(own[v] == all(v, labels[v]));
}

TEST_CASE("motion_costs rejects inconsistent sizes", "[motion_costs]") {
  const CostInput in = random_cost_input(10, 3, 2, 5);
  CHECK_THROWS_AS(motion_costs(in.frames, 7, 0, in.rotations, in.translations), std::invalid_argument);
  CHECK_THROWS_AS(motion_costs(in.frames, 10, 3, in.rotations, in.translations), std::invalid_argument);
  CHECK_THROWS_AS(motion_costs(in.frames, 10, 0, in.rotations.topRows(5), in.translations.topRows(5)),
                  std::invalid_argument);
  VectorXi bad = VectorXi::Zero(10);
  bad[4] = 2;
  CHECK_THROWS_AS(own_motion_costs(in.frames, 10, 0, in.rotations, in.translations, bad), std::invalid_argument);
  CHECK_THROWS_AS(own_motion_costs(in.frames, 10, 0, in.rotations, in.translations, bad.head(9)),
                  std::invalid_argument);
}

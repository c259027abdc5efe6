#pragma once
/// Points the C++ tests share.
#include <random>

#include "rigidseg/types.hpp"

namespace rigidseg::test {

/// @p n points uniform in the cube [-half_width, half_width]^3, the same for a seed.
inline RowMatrixX3d random_points(Index n, unsigned seed, double half_width = 1.0) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-half_width, half_width);
  RowMatrixX3d p(n, 3);
  for (Index i = 0; i < n; ++i) p.row(i) << u(rng), u(rng), u(rng);
  return p;
}

}  // namespace rigidseg::test

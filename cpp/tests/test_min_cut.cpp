// Tests of min_cut.hpp: a hand-made graph and brute force over every cut of small random graphs.
#include <catch2/catch.hpp>

#include <random>

#include "rigidseg/min_cut.hpp"

using namespace rigidseg;

TEST_CASE("min_cut_source_side cuts a hand-made graph where expected", "[min_cut]") {
  // s=0 -> 1 (3), s -> 2 (2), 1 -> 2 (1), 1 -> t=3 (2), 2 -> t (3): max flow 5, and the
  // residual graph of any maximum flow leaves only s reachable
  VectorXi tails(5), heads(5), caps(5);
  tails << 0, 0, 1, 1, 2;
  heads << 1, 2, 2, 3, 3;
  caps << 3, 2, 1, 2, 3;
  Index flow = 0;
  const auto side = min_cut_source_side(4, 0, 3, tails, heads, caps, &flow);
  CHECK(flow == 5);
  CHECK(side[0]);
  CHECK(!side[1]);
  CHECK(!side[2]);
  CHECK(!side[3]);
  // a bottleneck behind node 1: 0 -> 1 (10), 1 -> 3 (1): node 1 stays on the source side
  VectorXi t2(2), h2(2), c2(2);
  t2 << 0, 1;
  h2 << 1, 3;
  c2 << 10, 1;
  const auto side2 = min_cut_source_side(4, 0, 3, t2, h2, c2, &flow);
  CHECK(flow == 1);
  CHECK(side2[1]);
  CHECK(!side2[2]);  // unreachable node: sink side
  CHECK_THROWS_AS(min_cut_source_side(4, 0, 0, t2, h2, c2), std::invalid_argument);
  c2[0] = -1;
  CHECK_THROWS_AS(min_cut_source_side(4, 0, 3, t2, h2, c2), std::invalid_argument);
}

TEST_CASE("min_cut_source_side: flow equals the brute-force minimum cut", "[min_cut]") {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 100; ++trial) {
    const int n = 3 + static_cast<int>(rng() % 8), m = 1 + static_cast<int>(rng() % 30);
    VectorXi tails(m), heads(m), caps(m);
    for (int e = 0; e < m; ++e) {
      tails[e] = rng() % n;
      heads[e] = rng() % n;
      caps[e] = rng() % 10;
    }
    Index flow = 0;
    const auto side = min_cut_source_side(n, 0, n - 1, tails, heads, caps, &flow);
    Index best = -1;
    for (unsigned mask = 0; mask < (1u << n); ++mask) {
      if (!(mask & 1u) || (mask & (1u << (n - 1)))) continue;  // s inside, t outside
      Index cut = 0;
      for (int e = 0; e < m; ++e)
        if ((mask >> tails[e] & 1u) && !(mask >> heads[e] & 1u)) cut += caps[e];
      if (best < 0 || cut < best) best = cut;
    }
    REQUIRE(flow == best);
    // the returned side is a minimum cut too
    Index cut = 0;
    for (int e = 0; e < m; ++e)
      if (side[tails[e]] && !side[heads[e]]) cut += caps[e];
    CHECK(cut == best);
    CHECK(side[0]);
    CHECK(!side[n - 1]);
  }
}

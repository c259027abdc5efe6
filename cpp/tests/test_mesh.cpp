#include <catch2/catch.hpp>

#include "rigidseg/mesh.hpp"

using namespace rigidseg;

TEST_CASE("edges of two triangles sharing an edge", "[mesh]") {
  RowMatrixX3i f(2, 3);
  f << 0, 1, 2, 2, 1, 3;
  const RowMatrixX2i e = mesh_edges(f, 4);
  REQUIRE(e.rows() == 5);
  for (Index i = 0; i < e.rows(); ++i) CHECK(e(i, 0) < e(i, 1));
  const Adjacency adj = vertex_adjacency(e, 4);
  CHECK(adj.offsets[2] - adj.offsets[1] == 3);  // vertex 1 sees 0, 2, 3
  CHECK_THROWS_AS(mesh_edges(f, 3), std::invalid_argument);
}

TEST_CASE("connected pieces split a label that is not connected", "[mesh]") {
  // Path 0-1-2-3-4 with labels a a b a a: label a has two pieces.
  RowMatrixX2i e(4, 2);
  e << 0, 1, 1, 2, 2, 3, 3, 4;
  VectorXi labels(5);
  labels << 0, 0, 1, 0, 0;
  const VectorXi p = connected_pieces(labels, e);
  CHECK(p[0] == p[1]);
  CHECK(p[3] == p[4]);
  CHECK(p[0] != p[3]);
  CHECK(p.maxCoeff() == 2);
}

TEST_CASE("stray pieces join the label they share most edges with, smallest first", "[mesh]") {
  // Path 0-1-...-9 labelled 0 0 0 0 1 0 1 1 1 1: label 1's piece {4} is the smallest
  // stray (pieces of one vertex: the lowest first) and shares two edges with label 0,
  // which then holds {0..5} in one piece. Label 2: {10} (no edge) and {11, 12}; the
  // larger keeps it, and {10}, with no neighbour, takes the new label 7.
  RowMatrixX2i e(10, 2);
  e << 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 11, 12;
  VectorXi labels(13);
  labels << 0, 0, 0, 0, 1, 0, 1, 1, 1, 1, 2, 2, 2;
  const Index next = join_stray_pieces(labels, e, 7);
  VectorXi expected(13);
  expected << 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 7, 2, 2;
  CHECK(labels == expected);
  CHECK(next == 8);
  // now every label is one piece: nothing changes
  const VectorXi before = labels;
  CHECK(join_stray_pieces(labels, e, next) == next);
  CHECK(labels == before);
  // negative labels are left alone and never joined
  VectorXi with_gap(5);
  with_gap << 0, -1, 0, 1, 1;
  RowMatrixX2i path(4, 2);
  path << 0, 1, 1, 2, 2, 3, 3, 4;
  join_stray_pieces(with_gap, path, 5);
  // label 0's pieces {0} and {2} are equal: the lower keeps it, {2} joins its labelled neighbour
  VectorXi gap_expected(5);
  gap_expected << 0, -1, 1, 1, 1;
  CHECK(with_gap == gap_expected);
  RowMatrixX2i bad(1, 2);
  bad << 0, 40;
  CHECK_THROWS_AS(join_stray_pieces(labels, bad, 0), std::invalid_argument);
}

TEST_CASE("ring neighbourhoods of a path reach k edges away", "[mesh]") {
  // path 0-1-2-3-4-5
  RowMatrixX2i e(5, 2);
  e << 0, 1, 1, 2, 2, 3, 3, 4, 4, 5;
  const Adjacency one = vertex_adjacency(e, 6);
  const Adjacency two = ring_neighbourhoods(one, 2);
  REQUIRE(two.num_vertices() == 6);
  const std::vector<Index> of2(two.neighbors.begin() + two.offsets[2], two.neighbors.begin() + two.offsets[3]);
  CHECK(of2 == std::vector<Index>{0, 1, 3, 4});  // sorted, itself excluded
  const std::vector<Index> of0(two.neighbors.begin() + two.offsets[0], two.neighbors.begin() + two.offsets[1]);
  CHECK(of0 == std::vector<Index>{1, 2});
  const Adjacency all = ring_neighbourhoods(one, 10);
  for (Index v = 0; v < 6; ++v) CHECK(all.offsets[v + 1] - all.offsets[v] == 5);
  CHECK(ring_neighbourhoods(one, 1).neighbors == one.neighbors);
  CHECK_THROWS_AS(ring_neighbourhoods(one, 0), std::invalid_argument);
}

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "rigidseg/mesh_io.hpp"

using namespace rigidseg;
using Catch::Matchers::Contains;

namespace {
MeshArrays obj(const std::string& text) { return parse_mesh(text, MeshFormat::obj, "t.obj"); }
MeshArrays off(const std::string& text) { return parse_mesh(text, MeshFormat::off, "t.off"); }
MeshArrays ply(const std::string& bytes) { return parse_mesh(bytes, MeshFormat::ply, "t.ply"); }

// The message of the MeshReadError that parsing throws ("" if none is thrown).
template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const MeshReadError& e) {
    return e.what();
  }
  return "";
}

const char* kTet =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
    "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

template <typename T>
void put(std::string& s, T v, bool big) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big) std::reverse(b, b + sizeof(T));
  s.append(reinterpret_cast<const char*>(b), sizeof(T));
}

// A binary PLY of the unit tetrahedron: x, y, z of type `coord` ("float" or "double"),
// an extra uchar property, an extra element after the faces.
std::string binary_tet(const std::string& coord, bool big, int faces_declared = 4, int faces_written = 4) {
  std::string s = std::string("ply\nformat ") + (big ? "binary_big_endian" : "binary_little_endian") +
                  " 1.0\ncomment written by hand\nelement vertex 4\nproperty " + coord + " x\nproperty " + coord +
                  " y\nproperty uchar flag\nproperty " + coord + " z\nelement face " + std::to_string(faces_declared) +
                  "\nproperty list uchar int vertex_indices\nproperty short tag\nelement edge 1\n"
                  "property int a\nproperty int b\nend_header\n";
  const double V[4][3] = {{0, 0, 0}, {1000000.123456789, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (const auto& v : V) {
    for (int c = 0; c < 3; ++c) {
      if (coord == "double") put<double>(s, v[c], big); else put<float>(s, static_cast<float>(v[c]), big);
      if (c == 1) put<std::uint8_t>(s, 7, big);
    }
  }
  const int F[4][3] = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  for (int f = 0; f < faces_written; ++f) {
    put<std::uint8_t>(s, 3, big);
    for (int c = 0; c < 3; ++c) put<std::int32_t>(s, F[f % 4][c], big);
    put<std::int16_t>(s, -1, big);
  }
  put<std::int32_t>(s, 0, big);
  put<std::int32_t>(s, 1, big);
  return s;
}
}  // namespace

TEST_CASE("OBJ: coordinates are float64, vertices in the file's order and number", "[mesh_io]") {
  const MeshArrays m = obj("v 1000000.123456789 -2.5e-3 +7\nv 0.1 0.2 0.3\nv 1 1 1\nv 1e-320 0 0\nf 1 2 3\n");
  REQUIRE(m.vertices.rows() == 4);
  CHECK(m.vertices(0, 0) == std::strtod("1000000.123456789", nullptr));
  CHECK(m.vertices(0, 0) != static_cast<double>(static_cast<float>(1000000.123456789)));
  CHECK(m.vertices(0, 1) == -2.5e-3);
  CHECK(m.vertices(0, 2) == 7.0);
  CHECK(m.vertices(1, 0) == 0.1);
  CHECK(m.vertices(3, 0) > 0);  // a subnormal is a number, not an overflow
  const MeshArrays tiny = obj("v 1e-400 -2.5e-9999 0.0000\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  CHECK(tiny.vertices(0, 0) == 0.0);  // below the smallest subnormal: rounds to zero
  CHECK(std::signbit(tiny.vertices(0, 1)));
  REQUIRE(m.faces.rows() == 1);
  CHECK(m.faces(0, 0) == 0);
  CHECK(m.faces(0, 2) == 2);
}

TEST_CASE("OBJ: non-manifold and duplicate faces keep one vertex per v line", "[mesh_io]") {
  // two triangles touching at one vertex (a bow tie), a duplicated face, an unused vertex
  const MeshArrays m = obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nv -1 0 0\nv 0 -1 0\nv 5 5 5\n"
                           "f 1 2 3\nf 1 4 5\nf 1 2 3\n");
  CHECK(m.vertices.rows() == 6);
  CHECK(m.faces.rows() == 3);
}

TEST_CASE("OBJ: polygons are fans; texture/normal forms, relative indices, comments, CRLF", "[mesh_io]") {
  const MeshArrays m = obj("# a quad and a pentagon\r\nv 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nvt 0 0\r\n"
                           "vn 0 0 1\r\ng quad\r\nf 1/1/1 2/1/1 3//1 4/1\r\nv 2 0 0\r\n"
                           "f -1 -4 -3 -2 # the last vertex and three before it\r\n");
  REQUIRE(m.vertices.rows() == 5);
  REQUIRE(m.faces.rows() == 4);
  CHECK((m.faces.row(1).array() == Eigen::Array<Index, 1, 3>(0, 2, 3)).all());
  CHECK((m.faces.row(2).array() == Eigen::Array<Index, 1, 3>(4, 1, 2)).all());
}

TEST_CASE("OBJ: bad faces are errors naming the line", "[mesh_io]") {
  const std::string v = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  CHECK_THAT(error_of([&] { obj(v + "f 1 2 99999\n"); }),
             Contains("t.obj: line 4: face index 99999 is out of range: the file has 3 vertices"));
  CHECK_THAT(error_of([&] { obj(v + "f 0 1 2\n"); }), Contains("line 4: face index 0"));
  CHECK_THAT(error_of([&] { obj(v + "f -1 -2 -4\n"); }), Contains("line 4: relative face index -4"));
  CHECK_THAT(error_of([&] { obj(v + "f 1 2\n"); }), Contains("line 4: a face needs at least 3 vertices, this one has 2"));
  CHECK_THAT(error_of([&] { obj(v + "f 1 2 2\n"); }), Contains("line 4: the face repeats vertex index 1"));
  CHECK_THAT(error_of([&] { obj(v + "f 1 2 x\n"); }), Contains("line 4: face vertex 'x' is not a vertex index"));
  CHECK_THAT(error_of([&] { obj("v 0 0 0\nw 1 0 0\nv 0 1 0\nf 1 2 3\n"); }),
             Contains("line 2: unknown OBJ statement 'w'"));
}

TEST_CASE("OBJ: coordinates that are not finite numbers are errors", "[mesh_io]") {
  CHECK_THAT(error_of([] { obj("v 0 0 0\nv 1e309 0 0\n"); }), Contains("line 2: coordinate '1e309' is not a finite"));
  CHECK_THAT(error_of([] { obj("v nan 0 0\n"); }), Contains("line 1: coordinate 'nan' is not a finite"));
  CHECK_THAT(error_of([] { obj("v 1,5 0 0\n"); }), Contains("coordinate '1,5' is not a number"));
  CHECK_THAT(error_of([] { obj("v 1 2\n"); }), Contains("line 1: a vertex needs 3 coordinates, this one has 2"));
  CHECK(obj("v 1e308 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n").vertices(0, 0) == 1e308);
  CHECK_THAT(error_of([] { obj("# nothing\n"); }), Contains("holds no vertices"));
}

TEST_CASE("OBJ: bytes that are not UTF-8 are quoted as escapes", "[mesh_io]") {
  const std::string message = error_of([] { obj("v 0 0 0\nv 1 \xff\xfe 0\n"); });
  CHECK_THAT(message, Contains("line 2: coordinate '\\xff\\xfe' is not a number"));
  for (unsigned char c : message) CHECK((c >= 0x20 && c < 0x7f));
}

TEST_CASE("OFF: headers are checked against the data", "[mesh_io]") {
  const std::string body = "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
  const MeshArrays m = off("OFF\n# comment\n4 4 6\n" + body);
  CHECK(m.vertices.rows() == 4);
  CHECK(m.faces.rows() == 4);
  CHECK(off("OFF 4 4 0\n" + body).faces.rows() == 4);
  CHECK(off("COFF\n4 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n0 0 1 9 9 9 9\n3 0 1 2 1 0 0\n")
            .vertices.rows() == 4);
  // counts that lie: too few vertices, too many of either, too few faces
  CHECK_THAT(error_of([&] { off("OFF\n3 4 6\n" + body); }),
             Contains("line 6: a face needs at least 3 vertices, this one has 0: '0 0 1'"));
  const std::string wide = "0.00 0.00 0.00\n1.00 0.00 0.00\n0.00 1.00 0.00\n0.00 0.00 1.00\n"
                           "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
  CHECK_THAT(error_of([&] { off("OFF\n5 4 6\n" + wide); }), Contains("the header declares 4 faces, the file holds 3"));
  CHECK_THAT(error_of([&] { off("OFF\n4 5 6\n" + wide); }), Contains("the header declares 5 faces, the file holds 4"));
  CHECK_THAT(error_of([&] { off("OFF\n4 3 6\n" + body); }), Contains("line 10: data after the 3 faces"));
  CHECK_THAT(error_of([&] { off("OFF\n5 4 6\n" + body); }), Contains("more than the 56 bytes after it can hold"));
  CHECK_THAT(error_of([&] { off("OFF\n4 1 0\n" + wide.substr(0, 60) + "2 0 1\n"); }),
             Contains("line 7: a face needs at least 3 vertices, this one has 2"));
  CHECK_THAT(error_of([&] { off("OFF\n4 1 0\n" + wide.substr(0, 60) + "3 0 1 4\n"); }),
             Contains("line 7: face index 4 is out of range"));
  CHECK_THAT(error_of([] { off("OFF BINARY\n"); }), Contains("binary OFF is not supported"));
}

TEST_CASE("OFF and PLY: huge declared counts are refused before allocating", "[mesh_io]") {
  CHECK_THAT(error_of([] { off("OFF\n4000000000000 1 0\n0 0 0\n"); }), Contains("more than the 6 bytes after it"));
  CHECK_THAT(error_of([] { off("OFF\n3 999999999999999 0\n0 0 0\n1 0 0\n0 1 0\n"); }), Contains("bytes after it"));
  CHECK_THAT(error_of([] {
               ply("ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\n"
                   "property float x\nproperty float y\nproperty float z\nend_header\n");
             }),
             Contains("more than the 0 bytes after the header"));
  CHECK_THAT(error_of([] {
               ply("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "element face 100000000\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n");
             }),
             Contains("100000000 face records, more than"));
  CHECK_THAT(error_of([] { ply("ply\nformat ascii 1.0\nelement vertex 99999999999999999999\nend_header\n"); }),
             Contains("is not a non-negative integer"));
}

TEST_CASE("PLY binary: float32 widened, float64 exact, both byte orders, other properties skipped", "[mesh_io]") {
  for (bool big : {false, true}) {
    const MeshArrays d = ply(binary_tet("double", big));
    REQUIRE(d.vertices.rows() == 4);
    REQUIRE(d.faces.rows() == 4);
    CHECK(d.vertices(1, 0) == 1000000.123456789);
    CHECK(d.vertices(3, 2) == 1.0);
    CHECK((d.faces.row(3).array() == Eigen::Array<Index, 1, 3>(1, 2, 3)).all());
    const MeshArrays f = ply(binary_tet("float", big));
    CHECK(f.vertices(1, 0) == static_cast<double>(1000000.125f));
  }
}

TEST_CASE("PLY binary: truncated files and undeclared trailing records are errors", "[mesh_io]") {
  const std::string good = binary_tet("float", false);
  CHECK_THAT(error_of([&] { ply(good.substr(0, good.size() - 20)); }), Contains("past the end of the file"));
  // the header declares 3 faces, the file holds 4
  CHECK_THAT(error_of([] { ply(binary_tet("float", false, 3, 4)); }), Contains("bytes after the last record"));
  std::string bad_index = binary_tet("float", false);
  const size_t first_face = bad_index.find("end_header\n") + 11 + 4 * 13;
  const std::int32_t big = 99999;
  std::memcpy(&bad_index[first_face + 1], &big, 4);
  CHECK_THAT(error_of([&] { ply(bad_index); }), Contains("face 0: face index 99999 is out of range: the file has 4 vertices"));
}

TEST_CASE("PLY ascii: records are checked against the header", "[mesh_io]") {
  const std::string head = "ply\r\nformat ascii 1.0\r\nelement vertex 4\r\nproperty double x\r\nproperty double y\r\n"
                           "property double z\r\nelement face 2\r\nproperty list uchar int vertex_indices\r\nend_header\r\n";
  const std::string verts = "0 0 0\n1000000.123456789 0 0\n0 1 0\n0 0 1\n";
  const MeshArrays m = ply(head + verts + "3 0 1 2\n4 0 1 2 3\n");
  CHECK(m.vertices(1, 0) == 1000000.123456789);
  CHECK(m.faces.rows() == 3);
  CHECK_THAT(error_of([&] { ply(head + verts + "3 0 1 2\n3 0 1 2\n3 1 2 3\n"); }), Contains("line 16: data after the last record"));
  CHECK_THAT(error_of([&] { ply(head + verts + "3 0 1 2 9\n3 0 1 2\n"); }), Contains("line 14: the face record has more values"));
  CHECK_THAT(error_of([&] { ply(head + verts + "3 0 1 -1\n3 0 1 2\n"); }), Contains("line 14: negative face index -1"));
  CHECK_THAT(error_of([&] { ply(head + verts + "2 0 1\n3 0 1 2\n"); }), Contains("line 14: a face needs at least 3 vertices"));
  CHECK_THAT(error_of([&] { ply(head + verts + "3 0 1 1\n3 0 1 2\n"); }), Contains("line 14: the face repeats vertex index 1"));
  CHECK_THAT(error_of([&] { ply(head + verts + "3 0 1 7\n3 0 1 2\n"); }), Contains("line 14: face index 7 is out of range"));
  CHECK_THAT(error_of([&] { ply(head + "0 0 0\n1 0 0\n0 1 nan\n0 0 1\n3 0 1 2\n3 0 1 2\n"); }), Contains("line 12: value 'nan' is not a finite"));
  CHECK_THAT(error_of([] { ply("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n"); }),
             Contains("no scalar property y"));
  CHECK_THAT(error_of([] { ply("ply\nformat ascii 1.0\nelement vertex 1\n"); }), Contains("no end_header"));
  CHECK_THAT(error_of([] { ply("plyx\n"); }), Contains("line 1: not a PLY file"));
  CHECK(ply("ply \nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
            .faces.rows() == 1);
}

TEST_CASE("read_mesh reads files by extension and agrees with OpenMesh on manifold input", "[mesh_io]") {
  // a closed, manifold, randomly perturbed octahedron written with float32-exact values
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> jitter(-0.1f, 0.1f);
  const float base[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const int tri[8][3] = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4}, {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
  const std::string path = "rigidseg_test_mesh_io.obj";
  {
    std::ofstream out(path);
    out.precision(9);
    for (const auto& v : base) out << "v " << v[0] + jitter(rng) << " " << v[1] + jitter(rng) << " " << v[2] + jitter(rng) << "\n";
    for (const auto& t : tri) out << "f " << t[0] + 1 << " " << t[1] + 1 << " " << t[2] + 1 << "\n";
  }
  const MeshArrays native = read_mesh(path);
  const MeshArrays om = read_mesh_openmesh(path);
  REQUIRE(native.vertices.rows() == 6);
  REQUIRE(om.vertices.rows() == 6);
  for (Index i = 0; i < 6; ++i)
    for (int c = 0; c < 3; ++c) CHECK(static_cast<float>(native.vertices(i, c)) == static_cast<float>(om.vertices(i, c)));
  CHECK(native.faces == om.faces);
  std::remove(path.c_str());
  CHECK_THAT(error_of([] { read_mesh("does-not-exist.ply"); }), Contains("does-not-exist.ply: cannot open the file"));
}

#include "rigidseg/mesh_io.hpp"

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>

#include <mutex>
#include <stdexcept>

namespace rigidseg {

namespace {
struct Traits : OpenMesh::DefaultTraits {
  typedef OpenMesh::Vec3d Point;
};
// A polygon mesh keeps every face of the file (a TriMesh would drop the polygons it
// cannot add); we triangulate the arrays ourselves.
using PolyMesh = OpenMesh::PolyMesh_ArrayKernelT<Traits>;

void silence_openmesh_once() {
  static std::once_flag flag;
  // OpenMesh prints warnings (e.g. complex edges) to its own stream; rigidseg reports
  // problems through exceptions instead.
  std::call_once(flag, [] { omerr().disable(); omlog().disable(); });
}
}  // namespace

MeshArrays read_mesh(const std::string& path) {
  silence_openmesh_once();
  PolyMesh mesh;
  OpenMesh::IO::Options options;
  if (!OpenMesh::IO::read_mesh(mesh, path, options)) {
    throw std::runtime_error(path + ": OpenMesh could not read this file (missing, unreadable, "
                             "unsupported extension or malformed content)");
  }
  if (mesh.n_vertices() == 0) {
    throw std::runtime_error(path + ": the file holds no vertices");
  }
  MeshArrays out;
  out.vertices.resize(static_cast<Index>(mesh.n_vertices()), 3);
  for (auto vh : mesh.vertices()) {
    const auto& p = mesh.point(vh);
    out.vertices.row(vh.idx()) << p[0], p[1], p[2];
  }
  Index num_triangles = 0;
  for (auto fh : mesh.faces()) num_triangles += static_cast<Index>(mesh.valence(fh)) - 2;
  out.faces.resize(num_triangles, 3);
  Index t = 0;
  for (auto fh : mesh.faces()) {
    std::vector<int> ids;
    for (auto vh : mesh.fv_range(fh)) ids.push_back(vh.idx());
    for (size_t i = 1; i + 1 < ids.size(); ++i) {
      out.faces.row(t++) << ids[0], ids[i], ids[i + 1];
    }
  }
  return out;
}

}  // namespace rigidseg

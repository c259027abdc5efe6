#include "rigidseg/mesh_io.hpp"

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/PolyMesh_ArrayKernelT.hh>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>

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
bool ends_with_obj(const std::string& path) {
  if (path.size() < 4) return false;
  std::string ext = path.substr(path.size() - 4);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".obj";
}

// OpenMesh's OBJ reader silently skips vertex lines it cannot parse (e.g. "nan" or a
// truncated line), which would shift every later vertex index. Find the first vertex
// line that is not three finite numbers, so the error can name it.
size_t count_obj_vertex_lines(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream buffer;
  buffer << in.rdbuf();
  const std::string text = buffer.str();
  size_t count = 0;
  bool line_start = true;
  for (size_t i = 0; i + 1 < text.size(); ++i) {
    if (line_start && text[i] == 'v' && (text[i + 1] == ' ' || text[i + 1] == '\t')) ++count;
    line_start = text[i] == '\n';
  }
  return count;
}

void check_obj_vertices(const std::string& path, size_t read_count) {
  // More vertices than lines is OpenMesh duplicating non-manifold vertices (appended
  // after the file's own, in a deterministic order): accepted. Fewer means lost lines.
  if (count_obj_vertex_lines(path) <= read_count) return;  // the common, cheap case
  std::ifstream in(path);
  std::string line;
  size_t line_number = 0, vertex_lines = 0;
  while (std::getline(in, line)) {
    ++line_number;
    if (line.size() < 2 || line[0] != 'v' || !std::isspace(static_cast<unsigned char>(line[1]))) continue;
    ++vertex_lines;
    const char* p = line.c_str() + 1;
    for (int c = 0; c < 3; ++c) {
      char* end = nullptr;
      const double value = std::strtod(p, &end);
      if (end == p || !std::isfinite(value)) {
        throw std::runtime_error(path + ": line " + std::to_string(line_number) +
                                 " is a vertex without three finite coordinates: '" + line.substr(0, 60) + "'");
      }
      p = end;
    }
  }
  if (vertex_lines > read_count) {
    throw std::runtime_error(path + ": the file has " + std::to_string(vertex_lines) +
                             " vertex lines but only " + std::to_string(read_count) + " could be read");
  }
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
  if (ends_with_obj(path)) check_obj_vertices(path, mesh.n_vertices());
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

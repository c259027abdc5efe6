#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "rigidseg/mesh.hpp"
#include "rigidseg/mesh_io.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace {
// A mesh's connectivity, computed once and shared by every frame of a dynamic mesh.
struct MeshTopology {
  Index num_vertices;
  RowMatrixX2i edges;
  int fit_rings;
  Adjacency rings;  // the neighbourhoods the per-vertex fits use (fit_rings rings)
  MeshTopology(const Eigen::Ref<const RowMatrixX3i>& faces, Index n, int fit_rings)
      : num_vertices(n), edges(mesh_edges(faces, n)), fit_rings(fit_rings),
        rings(ring_neighbourhoods(vertex_adjacency(edges, n), fit_rings)) {}
};
}  // namespace

namespace rigidseg::bindings {
const Adjacency& topology_rings(const py::object& topology) {
  return topology.cast<const MeshTopology&>().rings;
}

void bind_mesh(py::module_& m) {
  py::class_<MeshTopology>(m, "MeshTopology",
                           "Edges and per-vertex fit neighbourhoods (one-rings, or fit_rings rings) of a triangle mesh (built once, reused per frame).")
      .def(py::init<const Eigen::Ref<const RowMatrixX3i>&, Index, int>(), py::arg("faces"),
           py::arg("num_vertices"), py::arg("fit_rings") = 1, py::call_guard<py::gil_scoped_release>())
      .def_readonly("fit_rings", &MeshTopology::fit_rings, "rings in each per-vertex fit's neighbourhood")
      .def_readonly("num_vertices", &MeshTopology::num_vertices)
      .def_readonly("edges", &MeshTopology::edges, "(E, 2) int64, i < j")
      .def_property_readonly("degrees", [](const MeshTopology& t) {
        VectorXi d(t.num_vertices);
        for (Index v = 0; v < t.num_vertices; ++v) d[v] = t.rings.offsets[v + 1] - t.rings.offsets[v];
        return d;
      });
  m.def("mesh_edges", &mesh_edges, py::arg("faces"), py::arg("num_vertices"),
        "Unique undirected edges (i < j) of a triangle mesh.");
  m.def("connected_pieces", &connected_pieces, py::arg("labels"), py::arg("edges"),
        py::call_guard<py::gil_scoped_release>(),
        "Split a labelling into connected pieces; returns the piece index per vertex.");
  m.def(
      "join_stray_pieces",
      [](VectorXi labels, const Eigen::Ref<const RowMatrixX2i>& edges, Index next_id) {
        Index next = 0;
        {
          py::gil_scoped_release release;
          next = join_stray_pieces(labels, edges, next_id);
        }
        return py::make_tuple(labels, next);
      },
      py::arg("labels"), py::arg("edges"), py::arg("next_id"),
      "Each label kept on its largest connected piece, the others joined to the neighbouring label sharing most "
      "edges (or given new labels from next_id); returns (labels, next unused label).");
  // MeshReadError reaches Python as _core.MeshReadError(ValueError) holding "location:
  // reason" only (ASCII): the caller names the file with its own, decoded, path.
  static PyObject* mesh_read_error =
      PyErr_NewException("rigidseg._core.MeshReadError", PyExc_ValueError, nullptr);
  m.attr("MeshReadError") = py::handle(mesh_read_error);
  py::register_local_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const MeshReadError& e) {
      const std::string text = e.location().empty() ? e.reason() : e.location() + ": " + e.reason();
      PyErr_SetString(mesh_read_error, text.c_str());
    }
  });
  auto read = [](MeshArrays (*reader)(const std::string&)) {
    return [reader](const std::string& path) {
      MeshArrays mesh;
      {
        py::gil_scoped_release release;
        mesh = reader(path);
      }
      return py::make_tuple(std::move(mesh.vertices), std::move(mesh.faces));
    };
  };
  m.def("read_mesh", read(&read_mesh), py::arg("path"),
        "Read a mesh file (OBJ/OFF/PLY natively, STL/OM with OpenMesh); path as str or bytes "
        "(os.fsencode). Returns (vertices (V,3) float64, faces (F,3) int64); raises MeshReadError.");
  m.def("read_mesh_openmesh", read(&read_mesh_openmesh), py::arg("path"),
        "Read a mesh file with OpenMesh (float32 coordinates, non-manifold vertices duplicated); "
        "for STL/OM and for comparison. Returns (vertices, faces); raises MeshReadError.");
}
}  // namespace rigidseg::bindings

// Bindings of surface_fit.hpp, min_cut.hpp and graph_cut.hpp (the label refinements' kernels). Thin:
// arrays in as Eigen::Ref, the GIL released around the work; motions travel as (K, 3, 3)
// rotations flattened to (K, 9) by the caller.
#include <pybind11/eigen.h>

#include "bindings.hpp"
#include "rigidseg/graph_cut.hpp"
#include "rigidseg/min_cut.hpp"
#include "rigidseg/surface_fit.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace rigidseg::bindings {

using Rot9 = Eigen::Matrix<double, Eigen::Dynamic, 9, Eigen::RowMajor>;

void bind_surface(py::module_& m) {
  py::class_<SurfaceFitOptions>(m, "SurfaceFitOptions", "Options of the surface fit (see surface_fit.hpp).")
      .def(py::init<>())
      .def_readwrite("iterations", &SurfaceFitOptions::iterations)
      .def_readwrite("tangential_weight", &SurfaceFitOptions::tangential_weight)
      .def_readwrite("tracked_weight", &SurfaceFitOptions::tracked_weight)
      .def_readwrite("normal_cos", &SurfaceFitOptions::normal_cos)
      .def_readwrite("reject_factor", &SurfaceFitOptions::reject_factor)
      .def_readwrite("mismatch_cost", &SurfaceFitOptions::mismatch_cost);

  py::class_<SurfaceTarget>(m, "SurfaceTarget", "A frame's vertices (kd-tree) and unit normals.")
      .def(py::init<const Eigen::Ref<const RowMatrixX3d>&, const Eigen::Ref<const RowMatrixX3d>&>(),
           py::arg("vertices"), py::arg("normals"), py::call_guard<py::gil_scoped_release>());

  m.def(
      "fit_surface_motions",
      [](const Eigen::Ref<const RowMatrixX3d>& points, const Eigen::Ref<const RowMatrixX3d>& normals,
         const Eigen::Ref<const VectorXi>& labels, const SurfaceTarget& target,
         const Eigen::Ref<const RowMatrixX3d>& tracked, const Eigen::Ref<const Rot9>& rotations,
         const Eigen::Ref<const RowMatrixX3d>& translations, const SurfaceFitOptions& options) {
        Rot9 r = rotations;
        RowMatrixX3d t = translations;
        {
          py::gil_scoped_release release;
          fit_surface_motions(points, normals, labels, target, tracked, r, t, options);
        }
        return py::make_tuple(r, t);
      },
      py::arg("points"), py::arg("normals"), py::arg("labels"), py::arg("target"), py::arg("tracked"),
      py::arg("rotations"), py::arg("translations"), py::arg("options"),
      "ICP of every cluster onto the target surface from the given motions -> (rotations (K,9), translations (K,3)).");
  m.def("surface_costs", &surface_costs, py::arg("points"), py::arg("normals"), py::arg("vertex"), py::arg("cluster"),
        py::arg("target"), py::arg("tracked"), py::arg("rotations"), py::arg("translations"), py::arg("options"),
        py::call_guard<py::gil_scoped_release>(),
        "Cost of moving each (vertex, cluster) pair with the cluster's motion onto the target (#pairs,).");
  m.def(
      "min_cut_source_side",
      [](Index num_nodes, Index source, Index sink, const Eigen::Ref<const VectorXi>& tails,
         const Eigen::Ref<const VectorXi>& heads, const Eigen::Ref<const VectorXi>& capacities) {
        Eigen::Matrix<bool, Eigen::Dynamic, 1> side;
        Index flow = 0;
        {
          py::gil_scoped_release release;
          side = min_cut_source_side(num_nodes, source, sink, tails, heads, capacities, &flow);
        }
        return py::make_tuple(side, flow);
      },
      py::arg("num_nodes"), py::arg("source"), py::arg("sink"), py::arg("tails"), py::arg("heads"),
      py::arg("capacities"),
      "Minimum s-t cut (Dinic) -> (source side (num_nodes,) bool: reachable from the source in the "
      "residual graph, max-flow value).");
  m.def("enforce_connected", &enforce_connected, py::arg("labels"), py::arg("edges"), py::arg("cost"),
        py::call_guard<py::gil_scoped_release>(),
        "Every label's vertices made connected: stray pieces join their cheapest neighbouring label -> (n,) labels.");
  m.def("alpha_expansion", &alpha_expansion, py::arg("labels"), py::arg("alpha"), py::arg("cost"), py::arg("edges"),
        py::arg("smoothness"), py::arg("free"), py::arg("edge_weights") = Eigen::VectorXd(),
        py::call_guard<py::gil_scoped_release>(),
        "One alpha expansion (one minimum cut) -> (n,) bool: the free vertices that switch to alpha.");
  m.def("expansion_round", &expansion_round, py::arg("labels"), py::arg("cost"), py::arg("edges"),
        py::arg("smoothness"), py::arg("band"), py::arg("valid"), py::arg("edge_weights") = Eigen::VectorXd(),
        py::call_guard<py::gil_scoped_release>(),
        "One round of alpha expansions (Potts smoothness, within band rings), then enforce_connected -> (n,) labels.");
}

}  // namespace rigidseg::bindings

// Bindings of knn.hpp, register.hpp and transfer.hpp. Thin: arrays in as Eigen::Ref
// (float64 coordinates, int64 indices), the GIL released around the work.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "rigidseg/knn.hpp"
#include "rigidseg/register.hpp"
#include "rigidseg/transfer.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace rigidseg::bindings {

void bind_register(py::module_& m) {
  py::class_<KdTree>(m, "KdTree",
                     "Exact 3-D kd-tree (FLANN) over its own copy of the points; queries return "
                     "squared distances and are safe from several threads.")
      .def(py::init<const Eigen::Ref<const RowMatrixX3d>&, int>(), py::arg("points"),
           py::arg("leaf_max_size") = 10)
      .def_property_readonly("size", &KdTree::size)
      .def_property_readonly("points", [](const KdTree& t) { return RowMatrixX3d(t.points()); })
      .def(
          "nearest",
          [](const KdTree& t, const Eigen::Ref<const RowMatrixX3d>& q) {
            VectorXi idx;
            Eigen::VectorXd d;
            {
              py::gil_scoped_release release;
              t.nearest(q, idx, d);
            }
            return py::make_tuple(idx, d);
          },
          py::arg("queries"), "Nearest point per query row -> (indices (Q,), dist_sq (Q,)).")
      .def(
          "k_nearest",
          [](const KdTree& t, const Eigen::Ref<const RowMatrixX3d>& q, int k) {
            RowMatrixXi idx;
            RowMatrixXd d;
            {
              py::gil_scoped_release release;
              t.k_nearest(q, k, idx, d);
            }
            return py::make_tuple(idx, d);
          },
          py::arg("queries"), py::arg("k"), "k nearest points, closest first -> (indices (Q,k), dist_sq (Q,k)).");

  py::class_<RegisterOptions>(m, "RegisterOptions", "Options of register_meshes (see register.hpp).")
      .def(py::init<>())
      .def_readwrite("patch_radii", &RegisterOptions::patch_radii)
      .def_readwrite("min_radius_edges", &RegisterOptions::min_radius_edges)
      .def_readwrite("iterations_per_level", &RegisterOptions::iterations_per_level)
      .def_readwrite("gauss_newton_steps", &RegisterOptions::gauss_newton_steps)
      .def_readwrite("rigidity_weight", &RegisterOptions::rigidity_weight)
      .def_readwrite("robust_rigidity", &RegisterOptions::robust_rigidity)
      .def_readwrite("point_to_point_weight", &RegisterOptions::point_to_point_weight)
      .def_readwrite("target_to_source_weight", &RegisterOptions::target_to_source_weight)
      .def_readwrite("max_normal_angle_deg", &RegisterOptions::max_normal_angle_deg)
      .def_readwrite("max_distance_factor", &RegisterOptions::max_distance_factor)
      .def_readwrite("samples_per_patch", &RegisterOptions::samples_per_patch)
      .def_readwrite("min_samples", &RegisterOptions::min_samples)
      .def_readwrite("last_level_uses_every_vertex", &RegisterOptions::last_level_uses_every_vertex)
      .def_readwrite("damping", &RegisterOptions::damping)
      .def_readwrite("direct_max_patches", &RegisterOptions::direct_max_patches)
      .def_readwrite("cg_iterations", &RegisterOptions::cg_iterations)
      .def_readwrite("blend_sigma", &RegisterOptions::blend_sigma)
      .def_readwrite("threads", &RegisterOptions::threads);

  m.def(
      "register_meshes",
      [](const Eigen::Ref<const RowMatrixX3d>& sv, const Eigen::Ref<const RowMatrixX3i>& sf,
         const Eigen::Ref<const RowMatrixX3d>& tv, const Eigen::Ref<const RowMatrixX3i>& tf,
         const RegisterOptions& options, const py::object& initial, const py::object& predicted) {
        RegisterResult r;
        RowMatrixX3d start, guess;
        const bool has_start = !initial.is_none(), has_guess = !predicted.is_none();
        if (has_start) start = initial.cast<RowMatrixX3d>();
        if (has_guess) guess = predicted.cast<RowMatrixX3d>();
        {
          py::gil_scoped_release release;
          r = register_meshes(sv, sf, tv, tf, options, has_start ? &start : nullptr, has_guess ? &guess : nullptr);
        }
        py::list levels;
        for (const auto& l : r.levels) {
          py::dict d;
          d["radius"] = l.radius;
          d["num_patches"] = l.num_patches;
          d["iterations"] = l.iterations;
          d["rms"] = l.rms;
          d["accepted"] = l.accepted;
          levels.append(d);
        }
        py::dict out;
        out["registered"] = r.registered;
        out["patch_of_vertex"] = r.patch_of_vertex;
        out["patch_transforms"] = r.patch_transforms;
        out["levels"] = levels;
        out["mean_edge_length"] = r.mean_edge_length;
        out["converged"] = r.converged;
        out["message"] = r.message;
        out["used_prediction"] = r.used_prediction;
        out["start_distance"] = r.start_distance;
        out["prediction_distance"] = r.prediction_distance;
        return out;
      },
      py::arg("source_vertices"), py::arg("source_faces"), py::arg("target_vertices"),
      py::arg("target_faces"), py::arg("options") = RegisterOptions(), py::arg("initial") = py::none(),
      py::arg("predicted") = py::none(),
      "Non-rigid patch registration of the source mesh onto the target (Cagniart et al. 2010), "
      "optionally from the source's current positions `initial` (Vs,3) (template tracking) and "
      "with a second, predicted start `predicted` (Vs,3) kept when it covers the target better; "
      "returns a dict with 'registered' (Vs,3), 'patch_of_vertex', 'patch_transforms' (P,16), "
      "'levels', 'mean_edge_length', 'converged', 'message', 'used_prediction', "
      "'start_distance', 'prediction_distance'.");
  m.def("vertex_normals", &vertex_normals, py::arg("vertices"), py::arg("faces"),
        py::call_guard<py::gil_scoped_release>(), "Area-weighted unit vertex normals (V,3).");
  m.def(
      "geodesic_patches",
      [](const Eigen::Ref<const RowMatrixX3d>& v, const Eigen::Ref<const RowMatrixX2i>& e, double radius) {
        std::vector<Index> centers;
        VectorXi patch;
        {
          py::gil_scoped_release release;
          patch = geodesic_patches(v, e, radius, &centers);
        }
        return py::make_tuple(patch, centers);
      },
      py::arg("vertices"), py::arg("edges"), py::arg("radius"),
      "Geodesic farthest-point patches -> (patch per vertex, centre vertices).");
  m.def(
      "vertex_maps",
      [](const Eigen::Ref<const RowMatrixX3d>& registered, const Eigen::Ref<const RowMatrixX3d>& next) {
        VertexMaps maps;
        {
          py::gil_scoped_release release;
          maps = vertex_maps(registered, next);
        }
        return py::make_tuple(maps.forward, maps.forward_dist_sq, maps.backward, maps.backward_dist_sq);
      },
      py::arg("registered"), py::arg("next"),
      "Forward (F'_k -> F_k+1) and backward (F_k+1 -> F'_k) nearest-vertex maps -> "
      "(forward, forward_dist_sq, backward, backward_dist_sq).");
  m.def(
      "transfer_labels",
      [](const Eigen::Ref<const VectorXi>& labels, const Eigen::Ref<const VectorXi>& scatter,
         const Eigen::Ref<const VectorXi>& gather, const Eigen::Ref<const RowMatrixX2i>& dest_edges) {
        TransferResult r;
        {
          py::gil_scoped_release release;
          r = transfer_labels(labels, scatter, gather, dest_edges);
        }
        py::dict out;
        out["labels"] = r.labels;
        out["num_labels"] = r.num_labels;
        out["parent"] = r.parent;
        out["scattered"] = r.scattered;
        out["gathered"] = r.gathered;
        out["split"] = r.split;
        out["absorbed"] = r.absorbed;
        return out;
      },
      py::arg("source_labels"), py::arg("scatter"), py::arg("gather"), py::arg("dest_edges"),
      "Scatter labels, fill by the gather map, keep every label connected (see transfer.hpp).");
  m.def("transport_points", &transport_points, py::arg("points"), py::arg("vertices"),
        py::arg("displacements"), py::arg("k") = 4, py::call_guard<py::gil_scoped_release>(),
        "Move points by the displacement field of the vertices (inverse squared distance over k nearest).");
  m.def("transport_affine", &transport_affine, py::arg("points"), py::arg("vertices"),
        py::arg("displacements"), py::arg("k") = 8, py::arg("ridge") = 1e-2,
        py::call_guard<py::gil_scoped_release>(),
        "Move points by a local affine fit of the vertices' displacement field (see transfer.hpp).");
}

}  // namespace rigidseg::bindings

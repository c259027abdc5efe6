#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <stdexcept>

#include "bindings.hpp"
#include "rigidseg/motion.hpp"
#include "rigidseg/window_merge.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace rigidseg::bindings {
const Adjacency& topology_rings(const py::object& topology);

namespace {
DistanceKind parse_kind(const std::string& name) {
  if (name == "log") return DistanceKind::Log;
  if (name == "frobenius") return DistanceKind::Frobenius;
  if (name == "residual") return DistanceKind::Residual;
  throw std::invalid_argument("distance must be 'log', 'frobenius' or 'residual', got '" + name + "'");
}

DistanceOptions make_options(const std::string& kind, double unit, bool local) {
  DistanceOptions o;
  o.kind = parse_kind(kind);
  o.length_unit = unit;
  o.local_frame = local;
  return o;
}

// (count, m) transforms stored [c * m + f] (or [f * n + v] with frame_major) -> array.
py::array_t<double> stack_transforms(const std::vector<Eigen::Matrix4d>& T, Index outer, Index inner,
                                     bool swap) {
  py::array_t<double> out({outer, inner, Index{4}, Index{4}});
  auto a = out.mutable_unchecked<4>();
  for (Index o = 0; o < outer; ++o)
    for (Index i = 0; i < inner; ++i) {
      const Eigen::Matrix4d& M = swap ? T[i * outer + o] : T[o * inner + i];
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) a(o, i, r, c) = M(r, c);
    }
  return out;
}
}  // namespace

void bind_motion(py::module_& m) {
  m.def(
      "fit_vertex_motions",
      [](const py::object& topology, const Eigen::Ref<const RowMatrixX3d>& reference,
         const Eigen::Ref<const RowMatrixX3d>& targets) {
        const Adjacency& rings = topology_rings(topology);
        VertexMotions vm;
        {
          py::gil_scoped_release release;
          vm = fit_vertex_motions(reference, targets, rings);
        }
        Eigen::Map<const Eigen::Matrix<double, -1, -1, Eigen::RowMajor>> rms(
            vm.rms.data(), vm.num_frames, vm.num_vertices);
        return py::make_tuple(stack_transforms(vm.transforms, vm.num_frames, vm.num_vertices, false),
                              Eigen::MatrixXd(rms));
      },
      py::arg("topology"), py::arg("reference"), py::arg("targets"),
      "One-ring rigid motions: targets (m*V, 3) -> (transforms (m, V, 4, 4), rms (m, V)).");
  m.def(
      "window_edge_distances",
      [](const py::object& topology, const Eigen::Ref<const RowMatrixX3d>& reference,
         const Eigen::Ref<const RowMatrixX3d>& targets, const Eigen::Ref<const RowMatrixX2i>& edges,
         const std::string& distance, double length_unit, bool local_frame) {
        const Adjacency& rings = topology_rings(topology);
        const DistanceOptions options = make_options(distance, length_unit, local_frame);
        py::gil_scoped_release release;
        return window_edge_distances(reference, targets, rings, edges, options);
      },
      py::arg("topology"), py::arg("reference"), py::arg("targets"), py::arg("edges"),
      py::arg("distance") = "log", py::arg("length_unit") = 1.0, py::arg("local_frame") = true,
      "Per-edge motion distance d_ij summed over the window (the one-rings of the edges' endpoints fitted "
      "inside).");
  m.def(
      "fit_cluster_motions",
      [](const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters) {
        ClusterMotions cm;
        {
          py::gil_scoped_release release;
          cm = fit_cluster_motions(reference, targets, labels, num_clusters);
        }
        using RowMat = Eigen::Matrix<double, -1, -1, Eigen::RowMajor>;
        Eigen::Map<const RowMat> rms(cm.rms.data(), cm.num_clusters, cm.num_frames);
        Eigen::Map<const RowMat> mean(cm.mean_residual.data(), cm.num_clusters, cm.num_frames);
        return py::make_tuple(stack_transforms(cm.transforms, cm.num_clusters, cm.num_frames, false),
                              RowMat(rms), RowMat(mean));
      },
      py::arg("reference"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"),
      "Cluster rigid motions: -> (transforms (C, m, 4, 4), rms (C, m), mean_residual (C, m)).");
  m.def(
      "cluster_pair_distances",
      [](const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
         const Eigen::Ref<const RowMatrixX2i>& pairs, const Eigen::Ref<const RowMatrixX3d>& centers,
         const std::string& distance, double length_unit, bool local_frame) {
        const DistanceOptions options = make_options(distance, length_unit, local_frame);
        py::gil_scoped_release release;
        const ClusterMotions cm = fit_cluster_motions(reference, targets, labels, num_clusters);
        return cluster_pair_distances(cm, pairs, centers, options);
      },
      py::arg("reference"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"),
      py::arg("pairs"), py::arg("centers"), py::arg("distance") = "log", py::arg("length_unit") = 1.0,
      py::arg("local_frame") = true, "Merge distance between cluster motions, summed over the window.");
  m.def(
      "cluster_pair_residuals",
      [](const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters,
         const Eigen::Ref<const RowMatrixX2i>& pairs) {
        py::gil_scoped_release release;
        return cluster_pair_residuals(reference, targets, labels, num_clusters, pairs);
      },
      py::arg("reference"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"), py::arg("pairs"),
      "Mean squared residual of each pair's union rigid fit, frame by frame: (m, P); a pair (c, c) gives "
      "cluster c's own.");
  m.def("boundary_moves", &boundary_moves, py::arg("reference"), py::arg("targets"), py::arg("labels"),
        py::arg("num_clusters"), py::arg("edges"), py::arg("factor"), py::arg("min_gain"),
        py::call_guard<py::gil_scoped_release>(),
        "One sweep of boundary reassignment: (M, 2) rows (vertex, cluster) of the vertices a neighbouring "
        "cluster's window motion explains clearly better than their own.");
  py::class_<MergingClusterMoments>(m, "MergingClusterMoments",
                                    "Rigid-fit moments of clusters that only merge: residuals as "
                                    "cluster_pair_residuals on the merged labels gives them.")
      .def(py::init([](const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
                       const Eigen::Ref<const VectorXi>& labels, Index num_clusters) {
             py::gil_scoped_release release;
             return new MergingClusterMoments(reference, targets, labels, num_clusters);
           }),
           py::arg("reference"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"))
      .def("merge", &MergingClusterMoments::merge, py::arg("keep"), py::arg("gone"),
           py::call_guard<py::gil_scoped_release>(), "Slot gone joins slot keep.")
      .def("pair_residuals", &MergingClusterMoments::pair_residuals, py::arg("pairs"),
           py::call_guard<py::gil_scoped_release>(), "(m, P) mean squared residuals of the slot pairs' unions.")
      .def("group_residual", &MergingClusterMoments::group_residual, py::arg("group"),
           py::call_guard<py::gil_scoped_release>(), "(m,) mean squared residual of one fit to the group's union.")
      .def("side_costs", &MergingClusterMoments::side_costs, py::arg("a"), py::arg("b"),
           py::call_guard<py::gil_scoped_release>(),
           "(2,) each side's squared residual under the union's rigid fits, summed over the frames.")
      .def_property_readonly("num_frames", &MergingClusterMoments::num_frames);
  m.def(
      "merge_static",
      [](const Eigen::Ref<const RowMatrixX3d>& reference, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters, const Eigen::Ref<const RowMatrixX2i>& adjacency,
         double ratio, double floor, double worst_frame_sq, bool bridges, double bridge_ratio, double soft_ratio,
         double mean_edge, double soft_level, double soft_combined, double soft_extra_sq, double soft_combined_gate,
         double gate) {
        StaticMergeOptions o;
        o.ratio = ratio;
        o.floor = floor;
        o.worst_frame_sq = worst_frame_sq;
        o.bridges = bridges;
        o.bridge_ratio = bridge_ratio;
        o.soft_ratio = soft_ratio;
        o.mean_edge = mean_edge;
        o.soft_level = soft_level;
        o.soft_combined = soft_combined;
        o.soft_extra_sq = soft_extra_sq;
        o.soft_combined_gate = soft_combined_gate;
        o.gate = gate;
        StaticMerges result;
        {
          py::gil_scoped_release release;
          result = merge_static(reference, targets, labels, num_clusters, adjacency, o);
        }
        RowMatrixX2i merges(static_cast<Index>(result.merges.size()), 2);
        for (size_t i = 0; i < result.merges.size(); ++i)
          merges.row(static_cast<Index>(i)) << result.merges[i].first, result.merges[i].second;
        return py::make_tuple(result.root, merges);
      },
      py::arg("reference"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"), py::arg("adjacency"),
      py::arg("ratio"), py::arg("floor"), py::arg("worst_frame_sq"), py::arg("bridges"), py::arg("bridge_ratio"),
      py::arg("soft_ratio"), py::arg("mean_edge"), py::arg("soft_level"), py::arg("soft_combined"),
      py::arg("soft_extra_sq"), py::arg("soft_combined_gate"), py::arg("gate"),
      "Merges of adjacent clusters that do not move against each other over one window: (root (K,), merges "
      "(M, 2) kept and gone clusters in order).");
}
}  // namespace rigidseg::bindings

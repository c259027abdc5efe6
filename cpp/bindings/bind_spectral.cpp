#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <stdexcept>

#include "bindings.hpp"
#include "rigidseg/graph.hpp"
#include "rigidseg/spectral.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace rigidseg::bindings {
void bind_spectral(py::module_& m) {
  m.def("motion_weights", &motion_weights, py::arg("distances"), py::arg("eps"),
        "Edge weights 1 / (d + eps).");
  m.def(
      "spectral_split",
      [](const Eigen::Ref<const RowMatrixX2i>& edges, const Eigen::Ref<const Eigen::VectorXd>& weights,
         const Eigen::Ref<const Eigen::VectorXd>& distances, Index num_vertices, int max_clusters,
         int num_clusters, const std::string& eigengap_mode, double eigengap_threshold,
         double min_cluster_size, std::uint64_t seed, int kmeans_restarts, double min_cut_contrast,
         const Eigen::Ref<const Eigen::VectorXd>& vertex_mass) {
        SpectralOptions o;
        o.max_clusters = max_clusters;
        o.num_clusters = num_clusters;
        if (eigengap_mode == "relative") o.eigengap_mode = EigengapMode::Relative;
        else if (eigengap_mode == "absolute") o.eigengap_mode = EigengapMode::Absolute;
        else throw std::invalid_argument("eigengap_mode must be 'relative' or 'absolute'");
        o.eigengap_threshold = eigengap_threshold;
        o.min_cluster_size = min_cluster_size;
        o.vertex_mass = vertex_mass;
        o.seed = seed;
        o.kmeans_restarts = kmeans_restarts;
        o.min_cut_contrast = min_cut_contrast;
        SpectralResult r;
        {
          py::gil_scoped_release release;
          r = spectral_split(edges, weights, distances, num_vertices, o);
        }
        py::dict out;
        out["labels"] = r.labels;
        out["num_pieces"] = r.num_pieces;
        out["chosen_k"] = r.chosen_k;
        out["best_score"] = r.best_score;
        out["eigenvalues"] = r.eigenvalues;
        out["pieces_before_absorption"] = r.pieces_before_absorption;
        out["converged"] = r.converged;
        out["pieces_joined_by_contrast"] = r.pieces_joined_by_contrast;
        out["message"] = r.message;
        return out;
      },
      py::arg("edges"), py::arg("weights"), py::arg("distances"), py::arg("num_vertices"),
      py::arg("max_clusters") = 12, py::arg("num_clusters") = 0, py::arg("eigengap_mode") = "relative",
      py::arg("eigengap_threshold") = 3.0, py::arg("min_cluster_size") = 1.0, py::arg("seed") = 0,
      py::arg("kmeans_restarts") = 4, py::arg("min_cut_contrast") = 0.0,
      py::arg("vertex_mass") = Eigen::VectorXd(),
      "Normalized spectral split of one connected graph; returns a dict (labels, eigenvalues, ...).");
  m.def(
      "kmeans",
      [](const Eigen::Ref<const Eigen::MatrixXd>& points, int k, std::uint64_t seed, int restarts,
         int max_iterations) {
        double inertia = 0.0;
        VectorXi labels = kmeans(points, k, seed, restarts, max_iterations, &inertia);
        return py::make_tuple(labels, inertia);
      },
      py::arg("points"), py::arg("k"), py::arg("seed") = 0, py::arg("restarts") = 4,
      py::arg("max_iterations") = 100, "Seeded k-means++ / Lloyd; returns (labels, inertia).");
}
}  // namespace rigidseg::bindings

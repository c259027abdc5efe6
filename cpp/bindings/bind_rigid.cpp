#include <pybind11/eigen.h>

#include "bindings.hpp"
#include "rigidseg/rigid.hpp"

namespace py = pybind11;
using namespace rigidseg;

namespace rigidseg::bindings {
void bind_rigid(py::module_& m) {
  m.def(
      "fit_rigid",
      [](const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& target) {
        const RigidFit fit = fit_rigid(source, target);
        return py::make_tuple(fit.transform, fit.rms, fit.rank);
      },
      py::arg("source"), py::arg("target"),
      "Best rigid transform source -> target; returns (T (4,4), rms, rank).");
  m.def(
      "kabsch_moments",
      [](const Eigen::Ref<const RowMatrixX3d>& source, const Eigen::Ref<const RowMatrixX3d>& targets,
         const Eigen::Ref<const VectorXi>& labels, Index num_clusters, const Eigen::Ref<const Eigen::VectorXd>& weights) {
        KabschMoments m;
        {
          py::gil_scoped_release release;
          m = kabsch_moments(source, targets, labels, num_clusters, weights);
        }
        return py::make_tuple(m.mass, m.source_sum, m.target_sum, m.cross);
      },
      py::arg("source"), py::arg("targets"), py::arg("labels"), py::arg("num_clusters"), py::arg("weights"),
      "Per-cluster Kabsch moments -> (mass (K,), sum w p (K,3), sum w q (K,3F), cross (3K,3F)).");
  m.def("se3_log", &se3_log, py::arg("transform"), "SE(3) logarithm -> twist (omega, u), (6,).");
  m.def("se3_exp", &se3_exp, py::arg("twist"), "SE(3) exponential of a twist (omega, u).");
}
}  // namespace rigidseg::bindings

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
  m.def("se3_log", &se3_log, py::arg("transform"), "SE(3) logarithm -> twist (omega, u), (6,).");
  m.def("se3_exp", &se3_exp, py::arg("twist"), "SE(3) exponential of a twist (omega, u).");
}
}  // namespace rigidseg::bindings

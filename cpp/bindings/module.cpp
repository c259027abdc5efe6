#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "rigidseg C++ kernels (rigid fits, motion distances, spectral clustering, I/O)";
  m.attr("__version__") = RIGIDSEG_VERSION;
  rigidseg::bindings::bind_mesh(m);
  rigidseg::bindings::bind_rigid(m);
  rigidseg::bindings::bind_motion(m);
  rigidseg::bindings::bind_spectral(m);
  rigidseg::bindings::bind_register(m);
  rigidseg::bindings::bind_surface(m);
}

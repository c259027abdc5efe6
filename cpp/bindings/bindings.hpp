#pragma once
// One bind_<stage> function per binding file; module.cpp calls them all.
#include <pybind11/pybind11.h>

namespace rigidseg::bindings {
void bind_mesh(pybind11::module_& m);
void bind_rigid(pybind11::module_& m);
void bind_motion(pybind11::module_& m);
void bind_spectral(pybind11::module_& m);
void bind_register(pybind11::module_& m);  // knn, register, transfer
void bind_surface(pybind11::module_& m);
}  // namespace rigidseg::bindings

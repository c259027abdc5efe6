cmake_minimum_required(VERSION 3.18)
project(rigidseg VERSION 0.1.0 LANGUAGES CXX)

# Options. The Python extension is built when scikit-build-core drives the build;
# a plain `cmake -S . -B build` builds the C++ library (and its tests when this is
# the top-level project), which is what tool builders and ctest use.
if(DEFINED SKBUILD)
  set(_rigidseg_python_default ON)
else()
  set(_rigidseg_python_default OFF)
endif()
option(RIGIDSEG_BUILD_PYTHON "Build the pybind11 extension rigidseg._core" ${_rigidseg_python_default})
include(CTest)  # defines BUILD_TESTING (ON by default)
if(NOT CMAKE_PROJECT_NAME STREQUAL PROJECT_NAME)
  set(BUILD_TESTING OFF)
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(RIGIDSEG_APT_HINT "sudo apt-get install -y libeigen3-dev libflann-dev libopenmesh-dev libspectra-dev liblz4-dev")
macro(rigidseg_require pkg)
  find_package(${pkg} ${ARGN} QUIET)
  if(NOT ${pkg}_FOUND)
    message(FATAL_ERROR "rigidseg needs the C++ package '${pkg}', which CMake could not find. "
                        "On Debian/Ubuntu run: ${RIGIDSEG_APT_HINT}")
  endif()
endmacro()
rigidseg_require(Eigen3 3.4 CONFIG)
rigidseg_require(flann CONFIG)
rigidseg_require(OpenMesh CONFIG)
rigidseg_require(spectra CONFIG)
find_package(OpenMP QUIET COMPONENTS CXX)

# ---------------------------------------------------------------- core library
add_library(rigidseg_core STATIC
  cpp/src/mesh.cpp
  cpp/src/mesh_io.cpp
  cpp/src/rigid.cpp
  cpp/src/motion.cpp
  cpp/src/graph.cpp
  cpp/src/spectral.cpp
  cpp/src/knn.cpp
  cpp/src/register.cpp
  cpp/src/transfer.cpp
  cpp/src/surface_fit.cpp
  cpp/src/min_cut.cpp
  cpp/src/graph_cut.cpp
  cpp/src/blend_weights.cpp
  cpp/src/window_merge.cpp
  cpp/src/motion_costs.cpp
)
add_library(rigidseg::core ALIAS rigidseg_core)
set_target_properties(rigidseg_core PROPERTIES
  OUTPUT_NAME rigidseg_core
  POSITION_INDEPENDENT_CODE ON
  EXPORT_NAME core)
target_compile_features(rigidseg_core PUBLIC cxx_std_17)
target_include_directories(rigidseg_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:include>)
target_link_libraries(rigidseg_core
  PUBLIC Eigen3::Eigen Spectra::Spectra
  PRIVATE OpenMeshCore flann::flann_cpp)
if(OpenMP_CXX_FOUND)
  target_link_libraries(rigidseg_core PUBLIC OpenMP::OpenMP_CXX)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(rigidseg_core PRIVATE -Wall -Wextra)
  # the data costs' kernels do the same operations on every machine and in every clone
  set_source_files_properties(cpp/src/motion_costs.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
endif()

# ---------------------------------------------------------------- install + package config
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS rigidseg_core EXPORT rigidsegTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT development
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT development)
install(DIRECTORY cpp/include/rigidseg DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT development)
install(EXPORT rigidsegTargets NAMESPACE rigidseg::
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rigidseg COMPONENT development)
configure_package_config_file(cpp/cmake/rigidsegConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/rigidsegConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rigidseg)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/rigidsegConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/rigidsegConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/rigidsegConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rigidseg COMPONENT development)

# ---------------------------------------------------------------- Python extension
if(RIGIDSEG_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB RIGIDSEG_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  pybind11_add_module(_core ${RIGIDSEG_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE rigidseg_core)
  target_compile_definitions(_core PRIVATE RIGIDSEG_VERSION="${PROJECT_VERSION}")
  install(TARGETS _core LIBRARY DESTINATION rigidseg COMPONENT python)
endif()

# ---------------------------------------------------------------- tests
if(BUILD_TESTING)
  add_subdirectory(cpp/tests)
endif()

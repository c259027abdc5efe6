#pragma once
/// @file mesh_io.hpp
/// Mesh file reading through OpenMesh (OBJ, PLY, OFF, STL, OM).
#include <string>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// A triangle mesh as plain arrays.
struct MeshArrays {
  RowMatrixX3d vertices;  ///< @c size = [#V, 3]
  RowMatrixX3i faces;     ///< @c size = [#F, 3]; polygons are fan-triangulated
};

/// Read a mesh file with OpenMesh. Vertex order is the file's order; polygons are
/// triangulated as a fan. Thread-safe (each call uses its own OpenMesh mesh).
/// @throws std::runtime_error naming the path when OpenMesh cannot read the file or
///         the file holds no vertices
MeshArrays read_mesh(const std::string& path);

}  // namespace rigidseg

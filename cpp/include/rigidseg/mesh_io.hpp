#pragma once
/// @file mesh_io.hpp
/// Mesh file reading: a native reader for OBJ, OFF and PLY (ascii and binary), and
/// OpenMesh for STL and OM.
///
/// The native reader keeps the file's vertices exactly: one vertex per OBJ `v` line or
/// OFF/PLY vertex record, in the file's order, coordinates as float64 (a PLY float32
/// property is widened, a float64 one read as is). Polygons are fan-triangulated. Every
/// problem is a MeshReadError naming where it is (a line, or a record of a binary PLY):
/// a face index out of range, zero, negative (OBJ relative indices are resolved) or
/// repeated, a face of fewer than 3 vertices, a coordinate that is not a finite number,
/// an unknown OBJ statement, header counts the file cannot hold (checked before anything
/// is allocated) or data after the last declared record.
#include <stdexcept>
#include <string>
#include <string_view>

#include "rigidseg/types.hpp"

namespace rigidseg {

/// A triangle mesh as plain arrays.
struct MeshArrays {
  RowMatrixX3d vertices;  ///< @c size = [#V, 3]
  RowMatrixX3i faces;     ///< @c size = [#F, 3]; polygons are fan-triangulated
};

/// The formats of the native reader.
enum class MeshFormat { obj, off, ply };

/// A mesh file that cannot be read. `what()` is `path: location: reason` on one line.
/// location() and reason() hold printable ASCII only: bytes of the file outside it are
/// quoted as `\xNN`, so the message is safe to decode in any encoding.
class MeshReadError : public std::runtime_error {
 public:
  MeshReadError(const std::string& path, const std::string& location, const std::string& reason);
  const std::string& path() const { return path_; }
  /// "line 12", "face 7" (binary PLY), or empty when the problem is the whole file.
  const std::string& location() const { return location_; }
  const std::string& reason() const { return reason_; }

 private:
  std::string path_, location_, reason_;
};

/// Parse the bytes of an OBJ, OFF or PLY file; @p name only names it in errors.
/// Thread-safe (no shared state).
/// @throws MeshReadError
MeshArrays parse_mesh(std::string_view data, MeshFormat format, const std::string& name);

/// Read a mesh file: OBJ, OFF and PLY with the native reader (one read of the file, then
/// parse_mesh), STL and OM with OpenMesh; chosen by the extension (any case).
/// Thread-safe.
/// @throws MeshReadError naming the path when the file cannot be read
MeshArrays read_mesh(const std::string& path);

/// Read a mesh file with OpenMesh (any format it knows). Vertex order is the file's, but
/// OpenMesh stores float32 coordinates and duplicates non-manifold vertices (appended
/// after the file's own); read_mesh uses it for STL and OM only.
/// @throws MeshReadError naming the path when OpenMesh cannot read the file or the file
///         holds no vertices
MeshArrays read_mesh_openmesh(const std::string& path);

}  // namespace rigidseg

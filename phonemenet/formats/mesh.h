#pragma once
/// Polygon meshes: OBJ, PLY and OFF reading, OBJ and PLY writing.
///
/// Vertex order is the file's order, exactly (OBJ `v` lines in order; texture
/// coordinates and normals are ignored and never cause vertices to be split; faces are
/// stored as given, so non-manifold input is neither dropped nor duplicated).
/// OBJ and ASCII OFF are parsed by strict parsers of ours (errors carry line numbers);
/// PLY (ASCII or binary) goes through OpenMesh's reader (errors name the element index).
#include <torch/types.h>

#include <cstdint>
#include <string>

namespace phonemenet {

/// A mesh as tensors.
struct Mesh {
  /// vertices [V, 3] float32, file order preserved exactly.
  torch::Tensor vertices;
  /// faces [F, k] int64 0-based vertex indices; k = largest face size, shorter faces
  /// padded with -1; k = 3 when triangulated. [0, 3] when the file has no faces.
  torch::Tensor faces;
};

/// Decodes mesh bytes of format `ext` ("obj", "ply" or "off", case-insensitive).
/// `triangulate` fans every polygon (v0, vi, vi+1) into triangles.
/// Throws FormatError naming `name`, the line (OBJ/OFF) and the offending value for
/// unreadable data, no vertices, a face index out of range, or a NaN/Inf coordinate
/// (naming the vertex index).
Mesh parse_mesh(const std::string& bytes, const std::string& ext, const std::string& name,
                bool triangulate = false);

/// Reads a mesh file; the format comes from the extension (.obj, .ply, .off).
Mesh read_mesh(const std::string& path, bool triangulate = false);

/// Writes vertices [V, 3] (any floating dtype) and faces [F, k] int64 (-1 padding allowed;
/// undefined or empty for a point cloud) as .obj (ASCII) or .ply (binary little endian)
/// chosen by the extension of `path`. Throws DataError on bad shapes/indices or I/O failure.
void write_mesh(const std::string& path, const torch::Tensor& vertices, const torch::Tensor& faces);

/// Writes frames [T, V, 3] as dir/frame_00000.<ext>, dir/frame_00001.<ext>, ... (dir is
/// created). `ext` is "obj" or "ply".
void write_mesh_sequence(const std::string& dir, const torch::Tensor& frames, const torch::Tensor& faces,
                         const std::string& ext = "obj");

/// Throws DataError "name: mesh has V vertices, expected E" unless mesh.vertices has
/// exactly `expected` rows.
void check_vertex_count(const Mesh& mesh, int64_t expected, const std::string& name);

}  // namespace phonemenet

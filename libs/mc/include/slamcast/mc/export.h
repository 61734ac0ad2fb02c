#pragma once
// Mesh and point-cloud export: PLY (binary little-endian or ASCII; float x y z, uchar red green
// blue, faces as uchar-counted uint lists) and binary glTF 2.0 (.glb: one buffer with float
// VEC3 POSITION with min/max, normalized unsigned-byte VEC4 COLOR_0 (alpha 255) and, for
// meshes, unsigned-int indices; points are drawn with mode POINTS).
//
// Stream writers throw Error(kUnavailable) when the stream fails; path writers also
// Error(kInvalidArgument) when the file cannot be created.

#include <filesystem>
#include <ostream>

#include "slamcast/mc/lod.h"
#include "slamcast/mc/mesh.h"

namespace slamcast::mc {

enum class PlyFormat { kBinaryLittleEndian, kAscii };

void write_ply(std::ostream& out, const Mesh& mesh, PlyFormat format = PlyFormat::kBinaryLittleEndian);
void write_ply(std::ostream& out, const PointCloud& points, PlyFormat format = PlyFormat::kBinaryLittleEndian);
void write_glb(std::ostream& out, const Mesh& mesh);
void write_glb(std::ostream& out, const PointCloud& points);

void write_ply(const std::filesystem::path& path, const Mesh& mesh, PlyFormat format = PlyFormat::kBinaryLittleEndian);
void write_ply(const std::filesystem::path& path, const PointCloud& points,
               PlyFormat format = PlyFormat::kBinaryLittleEndian);
void write_glb(const std::filesystem::path& path, const Mesh& mesh);
void write_glb(const std::filesystem::path& path, const PointCloud& points);

}  // namespace slamcast::mc

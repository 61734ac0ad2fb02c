#include "slamcast/mc/export.h"

#include <bit>
#include <charconv>
#include <cstring>
#include <fstream>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "slamcast/core/error.h"

namespace slamcast::mc {
namespace {

static_assert(std::endian::native == std::endian::little, "the PLY and glTF writers assume a little-endian host");

// What both formats need: vertices with colours, optionally triangles.
struct Geometry {
  std::span<const Vec3f> positions;
  std::span<const Rgb8> colours;
  std::span<const uint32_t> indices;  // empty for point clouds
  bool triangles;
};

void check_geometry(const Geometry& g) {
  require(g.positions.size() == g.colours.size(), ErrorCode::kInvalidArgument,
          "export: positions and colours differ in count");
  require(g.indices.size() % 3 == 0, ErrorCode::kInvalidArgument, "export: index count is not a multiple of 3");
  require(g.positions.size() <= std::numeric_limits<uint32_t>::max(), ErrorCode::kInvalidArgument,
          "export: too many vertices");
  for (uint32_t i : g.indices) {
    require(i < g.positions.size(), ErrorCode::kInvalidArgument, "export: index out of range");
  }
}

void check_stream(const std::ostream& out) {
  if (!out) throw_error(ErrorCode::kUnavailable, "export: writing the output failed");
}

template <class T>
void put(std::string& buf, const T& value) {
  const auto* p = reinterpret_cast<const char*>(&value);
  buf.append(p, sizeof(T));
}

void append_number(std::string& s, float v) {
  char tmp[32];
  const auto r = std::to_chars(tmp, tmp + sizeof(tmp), v);
  s.append(tmp, r.ptr);
}

void append_number(std::string& s, uint64_t v) {
  char tmp[32];
  const auto r = std::to_chars(tmp, tmp + sizeof(tmp), v);
  s.append(tmp, r.ptr);
}

void write_ply(std::ostream& out, const Geometry& g, PlyFormat format) {
  check_geometry(g);
  const bool ascii = format == PlyFormat::kAscii;
  std::string header = "ply\nformat ";
  header += ascii ? "ascii 1.0\n" : "binary_little_endian 1.0\n";
  header += "comment slamcast\nelement vertex ";
  append_number(header, g.positions.size());
  header +=
      "\nproperty float x\nproperty float y\nproperty float z\n"
      "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  if (g.triangles) {
    header += "element face ";
    append_number(header, g.indices.size() / 3);
    header += "\nproperty list uchar uint vertex_indices\n";
  }
  header += "end_header\n";
  out.write(header.data(), static_cast<std::streamsize>(header.size()));

  std::string buf;
  constexpr size_t kFlush = 1 << 20;
  auto flush = [&](bool force) {
    if (force || buf.size() >= kFlush) {
      out.write(buf.data(), static_cast<std::streamsize>(buf.size()));
      buf.clear();
    }
  };
  for (size_t i = 0; i < g.positions.size(); ++i) {
    const Vec3f& p = g.positions[i];
    const Rgb8& c = g.colours[i];
    if (ascii) {
      append_number(buf, p.x);
      buf += ' ';
      append_number(buf, p.y);
      buf += ' ';
      append_number(buf, p.z);
      for (uint8_t v : {c.r, c.g, c.b}) {
        buf += ' ';
        append_number(buf, uint64_t{v});
      }
      buf += '\n';
    } else {
      put(buf, p.x);
      put(buf, p.y);
      put(buf, p.z);
      put(buf, c.r);
      put(buf, c.g);
      put(buf, c.b);
    }
    flush(false);
  }
  for (size_t t = 0; t < g.indices.size(); t += 3) {
    if (ascii) {
      buf += '3';
      for (int k = 0; k < 3; ++k) {
        buf += ' ';
        append_number(buf, uint64_t{g.indices[t + k]});
      }
      buf += '\n';
    } else {
      put(buf, uint8_t{3});
      for (int k = 0; k < 3; ++k) put(buf, g.indices[t + k]);
    }
    flush(false);
  }
  flush(true);
  check_stream(out);
}

void write_glb(std::ostream& out, const Geometry& g) {
  check_geometry(g);
  const uint64_t n = g.positions.size();
  const uint64_t index_bytes = 4 * uint64_t{g.indices.size()};
  const uint64_t bin_bytes = 12 * n + 4 * n + (g.triangles ? index_bytes : 0);
  require(bin_bytes < (uint64_t{1} << 31), ErrorCode::kInvalidArgument, "export: mesh too large for one .glb");

  std::string json = R"({"asset":{"version":"2.0","generator":"slamcast"},"scene":0,)";
  const bool has_primitive = n > 0 && (!g.triangles || !g.indices.empty());
  if (!has_primitive) {
    json += R"("scenes":[{"nodes":[]}]})";
  } else {
    Vec3f lo = g.positions[0], hi = g.positions[0];
    for (const Vec3f& p : g.positions) {
      lo = cwise_min(lo, p);
      hi = cwise_max(hi, p);
    }
    auto vec = [](std::string& s, const Vec3f& v) {
      s += '[';
      append_number(s, v.x);
      s += ',';
      append_number(s, v.y);
      s += ',';
      append_number(s, v.z);
      s += ']';
    };
    json +=
        R"("scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":0,"COLOR_0":1})";
    json += g.triangles ? R"(,"indices":2,"mode":4}]}],)" : R"(,"mode":0}]}],)";
    json += R"("buffers":[{"byteLength":)";
    append_number(json, bin_bytes);
    json += R"(}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":)";
    append_number(json, 12 * n);
    json += R"(,"target":34962},{"buffer":0,"byteOffset":)";
    append_number(json, 12 * n);
    json += R"(,"byteLength":)";
    append_number(json, 4 * n);
    json += R"(,"target":34962})";
    if (g.triangles) {
      json += R"(,{"buffer":0,"byteOffset":)";
      append_number(json, 16 * n);
      json += R"(,"byteLength":)";
      append_number(json, index_bytes);
      json += R"(,"target":34963})";
    }
    json += R"(],"accessors":[{"bufferView":0,"componentType":5126,"count":)";
    append_number(json, n);
    json += R"(,"type":"VEC3","min":)";
    vec(json, lo);
    json += R"(,"max":)";
    vec(json, hi);
    json += R"(},{"bufferView":1,"componentType":5121,"normalized":true,"count":)";
    append_number(json, n);
    json += R"(,"type":"VEC4"})";
    if (g.triangles) {
      json += R"(,{"bufferView":2,"componentType":5125,"count":)";
      append_number(json, g.indices.size());
      json += R"(,"type":"SCALAR"})";
    }
    json += "]}";
  }
  while (json.size() % 4 != 0) json += ' ';

  std::string bin;
  if (has_primitive) {
    bin.reserve(bin_bytes);
    for (const Vec3f& p : g.positions) {
      put(bin, p.x);
      put(bin, p.y);
      put(bin, p.z);
    }
    for (const Rgb8& c : g.colours) {
      put(bin, c.r);
      put(bin, c.g);
      put(bin, c.b);
      put(bin, uint8_t{255});
    }
    if (g.triangles) {
      bin.append(reinterpret_cast<const char*>(g.indices.data()), g.indices.size() * sizeof(uint32_t));
    }
  }

  std::string head;
  const uint32_t total = static_cast<uint32_t>(12 + 8 + json.size() + (bin.empty() ? 0 : 8 + bin.size()));
  put(head, uint32_t{0x46546C67});  // "glTF"
  put(head, uint32_t{2});
  put(head, total);
  put(head, static_cast<uint32_t>(json.size()));
  put(head, uint32_t{0x4E4F534A});  // "JSON"
  out.write(head.data(), static_cast<std::streamsize>(head.size()));
  out.write(json.data(), static_cast<std::streamsize>(json.size()));
  if (!bin.empty()) {
    std::string chunk;
    put(chunk, static_cast<uint32_t>(bin.size()));
    put(chunk, uint32_t{0x004E4942});  // "BIN\0"
    out.write(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    out.write(bin.data(), static_cast<std::streamsize>(bin.size()));
  }
  check_stream(out);
}

Geometry geometry(const Mesh& m) { return {m.positions, m.colours, m.indices, true}; }
Geometry geometry(const PointCloud& p) { return {p.positions, p.colours, {}, false}; }

template <class Writer>
void write_file(const std::filesystem::path& path, Writer&& writer) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw_error(ErrorCode::kInvalidArgument, "export: cannot create " + path.string());
  writer(out);
  out.close();
  if (!out) throw_error(ErrorCode::kUnavailable, "export: writing " + path.string() + " failed");
}

}  // namespace

void write_ply(std::ostream& out, const Mesh& mesh, PlyFormat format) { write_ply(out, geometry(mesh), format); }
void write_ply(std::ostream& out, const PointCloud& points, PlyFormat format) {
  write_ply(out, geometry(points), format);
}
void write_glb(std::ostream& out, const Mesh& mesh) { write_glb(out, geometry(mesh)); }
void write_glb(std::ostream& out, const PointCloud& points) { write_glb(out, geometry(points)); }

void write_ply(const std::filesystem::path& path, const Mesh& mesh, PlyFormat format) {
  write_file(path, [&](std::ostream& o) { write_ply(o, geometry(mesh), format); });
}
void write_ply(const std::filesystem::path& path, const PointCloud& points, PlyFormat format) {
  write_file(path, [&](std::ostream& o) { write_ply(o, geometry(points), format); });
}
void write_glb(const std::filesystem::path& path, const Mesh& mesh) {
  write_file(path, [&](std::ostream& o) { write_glb(o, geometry(mesh)); });
}
void write_glb(const std::filesystem::path& path, const PointCloud& points) {
  write_file(path, [&](std::ostream& o) { write_glb(o, geometry(points)); });
}

}  // namespace slamcast::mc

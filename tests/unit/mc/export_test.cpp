#include "slamcast/mc/export.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "slamcast/core/error.h"
#include "slamcast/mc/convert.h"
#include "test_blocks.h"

namespace slamcast::mc {
namespace {

Mesh test_mesh() {
  SdfScene scene;
  scene.add_sphere({0.0f, 0.0f, 0.0f}, 0.03f, {200, 10, 90});
  SdfSampling s;
  s.voxel_size = 0.005f;
  s.min = {-0.05f, -0.05f, -0.05f};
  s.max = {0.05f, 0.05f, 0.05f};
  return test::mesh_all_blocks(sample_sdf_blocks(scene, s), s.voxel_size);
}

// A PLY reader for exactly the layout the writer documents.
struct PlyData {
  std::string format;
  size_t vertices = 0, faces = 0;
  bool has_faces = false;
  std::vector<Vec3f> positions;
  std::vector<Rgb8> colours;
  std::vector<uint32_t> indices;
};

PlyData read_ply(const std::string& bytes) {
  PlyData d;
  const size_t end = bytes.find("end_header\n");
  EXPECT_NE(end, std::string::npos);
  std::istringstream header(bytes.substr(0, end));
  std::string line;
  std::vector<std::string> props;
  while (std::getline(header, line)) {
    std::istringstream l(line);
    std::string word;
    l >> word;
    if (word == "format") l >> d.format;
    if (word == "element") {
      std::string name;
      size_t n;
      l >> name >> n;
      (name == "vertex" ? d.vertices : d.faces) = n;
      d.has_faces |= name == "face";
    }
    if (word == "property") props.push_back(line);
  }
  const std::vector<std::string> want_props = {"property float x",   "property float y",     "property float z",
                                               "property uchar red", "property uchar green", "property uchar blue"};
  for (size_t i = 0; i < want_props.size(); ++i) EXPECT_EQ(props.at(i), want_props[i]);
  if (d.has_faces) {
    EXPECT_EQ(props.at(6), "property list uchar uint vertex_indices");
  }
  const char* p = bytes.data() + end + std::strlen("end_header\n");
  const char* stop = bytes.data() + bytes.size();
  if (d.format == "binary_little_endian") {
    for (size_t i = 0; i < d.vertices; ++i) {
      Vec3f v;
      std::memcpy(&v, p, 12);
      d.positions.push_back(v);
      d.colours.push_back(Rgb8{uint8_t(p[12]), uint8_t(p[13]), uint8_t(p[14])});
      p += 15;
    }
    for (size_t f = 0; f < d.faces; ++f) {
      EXPECT_EQ(p[0], 3);
      uint32_t idx[3];
      std::memcpy(idx, p + 1, 12);
      d.indices.insert(d.indices.end(), idx, idx + 3);
      p += 13;
    }
    EXPECT_EQ(p, stop);
  } else {
    std::istringstream body(std::string(p, stop));
    for (size_t i = 0; i < d.vertices; ++i) {
      Vec3f v;
      int r, g, b;
      body >> v.x >> v.y >> v.z >> r >> g >> b;
      d.positions.push_back(v);
      d.colours.push_back(Rgb8{uint8_t(r), uint8_t(g), uint8_t(b)});
    }
    for (size_t f = 0; f < d.faces; ++f) {
      int n;
      uint32_t a, b, c;
      body >> n >> a >> b >> c;
      EXPECT_EQ(n, 3);
      d.indices.insert(d.indices.end(), {a, b, c});
    }
    std::string rest;
    body >> rest;
    EXPECT_TRUE(rest.empty());
  }
  return d;
}

TEST(Export, PlyRoundTripsInBothFormats) {
  const Mesh mesh = test_mesh();
  ASSERT_GT(mesh.triangle_count(), 100u);
  for (PlyFormat format : {PlyFormat::kBinaryLittleEndian, PlyFormat::kAscii}) {
    std::ostringstream out;
    write_ply(out, mesh, format);
    const PlyData d = read_ply(out.str());
    EXPECT_EQ(d.format, format == PlyFormat::kAscii ? "ascii" : "binary_little_endian");
    EXPECT_EQ(d.positions, mesh.positions);  // shortest round-trip text keeps floats exact
    EXPECT_EQ(d.colours, mesh.colours);
    EXPECT_EQ(d.indices, mesh.indices);
  }
}

TEST(Export, PlyPointClouds) {
  PointCloud points;
  points.positions = {{1, 2, 3}, {-0.5f, 1e-7f, 4}};
  points.colours = {{1, 2, 3}, {255, 0, 7}};
  for (PlyFormat format : {PlyFormat::kBinaryLittleEndian, PlyFormat::kAscii}) {
    std::ostringstream out;
    write_ply(out, points, format);
    const PlyData d = read_ply(out.str());
    EXPECT_FALSE(d.has_faces);
    EXPECT_EQ(d.positions, points.positions);
    EXPECT_EQ(d.colours, points.colours);
  }
}

template <class T>
T read_le(const std::string& s, size_t offset) {
  T v;
  std::memcpy(&v, s.data() + offset, sizeof(T));
  return v;
}

// Parses a .glb the way a loader does and checks the structure against the glTF 2.0 rules
// the writer relies on. Returns the JSON and the BIN chunk.
std::pair<nlohmann::json, std::string> parse_glb(const std::string& glb) {
  EXPECT_GE(glb.size(), 20u);
  EXPECT_EQ(read_le<uint32_t>(glb, 0), 0x46546C67u);  // magic "glTF"
  EXPECT_EQ(read_le<uint32_t>(glb, 4), 2u);           // version
  EXPECT_EQ(read_le<uint32_t>(glb, 8), glb.size());   // total length
  const uint32_t json_length = read_le<uint32_t>(glb, 12);
  EXPECT_EQ(read_le<uint32_t>(glb, 16), 0x4E4F534Au);  // "JSON"
  EXPECT_EQ(json_length % 4, 0u);
  const nlohmann::json json = nlohmann::json::parse(glb.substr(20, json_length));
  std::string bin;
  const size_t bin_header = 20 + json_length;
  if (bin_header < glb.size()) {
    const uint32_t bin_length = read_le<uint32_t>(glb, bin_header);
    EXPECT_EQ(read_le<uint32_t>(glb, bin_header + 4), 0x004E4942u);  // "BIN\0"
    EXPECT_EQ(bin_length % 4, 0u);
    EXPECT_EQ(bin_header + 8 + bin_length, glb.size());
    bin = glb.substr(bin_header + 8, bin_length);
  }
  EXPECT_EQ(json["asset"]["version"], "2.0");
  return {json, bin};
}

// Reads accessor `a` as floats (positions), checking its view and bounds.
void check_accessor_in_buffer(const nlohmann::json& json, const std::string& bin, int a, size_t element_bytes) {
  const auto& acc = json["accessors"][a];
  const auto& view = json["bufferViews"][acc["bufferView"].get<int>()];
  EXPECT_EQ(view["buffer"], 0);
  const size_t offset = view["byteOffset"].get<size_t>() + acc.value("byteOffset", size_t{0});
  EXPECT_EQ(offset % 4, 0u);
  EXPECT_LE(offset + acc["count"].get<size_t>() * element_bytes,
            view["byteOffset"].get<size_t>() + view["byteLength"].get<size_t>());
  EXPECT_LE(view["byteOffset"].get<size_t>() + view["byteLength"].get<size_t>(), bin.size());
  EXPECT_EQ(json["buffers"][0]["byteLength"].get<size_t>(), bin.size());
}

TEST(Export, GlbHasTheChunkLayoutAndAccessorsOfGltf2) {
  const Mesh mesh = test_mesh();
  std::ostringstream out;
  write_glb(out, mesh);
  const auto [json, bin] = parse_glb(out.str());

  const auto& prim = json["meshes"][0]["primitives"][0];
  EXPECT_EQ(prim["mode"], 4);
  const int pos = prim["attributes"]["POSITION"], col = prim["attributes"]["COLOR_0"], idx = prim["indices"];
  const auto& acc = json["accessors"];
  EXPECT_EQ(acc[pos]["count"], mesh.vertex_count());
  EXPECT_EQ(acc[pos]["type"], "VEC3");
  EXPECT_EQ(acc[pos]["componentType"], 5126);
  EXPECT_EQ(acc[col]["count"], mesh.vertex_count());
  EXPECT_EQ(acc[col]["type"], "VEC4");
  EXPECT_EQ(acc[col]["componentType"], 5121);
  EXPECT_EQ(acc[col]["normalized"], true);
  EXPECT_EQ(acc[idx]["count"], mesh.indices.size());
  EXPECT_EQ(acc[idx]["componentType"], 5125);
  check_accessor_in_buffer(json, bin, pos, 12);
  check_accessor_in_buffer(json, bin, col, 4);
  check_accessor_in_buffer(json, bin, idx, 4);
  EXPECT_EQ(json["bufferViews"][acc[pos]["bufferView"].get<int>()]["target"], 34962);
  EXPECT_EQ(json["bufferViews"][acc[idx]["bufferView"].get<int>()]["target"], 34963);
  EXPECT_EQ(json["nodes"][0]["mesh"], 0);
  EXPECT_EQ(json["scenes"][json["scene"].get<int>()]["nodes"][0], 0);

  // Decode the buffer: positions within the accessor's min/max (which are tight), colours and
  // indices as written.
  auto view_offset = [&](int a) {
    return json["bufferViews"][acc[a]["bufferView"].get<int>()]["byteOffset"].get<size_t>();
  };
  Vec3f lo{1e30f, 1e30f, 1e30f}, hi{-1e30f, -1e30f, -1e30f};
  for (size_t i = 0; i < mesh.vertex_count(); ++i) {
    const Vec3f p = read_le<Vec3f>(bin, view_offset(pos) + 12 * i);
    ASSERT_EQ(p, mesh.positions[i]);
    lo = cwise_min(lo, p);
    hi = cwise_max(hi, p);
    const size_t c = view_offset(col) + 4 * i;
    EXPECT_EQ((Rgb8{uint8_t(bin[c]), uint8_t(bin[c + 1]), uint8_t(bin[c + 2])}), mesh.colours[i]);
    EXPECT_EQ(uint8_t(bin[c + 3]), 255);
  }
  EXPECT_EQ(acc[pos]["min"][0].get<float>(), lo.x);
  EXPECT_EQ(acc[pos]["min"][1].get<float>(), lo.y);
  EXPECT_EQ(acc[pos]["min"][2].get<float>(), lo.z);
  EXPECT_EQ(acc[pos]["max"][0].get<float>(), hi.x);
  EXPECT_EQ(acc[pos]["max"][1].get<float>(), hi.y);
  EXPECT_EQ(acc[pos]["max"][2].get<float>(), hi.z);
  for (size_t i = 0; i < mesh.indices.size(); ++i) {
    const uint32_t v = read_le<uint32_t>(bin, view_offset(idx) + 4 * i);
    ASSERT_EQ(v, mesh.indices[i]);
    ASSERT_LT(v, mesh.vertex_count());
  }
}

TEST(Export, GlbPointsAndEmptyGeometry) {
  PointCloud points;
  points.positions = {{1, 2, 3}, {4, 5, 6}, {0, -1, 2}};
  points.colours = {{1, 2, 3}, {4, 5, 6}, {7, 8, 9}};
  std::ostringstream out;
  write_glb(out, points);
  const auto [json, bin] = parse_glb(out.str());
  const auto& prim = json["meshes"][0]["primitives"][0];
  EXPECT_EQ(prim["mode"], 0);
  EXPECT_FALSE(prim.contains("indices"));
  EXPECT_EQ(json["accessors"][prim["attributes"]["POSITION"].get<int>()]["count"], 3);
  EXPECT_EQ(json["accessors"][prim["attributes"]["POSITION"].get<int>()]["min"][1], -1.0);

  std::ostringstream empty;
  write_glb(empty, Mesh{});
  const auto [ej, ebin] = parse_glb(empty.str());
  EXPECT_TRUE(ebin.empty());
  EXPECT_TRUE(ej["scenes"][0]["nodes"].empty());
  EXPECT_FALSE(ej.contains("accessors"));
}

TEST(Export, RejectsInconsistentGeometryAndUnwritablePaths) {
  Mesh bad;
  bad.positions = {{0, 0, 0}};
  bad.colours = {{0, 0, 0}};
  bad.indices = {0, 0, 1};
  std::ostringstream out;
  EXPECT_THROW(write_ply(out, bad), Error);
  EXPECT_THROW(write_glb(out, bad), Error);
  bad.indices = {0, 0};
  EXPECT_THROW(write_glb(out, bad), Error);
  bad.indices.clear();
  bad.colours.clear();
  EXPECT_THROW(write_ply(out, bad), Error);

  try {
    write_glb(std::filesystem::path("/nonexistent-dir/x.glb"), test_mesh());
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
  }
  const auto path = std::filesystem::temp_directory_path() / "slamcast_export_test.ply";
  write_ply(path, test_mesh(), PlyFormat::kAscii);
  EXPECT_GT(std::filesystem::file_size(path), 1000u);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace slamcast::mc

#pragma once
// A packed sequence of RGB-D frames for machines without image decoders: one
// zstd frame holding a header and, per frame, the 4x4 pose, the depth in
// millimetres (uint16, 0 = invalid) and the colour subsampled by `color_step` in
// each direction (RGB8); readers replicate each colour sample over its
// color_step x color_step pixels. Little-endian.
//
//   magic "SCFP", u32 version 1, u32 frames, u32 width, u32 height, u32 color_step,
//   f32 fx fy cx cy, then per frame: f64 timestamp, f32 pose[12] (3x4 row-major),
//   u16 depth[width*height], u8 rgb[(width/step)*(height/step)*3]

#include <zstd.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "slamcast/dataset/frame.h"

namespace slamcast::fusion::bench {

namespace pack_detail {
template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <class T>
T get(const std::string& in, size_t& at) {
  if (at + sizeof(T) > in.size()) throw std::runtime_error("frame pack: truncated");
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  at += sizeof(T);
  return v;
}
}  // namespace pack_detail

inline void write_frame_pack(const std::filesystem::path& file, const std::vector<dataset::Frame>& frames,
                             uint32_t color_step, int level = 19) {
  using pack_detail::put;
  if (frames.empty()) throw std::runtime_error("frame pack: no frames");
  const Intrinsics k = frames[0].intrinsics;
  std::string raw = "SCFP";
  put<uint32_t>(raw, 1);
  put<uint32_t>(raw, static_cast<uint32_t>(frames.size()));
  put<uint32_t>(raw, static_cast<uint32_t>(k.width));
  put<uint32_t>(raw, static_cast<uint32_t>(k.height));
  put<uint32_t>(raw, color_step);
  for (float v : {k.fx, k.fy, k.cx, k.cy}) put<float>(raw, v);
  for (const dataset::Frame& f : frames) {
    if (!(f.intrinsics == k) || !f.ground_truth || !f.has_color()) {
      throw std::runtime_error("frame pack: frames need one size, poses and colour");
    }
    put<double>(raw, f.timestamp);
    const Pose& p = *f.ground_truth;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) put<float>(raw, p.rotation(r, c));
      put<float>(raw, r == 0 ? p.translation.x : r == 1 ? p.translation.y : p.translation.z);
    }
    for (float d : f.depth.pixels()) {
      const float mm = d * 1000.0f + 0.5f;
      put<uint16_t>(raw, d > 0.0f && mm < 65535.0f ? static_cast<uint16_t>(mm) : uint16_t{0});
    }
    for (int y = 0; y + static_cast<int>(color_step) <= k.height; y += static_cast<int>(color_step)) {
      for (int x = 0; x + static_cast<int>(color_step) <= k.width; x += static_cast<int>(color_step)) {
        const Rgb8 c = f.color(x, y);
        raw.push_back(static_cast<char>(c.r));
        raw.push_back(static_cast<char>(c.g));
        raw.push_back(static_cast<char>(c.b));
      }
    }
  }
  std::string packed(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress(packed.data(), packed.size(), raw.data(), raw.size(), level);
  if (ZSTD_isError(n)) throw std::runtime_error(std::string("frame pack: ") + ZSTD_getErrorName(n));
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out.write(packed.data(), static_cast<std::streamsize>(n));
  if (!out) throw std::runtime_error("frame pack: cannot write " + file.string());
}

inline std::vector<dataset::Frame> read_frame_pack(const std::filesystem::path& file) {
  using pack_detail::get;
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error("frame pack: cannot open " + file.string());
  const std::string packed((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const unsigned long long size = ZSTD_getFrameContentSize(packed.data(), packed.size());
  if (size == ZSTD_CONTENTSIZE_ERROR || size == ZSTD_CONTENTSIZE_UNKNOWN) {
    throw std::runtime_error("frame pack: not a zstd frame with a content size");
  }
  std::string raw(size, '\0');
  const size_t n = ZSTD_decompress(raw.data(), raw.size(), packed.data(), packed.size());
  if (ZSTD_isError(n) || n != size) throw std::runtime_error("frame pack: corrupt " + file.string());
  size_t at = 0;
  if (raw.compare(0, 4, "SCFP") != 0) throw std::runtime_error("frame pack: bad magic");
  at = 4;
  if (get<uint32_t>(raw, at) != 1) throw std::runtime_error("frame pack: unknown version");
  const uint32_t count = get<uint32_t>(raw, at);
  Intrinsics k;
  k.width = static_cast<int32_t>(get<uint32_t>(raw, at));
  k.height = static_cast<int32_t>(get<uint32_t>(raw, at));
  const int step = static_cast<int>(get<uint32_t>(raw, at));
  k.fx = get<float>(raw, at);
  k.fy = get<float>(raw, at);
  k.cx = get<float>(raw, at);
  k.cy = get<float>(raw, at);
  if (!k.valid() || step <= 0 || k.width % step || k.height % step) throw std::runtime_error("frame pack: bad header");
  std::vector<dataset::Frame> frames(count);
  for (uint32_t i = 0; i < count; ++i) {
    dataset::Frame& f = frames[i];
    f.index = i;
    f.intrinsics = k;
    f.timestamp = get<double>(raw, at);
    Pose p;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) p.rotation(r, c) = get<float>(raw, at);
      (r == 0 ? p.translation.x : r == 1 ? p.translation.y : p.translation.z) = get<float>(raw, at);
    }
    f.ground_truth = p;
    f.depth.resize(k.width, k.height);
    for (float& d : f.depth.pixels()) d = static_cast<float>(get<uint16_t>(raw, at)) * 0.001f;
    f.color.resize(k.width, k.height);
    for (int y = 0; y < k.height; y += step) {
      for (int x = 0; x < k.width; x += step) {
        Rgb8 c;
        c.r = get<uint8_t>(raw, at);
        c.g = get<uint8_t>(raw, at);
        c.b = get<uint8_t>(raw, at);
        for (int dy = 0; dy < step; ++dy) {
          for (int dx = 0; dx < step; ++dx) f.color(x + dx, y + dy) = c;
        }
      }
    }
  }
  return frames;
}

}  // namespace slamcast::fusion::bench

#pragma once
// Voxel block coordinates and their 64-bit packed key.

#include <cstdint>
#include <functional>

#include "slamcast/core/hd.h"

namespace slamcast {

// Integer coordinates of a voxel block (in units of blocks).
struct BlockCoord {
  int32_t x = 0;
  int32_t y = 0;
  int32_t z = 0;

  SLAMCAST_HD friend constexpr bool operator==(const BlockCoord& a, const BlockCoord& b) {
    return a.x == b.x && a.y == b.y && a.z == b.z;
  }
  SLAMCAST_HD friend constexpr BlockCoord operator+(const BlockCoord& a, const BlockCoord& b) {
    return {a.x + b.x, a.y + b.y, a.z + b.z};
  }
  SLAMCAST_HD friend constexpr BlockCoord operator-(const BlockCoord& a, const BlockCoord& b) {
    return {a.x - b.x, a.y - b.y, a.z - b.z};
  }
};

// Three signed 21-bit block coordinates packed into 63 bits (x in bits 0-20,
// y in 21-41, z in 42-62). Bit 63 is never set by a valid key, so
// BlockKey::invalid() can serve as a sentinel.
class BlockKey {
 public:
  static constexpr int kBits = 21;
  static constexpr int32_t kMinCoord = -(1 << (kBits - 1));
  static constexpr int32_t kMaxCoord = (1 << (kBits - 1)) - 1;
  static constexpr uint64_t kCoordMask = (uint64_t{1} << kBits) - 1;

  constexpr BlockKey() = default;
  SLAMCAST_HD constexpr explicit BlockKey(uint64_t packed) : packed_(packed) {}
  SLAMCAST_HD constexpr BlockKey(int32_t x, int32_t y, int32_t z)
      : packed_((static_cast<uint64_t>(static_cast<uint32_t>(x)) & kCoordMask) |
                ((static_cast<uint64_t>(static_cast<uint32_t>(y)) & kCoordMask) << kBits) |
                ((static_cast<uint64_t>(static_cast<uint32_t>(z)) & kCoordMask) << (2 * kBits))) {}
  SLAMCAST_HD constexpr explicit BlockKey(BlockCoord c) : BlockKey(c.x, c.y, c.z) {}

  SLAMCAST_HD static constexpr BlockKey invalid() { return BlockKey(~uint64_t{0}); }
  // Whether coordinates fit the 21-bit range (callers check before packing).
  SLAMCAST_HD static constexpr bool in_range(int32_t x, int32_t y, int32_t z) {
    return x >= kMinCoord && x <= kMaxCoord && y >= kMinCoord && y <= kMaxCoord && z >= kMinCoord &&
           z <= kMaxCoord;
  }
  SLAMCAST_HD constexpr bool valid() const { return (packed_ >> 63) == 0; }

  SLAMCAST_HD constexpr uint64_t packed() const { return packed_; }
  SLAMCAST_HD constexpr int32_t x() const { return unpack(packed_); }
  SLAMCAST_HD constexpr int32_t y() const { return unpack(packed_ >> kBits); }
  SLAMCAST_HD constexpr int32_t z() const { return unpack(packed_ >> (2 * kBits)); }
  SLAMCAST_HD constexpr BlockCoord coord() const { return {x(), y(), z()}; }

  SLAMCAST_HD friend constexpr bool operator==(BlockKey a, BlockKey b) { return a.packed_ == b.packed_; }
  SLAMCAST_HD friend constexpr bool operator!=(BlockKey a, BlockKey b) { return a.packed_ != b.packed_; }
  SLAMCAST_HD friend constexpr bool operator<(BlockKey a, BlockKey b) { return a.packed_ < b.packed_; }

 private:
  // Sign-extends the low 21 bits.
  SLAMCAST_HD static constexpr int32_t unpack(uint64_t bits) {
    const uint32_t v = static_cast<uint32_t>(bits & kCoordMask);
    return static_cast<int32_t>(v << (32 - kBits)) >> (32 - kBits);
  }

  uint64_t packed_ = 0;
};

static_assert(sizeof(BlockKey) == 8);

}  // namespace slamcast

template <>
struct std::hash<slamcast::BlockKey> {
  size_t operator()(slamcast::BlockKey k) const noexcept { return std::hash<uint64_t>{}(k.packed()); }
};

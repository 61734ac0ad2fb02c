#include "slamcast/codec/mc_compact.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <sstream>

#include "range_coder.h"
#include "slamcast/core/error.h"
#include "slamcast/core/hd.h"

namespace slamcast::codec {
namespace {

using detail::kProbHalf;
using detail::kSymbolTotal;

// ---------------------------------------------------------------------------------------------
// Model layout. Binary slots (adaptive, for the geometry):
constexpr int kCellContexts = 8;        // occupancy of the -x, -y, -z neighbour cells
constexpr int kOccupancyContexts = 24;  // known corners (3) x occupied face neighbours (4) x cell has one (2)
constexpr int kCornerContexts = 27;     // state of the corner's three cube-edge neighbours

constexpr int kSlotMode = 0;
constexpr int kSlotImplied = kSlotMode + 1;
constexpr int kSlotCells = kSlotImplied + 1;
constexpr int kSlotOccupancy = kSlotCells + kCellContexts;
constexpr int kSlotCorners = kSlotOccupancy + kOccupancyContexts;
constexpr int kSlotCount = kSlotCorners + kCornerContexts;

// Colour residual symbols (static distributions): 0, or a magnitude class and a sign.
// Classes 0-3 are the magnitudes 1-4; from class 4 on each octave of magnitudes is split in
// two classes whose offsets follow as uniform extra bits.
constexpr int kMagnitudeClasses = 16;
constexpr int kSymbols = 1 + 2 * kMagnitudeClasses;
constexpr int kLumaTables = 7;              // neighbour spread (5 buckets), one neighbour, none
constexpr int kCoTables = kLumaTables * 4;  // x luma residual size (4 buckets)
constexpr int kCgTables = 4 * 4;            // luma residual size x Co residual size
constexpr int kTableLuma = 0;
constexpr int kTableCo = kTableLuma + kLumaTables;
constexpr int kTableCg = kTableCo + kCoTables;
constexpr int kTables = kTableCg + kCgTables;

struct MagnitudeClass {
  int base;  // smallest magnitude
  int bits;  // extra bits
};

constexpr std::array<MagnitudeClass, kMagnitudeClasses> make_classes() {
  std::array<MagnitudeClass, kMagnitudeClasses> c{};
  for (int i = 0; i < 4; ++i) c[i] = {i + 1, 0};
  for (int i = 4; i < kMagnitudeClasses; ++i) {
    const int k = i / 2, half = i & 1;
    c[i] = {((2 + half) << (k - 1)) + 1, k - 1};
  }
  return c;
}
constexpr std::array<MagnitudeClass, kMagnitudeClasses> kClasses = make_classes();
static_assert(kClasses[15].base + (1 << kClasses[15].bits) - 1 == 256);

int magnitude_class(int m) {
  if (m <= 4) return m - 1;
  const int v = m - 1;
  const int k = 31 - __builtin_clz(static_cast<unsigned>(v));
  return 2 * k + ((v >> (k - 1)) & 1);
}

// Residual size buckets: 0 | 1-2 | 3-5 | 6 and more.
SLAMCAST_FORCEINLINE int size_bucket(int r) {
  const unsigned a = static_cast<unsigned>(r < 0 ? -r : r);
  return (a >= 1) + (a >= 3) + (a >= 6);
}

// Spread of the neighbours' luma: 0 | 1-2 | 3-5 | 6-11 | 12 and more.
SLAMCAST_FORCEINLINE int spread_bucket(int spread) {
  return (spread >= 1) + (spread >= 3) + (spread >= 6) + (spread >= 12);
}

#include "compact_priors.inc"  // kCompactPriorSlots, kCompactPriors, kCompactColourTables, kCompactColourFreqs

// A static symbol distribution with a coarse lookup from the decoder's target value.
struct SymbolTable {
  static constexpr int kLookupShift = 6;
  std::array<uint16_t, kSymbols + 1> cdf{};
  std::array<uint8_t, (kSymbolTotal >> kLookupShift)> first{};  // first symbol of each slice

  void set(const uint16_t* freqs) {
    cdf[0] = 0;
    for (int s = 0; s < kSymbols; ++s) cdf[s + 1] = static_cast<uint16_t>(cdf[s] + freqs[s]);
    int s = 0;
    for (size_t slice = 0; slice < first.size(); ++slice) {
      const uint32_t v = static_cast<uint32_t>(slice << kLookupShift);
      while (s + 1 < kSymbols && cdf[s + 1] <= v) ++s;
      first[slice] = static_cast<uint8_t>(s);
    }
  }

  // Symbols with a probability above 1/512 own whole slices, so one step usually suffices;
  // cdf[kSymbols] = kSymbolTotal ends every scan.
  int find(uint32_t v) const {
    int s = first[v >> kLookupShift];
    s += cdf[s + 1] <= v;
    while (cdf[s + 1] <= v) ++s;
    return s;
  }
};

// A residual distribution for untrained builds: 0 and small magnitudes most likely.
std::array<uint16_t, kSymbols> generic_freqs() {
  std::array<double, kSymbols> w{};
  w[0] = 4.0;
  for (int c = 0; c < kMagnitudeClasses; ++c) w[1 + 2 * c] = w[2 + 2 * c] = 8.0 * std::pow(0.6, c + 1);
  double sum = 0;
  for (double v : w) sum += v;
  std::array<uint16_t, kSymbols> f{};
  uint32_t total = 0;
  for (int s = 0; s < kSymbols; ++s) {
    f[s] = static_cast<uint16_t>(std::max(1.0, std::floor(w[s] / sum * (kSymbolTotal - kSymbols))));
    total += f[s];
  }
  f[0] = static_cast<uint16_t>(f[0] + (kSymbolTotal - total));
  return f;
}

// Whether colour table t of the shipped priors exists and sums to the coder's total.
bool trained_table_valid(int t) {
  if (t >= kCompactColourTables) return false;
  uint32_t sum = 0;
  for (int s = 0; s < kSymbols; ++s) {
    if (kCompactColourFreqs[t * kSymbols + s] == 0) return false;
    sum += kCompactColourFreqs[t * kSymbols + s];
  }
  return sum == kSymbolTotal;
}

struct Model {
  std::array<uint16_t, kSlotCount> p;
  std::array<SymbolTable, kTables> tables;
  Model() {
    for (int i = 0; i < kSlotCount; ++i) p[i] = i < kCompactPriorSlots ? kCompactPriors[i] : kProbHalf;
    const auto generic = generic_freqs();
    for (int t = 0; t < kTables; ++t) {
      tables[t].set(trained_table_valid(t) ? &kCompactColourFreqs[t * kSymbols] : generic.data());
    }
  }
};

const Model& model() {
  static const Model m;
  return m;
}

// ---------------------------------------------------------------------------------------------
// Geometry helpers. Voxels live in a grid padded by one voxel on each side (so neighbour reads
// need no bounds checks); corners in the 9x9x9 lattice.
constexpr int kPad = 10;
constexpr int padded(int x, int y, int z) { return (x + 1) + kPad * (y + 1) + kPad * kPad * (z + 1); }
// The corners that share a cube edge with corner i (differ along x, y, z).
constexpr int kCornerNeighbours[8][3] = {{1, 3, 4}, {0, 2, 5}, {3, 1, 6}, {2, 0, 7},
                                         {5, 7, 0}, {4, 6, 1}, {7, 5, 2}, {6, 4, 3}};

// The eight corner bits of cube x from the four corner rows (dy + 2 * dz), in case bit order.
// Rows may carry a second lattice in bits 16-24 (inside signs beside known flags); its mask
// comes out in bits 16-23.
SLAMCAST_FORCEINLINE unsigned cube_corners(const uint32_t rows[4], int x) {
  constexpr uint32_t k1 = 0x00010001u, k2 = 0x00020002u;
  const uint32_t r00 = rows[0] >> x, r10 = rows[1] >> x, r01 = rows[2] >> x, r11 = rows[3] >> x;
  return (r00 & (k1 | k2)) | ((r10 & k2) << 1) | ((r10 & k1) << 3) | ((r01 & k1) << 4) | ((r01 & k2) << 4) |
         ((r11 & k2) << 5) | ((r11 & k1) << 7);
}

// Corner contexts: the states (unknown, outside, inside) of corner i's three cube-edge
// neighbours as 0..26, looked up from their known and inside bits.
struct CornerContexts {
  uint8_t pack[8][256];  // [i][mask]: the mask bits of i's neighbours n0, n1, n2 as bits 0-2
  uint8_t context[64];   // [known bits | inside bits << 3]
  CornerContexts() {
    for (int i = 0; i < 8; ++i) {
      for (int m = 0; m < 256; ++m) {
        int v = 0;
        for (int k = 0; k < 3; ++k) v |= ((m >> kCornerNeighbours[i][k]) & 1) << k;
        pack[i][m] = static_cast<uint8_t>(v);
      }
    }
    for (int v = 0; v < 64; ++v) {
      int ctx = 0;
      for (int k = 2; k >= 0; --k) {
        const int known = (v >> k) & 1, inside = (v >> (3 + k)) & 1;
        ctx = 3 * ctx + known * (1 + inside);
      }
      context[v] = static_cast<uint8_t>(ctx);
    }
  }
};
const CornerContexts kCornerContextTable{};

// Causal neighbours of a voxel (already coded in scan order), by distance; kSlice steps z.
constexpr int kSlice = kPad * kPad;
constexpr std::array<int, 3> kFaceNeighbours = {-1, -kPad, -kSlice};
constexpr std::array<int, 6> kEdgeNeighbours = {-1 - kPad, 1 - kPad, -1 - kSlice, 1 - kSlice, -kPad - kSlice,
                                                kPad - kSlice};
constexpr std::array<int, 4> kCornerNeighbourVoxels = {-1 - kPad - kSlice, 1 - kPad - kSlice, -1 + kPad - kSlice,
                                                       1 + kPad - kSlice};

// 2^16 / n rounded, for the neighbour means (n <= 13).
constexpr std::array<uint32_t, 14> kReciprocal = {0,    65536, 32768, 21845, 16384, 13107, 10923,
                                                  9362, 8192,  7282,  6554,  5958,  5461,  5041};

// What the encoder knows about the block.
struct Truth {
  uint8_t cell[64];
  uint8_t occupied[kBlockVoxels];
  uint8_t mc_case[kBlockVoxels];
  uint8_t implied;
  int16_t luma[kBlockVoxels], co[kBlockVoxels], cg[kBlockVoxels];  // chroma offset by 256
};

// What encoder and decoder both know so far.
struct State {
  uint64_t cells;  // bit ci: cell ci (x + 4y + 16z) is occupied
  uint8_t occupied[kPad * kPad * kPad];
  // Corner lattice as bit rows along x: [z][y] bit x known, bit 16 + x inside.
  uint32_t corners[9][9];
  int16_t luma[kPad * kPad * kPad], co[kPad * kPad * kPad], cg[kPad * kPad * kPad];
  struct Surface {
    uint16_t voxel;
    uint16_t padded;
    uint8_t mc_case;
  };
  Surface surface[kBlockVoxels];  // occupied voxels in scan order
  int surface_count = 0;

  void reset() {
    std::memset(occupied, 0, sizeof(occupied));
    std::memset(corners, 0, sizeof(corners));
  }
};

// Sets the corners of cube x in the four corner rows: the inverse of cube_corners, for masks
// in bits 0-7 and 16-23.
SLAMCAST_FORCEINLINE void set_cube_corners(uint32_t& row0, uint32_t& row1, uint32_t& row2, uint32_t& row3, int x,
                                           unsigned mask) {
  constexpr uint32_t k1 = 0x00010001u, k2 = 0x00020002u;
  row0 |= (mask & (k1 | k2)) << x;
  row1 |= (((mask >> 3) & k1) | ((mask >> 1) & k2)) << x;
  row2 |= (((mask >> 4) & k1) | ((mask >> 4) & k2)) << x;
  row3 |= (((mask >> 7) & k1) | ((mask >> 5) & k2)) << x;
}

// Returns false when the block breaks the MC block conventions or its cases disagree on a
// shared corner (then it is stored verbatim).
bool analyse(const McBlock& block, Truth& t) {
  std::memset(t.cell, 0, sizeof(t.cell));
  // Corners of surface cubes: [z][y] bit x known, bit 16 + x inside.
  uint32_t rows[9][9] = {};
  uint8_t occupied_rows[8][8] = {};
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      uint32_t* const r[4] = {&rows[z][y], &rows[z][y + 1], &rows[z + 1][y], &rows[z + 1][y + 1]};
      for (int x = 0; x < kBlockSide; ++x) {
        const int v = voxel_index(x, y, z);
        const McVoxel& m = block.voxels[v];
        t.occupied[v] = m.mc_case != 0;
        t.mc_case[v] = m.mc_case;
        if (m.mc_case == 0) {
          if (m.r != 0 || m.g != 0 || m.b != 0) return false;
          continue;
        }
        if (m.mc_case == 255) return false;
        occupied_rows[z][y] |= static_cast<uint8_t>(1u << x);
        t.cell[(x >> 1) + 4 * (y >> 1) + 16 * (z >> 1)] = 1;
        const uint32_t current[4] = {*r[0], *r[1], *r[2], *r[3]};
        const unsigned both = cube_corners(current, x);
        if ((((both >> 16) ^ m.mc_case) & both & 0xFFu) != 0) return false;
        set_cube_corners(*r[0], *r[1], *r[2], *r[3], x, 0xFFu | static_cast<unsigned>(m.mc_case) << 16);
        // YCoCg-R, lossless on integers.
        const int co = m.r - m.b;
        const int tmp = m.b + (co >> 1);
        const int cg = m.g - tmp;
        t.luma[v] = static_cast<int16_t>(tmp + (cg >> 1));
        t.co[v] = static_cast<int16_t>(co + 256);
        t.cg[v] = static_cast<int16_t>(cg + 256);
      }
    }
  }
  // Implied occupancy holds when no empty cube has disagreeing corners of surface cubes.
  t.implied = 1;
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      // Bit x: some corner of cube x is a known inside (outside) corner. Bit-parallel over x.
      uint32_t any_in = 0, any_out = 0;
      for (int dz = 0; dz < 2; ++dz) {
        for (int dy = 0; dy < 2; ++dy) {
          const uint32_t in = rows[z + dz][y + dy] >> 16;
          const uint32_t out = rows[z + dz][y + dy] & 0x1FFu & ~in;
          any_in |= in | (in >> 1);
          any_out |= out | (out >> 1);
        }
      }
      if ((any_in & any_out & ~uint32_t{occupied_rows[z][y]} & 0xFFu) != 0) t.implied = 0;
    }
  }
  return true;
}

// ---------------------------------------------------------------------------------------------
// Coders: the same coding routine runs with an encoder, a decoder, or a decision counter.
struct Encoder {
  static constexpr bool kEncoding = true;
  detail::RangeEncoder rc;
  int bit(uint16_t& p, int v) {
    rc.encode(p, v);
    return v;
  }
  int symbol(const SymbolTable& t, int, int s) {
    rc.encode_symbol(t.cdf.data(), s, s == kSymbols - 1);
    return s;
  }
  uint32_t uniform(uint32_t v, int bits) {
    if (bits > 0) rc.encode_uniform(v, bits);
    return v;
  }
};

struct Decoder {
  static constexpr bool kEncoding = false;
  detail::RangeDecoder rc;
  int bit(uint16_t& p, int) { return rc.decode(p); }
  int symbol(const SymbolTable& t, int, int) {
    const int s = t.find(rc.symbol_target());
    rc.consume_symbol(t.cdf.data(), s, s == kSymbols - 1);
    return s;
  }
  uint32_t uniform(uint32_t, int bits) { return bits > 0 ? rc.decode_uniform(bits) : 0; }
};

struct Counter {
  static constexpr bool kEncoding = true;
  const uint16_t* base;
  CompactTrainingCounts* counts;
  int bit(uint16_t& p, int b) {
    const size_t slot = static_cast<size_t>(&p - base);
    ++(b != 0 ? counts->ones : counts->zeros)[slot];
    return b;
  }
  int symbol(const SymbolTable&, int table, int s) {
    ++counts->symbols[static_cast<size_t>(table) * kSymbols + s];
    return s;
  }
  uint32_t uniform(uint32_t v, int) { return v; }
};

// Per symbol: the residual's smallest value (signed), its sign (0 for the zero symbol) and the
// extra bits of its class, so a decoder turns symbol and bits into a residual without branches.
struct ResidualSymbol {
  int16_t base;
  int8_t sign;
  uint8_t bits;
};
constexpr std::array<ResidualSymbol, kSymbols> make_residual_symbols() {
  std::array<ResidualSymbol, kSymbols> r{};
  for (int s = 1; s < kSymbols; ++s) {
    const MagnitudeClass& cls = kClasses[(s - 1) >> 1];
    const int sign = (s & 1) != 0 ? 1 : -1;
    r[s] = {static_cast<int16_t>(sign * cls.base), static_cast<int8_t>(sign), static_cast<uint8_t>(cls.bits)};
  }
  return r;
}
constexpr std::array<ResidualSymbol, kSymbols> kResidualSymbols = make_residual_symbols();

// A residual as symbol plus extra bits.
template <class C>
SLAMCAST_FORCEINLINE int code_residual(C& c, const Model& m, int table, int r) {
  int s = 0;
  int offset = 0;
  if constexpr (C::kEncoding) {
    if (r != 0) {
      const int magnitude = r < 0 ? -r : r;
      const int cls = magnitude_class(magnitude);
      s = 1 + 2 * cls + (r < 0 ? 1 : 0);
      offset = magnitude - kClasses[cls].base;
    }
  }
  s = c.symbol(m.tables[table], table, s);
  const ResidualSymbol& rs = kResidualSymbols[s];
  return rs.base + rs.sign * static_cast<int>(c.uniform(static_cast<uint32_t>(offset), rs.bits));
}

// The colour of one surface voxel, predicted from its causal neighbours (earlier in scan order).
template <class C>
SLAMCAST_FORCEINLINE void code_colour(C& c, const Model& m, State& s, const Truth* t, int v, int pv, int& prev_luma,
                                      int& prev_co, int& prev_cg, bool& have_prev) {
  // Branch-free sums over the neighbour sets (colours of empty voxels are multiplied by 0).
  int n = 0, sum_l = 0, sum_co = 0, sum_cg = 0, lo = 255, hi = 0;
  auto gather = [&](const auto& offsets) {
#pragma GCC unroll 6
    for (const int offset : offsets) {
      const int q = pv + offset;
      const int o = s.occupied[q];
      n += o;
      sum_l += o * s.luma[q];
      sum_co += o * s.co[q];
      sum_cg += o * s.cg[q];
      // Branch-free min and max (differences of values in 0..255 keep their sign bit).
      const int l_lo = s.luma[q] | ((o - 1) & 255), l_hi = s.luma[q] & -o;  // 255 and 0 where empty
      lo += (l_lo - lo) & ((l_lo - lo) >> 31);
      hi -= (hi - l_hi) & ((hi - l_hi) >> 31);
    }
  };
  gather(kFaceNeighbours);
  if (n == 0) gather(kEdgeNeighbours);
  if (n == 0) gather(kCornerNeighbourVoxels);
  int pred_l, pred_co, pred_cg, activity;
  if (n > 0) {
    // Rounded means by a reciprocal instead of a division (exact for these sums).
    const uint32_t recip = kReciprocal[n];
    pred_l = static_cast<int>((static_cast<uint32_t>(sum_l) * recip + (1u << 15)) >> 16);
    pred_co = static_cast<int>((static_cast<uint32_t>(sum_co) * recip + (1u << 15)) >> 16);
    pred_cg = static_cast<int>((static_cast<uint32_t>(sum_cg) * recip + (1u << 15)) >> 16);
    // A select, not a branch: 5 for a single neighbour.
    const int spread = spread_bucket(hi - lo);
    activity = spread + (5 - spread) * (n < 2);
  } else {
    pred_l = prev_luma;
    pred_co = prev_co;
    pred_cg = prev_cg;
    activity = have_prev ? 5 : 6;
  }
  int rl = 0, rco = 0, rcg = 0;
  if constexpr (C::kEncoding) {
    rl = ((t->luma[v] - pred_l + 128) & 255) - 128;
    rco = ((t->co[v] - pred_co + 256) & 511) - 256;
    rcg = ((t->cg[v] - pred_cg + 256) & 511) - 256;
  }
  rl = code_residual(c, m, kTableLuma + activity, rl);
  const int lb = size_bucket(rl);
  rco = code_residual(c, m, kTableCo + activity * 4 + lb, rco);
  rcg = code_residual(c, m, kTableCg + lb * 4 + size_bucket(rco), rcg);
  s.luma[pv] = static_cast<int16_t>((pred_l + rl) & 255);
  s.co[pv] = static_cast<int16_t>((pred_co + rco) & 511);
  s.cg[pv] = static_cast<int16_t>((pred_cg + rcg) & 511);
  prev_luma = s.luma[pv];
  prev_co = s.co[pv];
  prev_cg = s.cg[pv];
  have_prev = true;
}

// The x positions of a row's voxels from the occupied cells of that row (bits 0-3).
constexpr std::array<uint8_t, 16> kCellRowVoxels = [] {
  std::array<uint8_t, 16> r{};
  for (int m = 0; m < 16; ++m) {
    for (int cx = 0; cx < 4; ++cx) r[m] |= static_cast<uint8_t>(((m >> cx) & 1) * (3u << (2 * cx)));
  }
  return r;
}();

template <class C>
void code_block(C& c, uint16_t* p, const Model& m, State& s, const Truth* t) {
  // Cells of 2x2x2 voxels; a non-empty block has at least one. Context: the -x, -y, -z
  // neighbour cells (bit shifts of the mask; the x and y neighbours only inside the block).
  uint64_t cells = 0;
  for (int ci = 0; ci < 64; ++ci) {
    uint64_t bit = 1;
    if (ci != 63 || cells != 0) {
      const uint64_t x_in = (ci & 3) != 0, y_in = (ci & 12) != 0;
      const uint64_t ctx = (((cells << 1) >> ci) & x_in) | (((cells << 4) >> ci) & y_in) << 1 |
                           (((cells << 16) >> ci) & 1) << 2;
      bit = static_cast<uint64_t>(c.bit(p[kSlotCells + ctx], t != nullptr ? t->cell[ci] : 0));
    }
    cells |= bit << ci;
  }
  s.cells = cells;

  // With the implied flag set, a cube whose known corners disagree is occupied (no cube of the
  // block lacks a case for want of an observed corner), and costs no decision.
  const int implied = c.bit(p[kSlotImplied], t != nullptr ? t->implied : 0);

  // Voxels of occupied cells, in scan order, and the corner signs they fix.
  uint8_t cell_count[64] = {};
  s.surface_count = 0;
  for (int z = 0; z < kBlockSide; ++z) {
    for (int y = 0; y < kBlockSide; ++y) {
      const int row_cells = 4 * (y >> 1) + 16 * (z >> 1);
      unsigned xs = kCellRowVoxels[(s.cells >> row_cells) & 15];  // x positions whose cell is occupied
      if (xs == 0) continue;
      // The four corner rows that the cubes of this voxel row touch: dy + 2 * dz.
      uint32_t rows[4] = {s.corners[z][y], s.corners[z][y + 1], s.corners[z + 1][y], s.corners[z + 1][y + 1]};
      for (; xs != 0; xs &= xs - 1) {
        const int x = __builtin_ctz(xs);
        const int ci = row_cells + (x >> 1);
        const int pv = padded(x, y, z);
        const unsigned both = cube_corners(rows, x);
        unsigned known_mask = both & 0xFFu;
        unsigned inside_mask = both >> 16;
        const int corner_state = known_mask == 0 ? 0 : (inside_mask == 0 || inside_mask == known_mask) ? 1 : 2;
        int occupied = 1;
        // One branch for the whole condition (bitwise, not short-circuit).
        if ((static_cast<int>((x & y & z & 1) == 0) | static_cast<int>(cell_count[ci] != 0)) &
            ~(implied & static_cast<int>(corner_state == 2))) {
          const int faces = s.occupied[pv - 1] + s.occupied[pv - kPad] + s.occupied[pv - kSlice];
          const int ctx = corner_state + 3 * (faces + 4 * (cell_count[ci] != 0));
          occupied = c.bit(p[kSlotOccupancy + ctx], t != nullptr ? t->occupied[voxel_index(x, y, z)] : 0);
        }
        s.occupied[pv] = static_cast<uint8_t>(occupied);
        if (occupied == 0) continue;
        ++cell_count[ci];
        unsigned truth_case = 0;
        if constexpr (C::kEncoding) truth_case = t->mc_case[voxel_index(x, y, z)];
        for (unsigned unknown = ~known_mask & 0xFFu; unknown != 0; unknown &= unknown - 1) {
          const int i = __builtin_ctz(unknown);
          int bit;
          if (static_cast<int>((unknown & (unknown - 1)) == 0) &
              (static_cast<int>(inside_mask == 0) | static_cast<int>(inside_mask == known_mask))) {
            bit = inside_mask == 0 ? 1 : 0;  // the last corner: the case must be neither 0 nor 255
          } else {
            const int ctx =
                kCornerContextTable
                    .context[kCornerContextTable.pack[i][known_mask] | kCornerContextTable.pack[i][inside_mask] << 3];
            bit = c.bit(p[kSlotCorners + ctx], static_cast<int>((truth_case >> i) & 1));
          }
          known_mask |= 1u << i;
          inside_mask |= static_cast<unsigned>(bit) << i;
        }
        // The contexts above need only the cube's masks: the rows take the whole case at once.
        set_cube_corners(rows[0], rows[1], rows[2], rows[3], x, 0xFFu | inside_mask << 16);
        s.surface[s.surface_count++] = {static_cast<uint16_t>(voxel_index(x, y, z)), static_cast<uint16_t>(pv),
                                        static_cast<uint8_t>(inside_mask)};
      }
      s.corners[z][y] = rows[0];
      s.corners[z][y + 1] = rows[1];
      s.corners[z + 1][y] = rows[2];
      s.corners[z + 1][y + 1] = rows[3];
    }
  }

  // Then the colours of the surface voxels (a separate tight loop decodes faster).
  int prev_luma = 128, prev_co = 256, prev_cg = 256;
  bool have_prev = false;
  for (int k = 0; k < s.surface_count; ++k) {
    code_colour(c, m, s, t, s.surface[k].voxel, s.surface[k].padded, prev_luma, prev_co, prev_cg, have_prev);
  }
}

bool is_empty(const McBlock& block) {
  uint64_t any = 0;
  for (size_t i = 0; i < sizeof(McBlock); i += 8) {
    uint64_t w;
    std::memcpy(&w, reinterpret_cast<const uint8_t*>(block.voxels.data()) + i, 8);
    any |= w;
  }
  return any == 0;
}

thread_local Truth t_truth;
thread_local State t_state;

// Normalises counts to frequencies summing to kSymbolTotal, none below 1.
std::array<uint16_t, kSymbols> normalise(const uint64_t* counts) {
  double total = 0;
  for (int s = 0; s < kSymbols; ++s) total += static_cast<double>(counts[s]) + 0.5;
  std::array<uint16_t, kSymbols> f{};
  int64_t sum = 0;
  for (int s = 0; s < kSymbols; ++s) {
    const double share = (static_cast<double>(counts[s]) + 0.5) / total * kSymbolTotal;
    f[s] = static_cast<uint16_t>(std::max(1.0, std::floor(share)));
    sum += f[s];
  }
  // Give the rounding remainder to (or take the excess from) the most frequent symbol.
  const int top = static_cast<int>(std::max_element(f.begin(), f.end()) - f.begin());
  f[top] = static_cast<uint16_t>(f[top] + (static_cast<int64_t>(kSymbolTotal) - sum));
  return f;
}

std::string priors_source(const std::string& comment, const std::vector<uint16_t>& priors,
                          const std::vector<uint16_t>& freqs, int tables) {
  std::ostringstream out;
  out << "// Generated by libs/codec/tools/train_compact_priors; do not edit.\n" << comment;
  out << "constexpr int kCompactPriorSlots = " << priors.size() << ";\n"
      << "constexpr uint16_t kCompactPriors[] = {";
  for (size_t i = 0; i < priors.size(); ++i) out << (i % 16 == 0 ? "\n    " : " ") << priors[i] << ",";
  if (priors.empty()) out << "2048";
  out << "\n};\nconstexpr int kCompactColourTables = " << tables << ";\n"
      << "constexpr uint16_t kCompactColourFreqs[] = {";
  for (size_t i = 0; i < freqs.size(); ++i) out << (i % 16 == 0 ? "\n    " : " ") << freqs[i] << ",";
  if (freqs.empty()) out << "1";
  out << "\n};\n";
  return out.str();
}

}  // namespace

void encode_mc_compact(const McBlock& block, std::vector<uint8_t>& out) {
  if (is_empty(block)) return;
  const Model& m = model();
  std::array<uint16_t, kSlotCount> p = m.p;
  Encoder enc{detail::RangeEncoder(out)};
  Truth& truth = t_truth;
  const bool regular = analyse(block, truth);
  enc.bit(p[kSlotMode], regular ? 0 : 1);
  if (regular) {
    State& s = t_state;
    s.reset();
    code_block(enc, p.data(), m, s, &truth);
  } else {
    for (const McVoxel& v : block.voxels) {
      enc.uniform(v.mc_case, 8);
      enc.uniform(v.r, 8);
      enc.uniform(v.g, 8);
      enc.uniform(v.b, 8);
    }
  }
  enc.rc.finish();
}

void decode_mc_compact(std::span<const uint8_t> payload, McBlock& out) {
  out.voxels.fill(McVoxel{});
  if (payload.empty()) return;
  auto fail = [](const char* why) {
    throw_error(ErrorCode::kInvalidArgument, std::string("mc-compact: corrupt payload (") + why + ")");
  };
  const Model& m = model();
  std::array<uint16_t, kSlotCount> p = m.p;
  Decoder dec{detail::RangeDecoder(payload.data(), payload.size())};
  if (dec.bit(p[kSlotMode], 0) != 0) {
    for (McVoxel& v : out.voxels) {
      v.mc_case = static_cast<uint8_t>(dec.uniform(0, 8));
      v.r = static_cast<uint8_t>(dec.uniform(0, 8));
      v.g = static_cast<uint8_t>(dec.uniform(0, 8));
      v.b = static_cast<uint8_t>(dec.uniform(0, 8));
    }
  } else {
    State& s = t_state;
    s.reset();
    code_block(dec, p.data(), m, s, nullptr);
    for (int k = 0; k < s.surface_count; ++k) {
      const State::Surface& sv = s.surface[k];
      if (sv.mc_case == 0 || sv.mc_case == 255) fail("surface voxel without surface");
      const int co = s.co[sv.padded] - 256, cg = s.cg[sv.padded] - 256;
      const int tmp = s.luma[sv.padded] - (cg >> 1);
      const int g = cg + tmp;
      const int b = tmp - (co >> 1);
      const int r = b + co;
      if (((r | g | b) & ~255) != 0) fail("colour out of range");  // negative or above 255
      out.voxels[sv.voxel] =
          McVoxel{sv.mc_case, static_cast<uint8_t>(r), static_cast<uint8_t>(g), static_cast<uint8_t>(b)};
    }
  }
  if (dec.rc.consumed() < payload.size()) fail("trailing bytes");
}

void count_mc_compact_decisions(const McBlock& block, CompactTrainingCounts& counts) {
  counts.zeros.resize(kSlotCount);
  counts.ones.resize(kSlotCount);
  counts.symbols.resize(static_cast<size_t>(kTables) * kSymbols);
  if (is_empty(block)) return;
  const Model& m = model();
  std::array<uint16_t, kSlotCount> p = m.p;
  Counter counter{p.data(), &counts};
  Truth& truth = t_truth;
  const bool regular = analyse(block, truth);
  counter.bit(p[kSlotMode], regular ? 0 : 1);
  if (!regular) return;
  State& s = t_state;
  s.reset();
  code_block(counter, p.data(), m, s, &truth);
}

std::string mc_compact_priors_source(const CompactTrainingCounts& counts, const std::string& comment) {
  if (counts.zeros.size() != kSlotCount || counts.ones.size() != kSlotCount ||
      counts.symbols.size() != static_cast<size_t>(kTables) * kSymbols) {
    throw_error(ErrorCode::kInvalidArgument, "mc-compact: training counts do not fit the model");
  }
  std::vector<uint16_t> priors(kSlotCount);
  for (int i = 0; i < kSlotCount; ++i) {
    // Probability of a 0 with add-one smoothing, kept away from the ends the coder can reach.
    const double p0 =
        (static_cast<double>(counts.zeros[i]) + 1.0) / (static_cast<double>(counts.zeros[i] + counts.ones[i]) + 2.0);
    priors[i] = static_cast<uint16_t>(std::clamp(p0 * detail::kProbOne, 31.0, detail::kProbOne - 31.0));
  }
  std::vector<uint16_t> freqs;
  for (int t = 0; t < kTables; ++t) {
    const auto f = normalise(&counts.symbols[static_cast<size_t>(t) * kSymbols]);
    freqs.insert(freqs.end(), f.begin(), f.end());
  }
  return priors_source(comment, priors, freqs, kTables);
}

std::string mc_compact_untrained_source() {
  return priors_source("// Untrained: probabilities 1/2, a generic residual distribution.\n", {}, {}, 0);
}

bool mc_compact_priors_match_model() {
  for (int t = 0; t < kCompactColourTables; ++t) {
    if (!trained_table_valid(t)) return false;
  }
  return kCompactPriorSlots == kSlotCount && kCompactColourTables == kTables;
}

}  // namespace slamcast::codec

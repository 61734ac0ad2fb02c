#pragma once
// Adaptive binary range coder (the carry-less scheme of LZMA with a byte cache for carries).
// Probabilities are 12-bit estimates of "bit is 0", adapted by a shift after each bit.
//
// Two savings matter for payloads of a few dozen bytes: the encoder drops the first output
// byte (always 0 in this scheme), and at the end it picks the value in its final interval with
// the most trailing zero bits and drops trailing zero bytes; the decoder reads zeros past the
// end of its input.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace slamcast::codec::detail {

inline constexpr int kProbBits = 12;
inline constexpr uint16_t kProbOne = 1u << kProbBits;
inline constexpr uint16_t kProbHalf = kProbOne / 2;
inline constexpr int kAdaptShift = 4;
inline constexpr uint32_t kTop = 1u << 24;
inline constexpr int kSymbolBits = 15;
inline constexpr uint32_t kSymbolTotal = 1u << kSymbolBits;

class RangeEncoder {
 public:
  explicit RangeEncoder(std::vector<uint8_t>& out) : out_(out), start_(out.size()) {}

  void encode(uint16_t& p, int bit) {
    const uint32_t bound = (range_ >> kProbBits) * p;
    if (bit == 0) {
      range_ = bound;
      p = static_cast<uint16_t>(p + ((kProbOne - p) >> kAdaptShift));
    } else {
      low_ += bound;
      range_ -= bound;
      p = static_cast<uint16_t>(p - (p >> kAdaptShift));
    }
    normalize();
  }

  // `value` < 2^bits (bits <= 16) with uniform probability, in one step.
  void encode_uniform(uint32_t value, int bits) {
    range_ >>= bits;
    low_ += static_cast<uint64_t>(range_) * value;
    normalize();
  }

  // Symbol s of a static distribution: cdf[s] .. cdf[s + 1] out of kSymbolTotal, cdf[0] = 0;
  // the last symbol also gets what the truncated range leaves over.
  void encode_symbol(const uint16_t* cdf, int s, bool last) {
    const uint32_t r = range_ >> kSymbolBits;
    low_ += static_cast<uint64_t>(r) * cdf[s];
    range_ = last ? range_ - r * cdf[s] : r * (cdf[s + 1] - cdf[s]);
    normalize();
  }

  void finish() {
    // The value with the most trailing zeros that still lies in [low, low + range).
    for (int k = 32; k >= 0; --k) {
      const uint64_t mask = (uint64_t{1} << k) - 1;
      const uint64_t v = (low_ + mask) & ~mask;
      if (v < low_ + range_) {
        low_ = v;
        break;
      }
    }
    for (int i = 0; i < 5; ++i) shift_low();
    // At least one byte stays, so a coded stream is never mistaken for the empty payload.
    while (out_.size() > start_ + 1 && out_.back() == 0) out_.pop_back();
  }

 private:
  void normalize() {
    while (range_ < kTop) {
      range_ <<= 8;
      shift_low();
    }
  }

  void shift_low() {
    if (static_cast<uint32_t>(low_) < 0xFF000000u || (low_ >> 32) != 0) {
      const auto carry = static_cast<uint8_t>(low_ >> 32);
      uint8_t byte = cache_;
      do {
        if (!first_) out_.push_back(static_cast<uint8_t>(byte + carry));
        first_ = false;
        byte = 0xFF;
      } while (--cache_size_ != 0);
      cache_ = static_cast<uint8_t>(low_ >> 24);
    }
    ++cache_size_;
    low_ = (low_ & 0x00FFFFFFu) << 8;
  }

  std::vector<uint8_t>& out_;
  size_t start_;
  uint64_t low_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint8_t cache_ = 0;
  uint64_t cache_size_ = 1;
  bool first_ = true;
};

class RangeDecoder {
 public:
  RangeDecoder(const uint8_t* data, size_t size) : data_(data), size_(size) {
    for (int i = 0; i < 4; ++i) code_ = (code_ << 8) | next_byte();
  }

  // Branch-free (masks, not conditionals the compiler may turn into branches): the bits of a
  // surface are hard to predict.
  int decode(uint16_t& p) {
    const uint32_t bound = (range_ >> kProbBits) * p;
    const uint32_t one = static_cast<uint32_t>(code_ >= bound);
    const uint32_t mask = 0u - one;
    code_ -= bound & mask;
    range_ = bound + ((range_ - 2 * bound) & mask);  // range - bound for a 1, bound for a 0
    const uint32_t q = p;
    const uint32_t up = (kProbOne - q) >> kAdaptShift, down = q >> kAdaptShift;
    p = static_cast<uint16_t>(q + up - ((up + down) & mask));
    normalize();
    return static_cast<int>(one);
  }

  uint32_t decode_uniform(int bits) {
    range_ >>= bits;
    uint32_t v = code_ / range_;
    const uint32_t top = (1u << bits) - 1;
    if (v > top) v = top;  // only corrupt input lands here
    code_ -= range_ * v;
    normalize();
    return v;
  }

  // The value to look the symbol up with: in [0, kSymbolTotal), symbols with cdf[s] <= v.
  uint32_t symbol_target() {
    symbol_r_ = range_ >> kSymbolBits;
    const uint32_t v = code_ / symbol_r_;
    return v < kSymbolTotal ? v : kSymbolTotal - 1;
  }

  // Consumes symbol s found from symbol_target().
  void consume_symbol(const uint16_t* cdf, int s, bool last) {
    code_ -= symbol_r_ * cdf[s];
    range_ = last ? range_ - symbol_r_ * cdf[s] : symbol_r_ * (cdf[s + 1] - cdf[s]);
    normalize();
  }

  // Bytes read so far, including the zeros read past the end.
  size_t consumed() const { return pos_; }

 private:
  uint8_t next_byte() { return pos_ < size_ ? data_[pos_++] : (++pos_, uint8_t{0}); }

  void normalize() {
    while (range_ < kTop) {
      range_ <<= 8;
      code_ = (code_ << 8) | next_byte();
    }
  }

  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint32_t code_ = 0;
  uint32_t symbol_r_ = 0;
};

}  // namespace slamcast::codec::detail

#pragma once
// zstd with one compression and one decompression context per thread (contexts are large:
// creating one per call costs more than compressing a block or a depth image), shared by the
// block and frame codecs.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace slamcast::codec::detail {

// Appends one zstd frame of `size` bytes at `data` to `out`.
void zstd_append(const uint8_t* data, size_t size, int level, std::vector<uint8_t>& out);

// Decompresses `frame`, which must be exactly one zstd frame of exactly `size` bytes, into
// `dst`; anything else is Error(kInvalidArgument) starting with `what`.
void zstd_exact(std::span<const uint8_t> frame, uint8_t* dst, size_t size, const char* what);

}  // namespace slamcast::codec::detail

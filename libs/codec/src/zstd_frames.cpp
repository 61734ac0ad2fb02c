#include "zstd_frames.h"

#include <zstd.h>

#include <memory>
#include <string>

#include "slamcast/core/error.h"

namespace slamcast::codec::detail {
namespace {

[[noreturn]] void invalid(const std::string& message) { throw_error(ErrorCode::kInvalidArgument, message); }

struct ZstdContexts {
  std::unique_ptr<ZSTD_CCtx, size_t (*)(ZSTD_CCtx*)> cctx{ZSTD_createCCtx(), ZSTD_freeCCtx};
  std::unique_ptr<ZSTD_DCtx, size_t (*)(ZSTD_DCtx*)> dctx{ZSTD_createDCtx(), ZSTD_freeDCtx};
};

ZstdContexts& zstd_contexts() {
  thread_local ZstdContexts contexts;
  if (!contexts.cctx || !contexts.dctx) throw_error(ErrorCode::kResourceExhausted, "zstd: cannot create contexts");
  return contexts;
}

}  // namespace

void zstd_append(const uint8_t* data, size_t size, int level, std::vector<uint8_t>& out) {
  ZSTD_CCtx* cctx = zstd_contexts().cctx.get();
  ZSTD_CCtx_reset(cctx, ZSTD_reset_session_and_parameters);
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_compressionLevel, level);
  const size_t start = out.size();
  out.resize(start + ZSTD_compressBound(size));
  const size_t n = ZSTD_compress2(cctx, out.data() + start, out.size() - start, data, size);
  if (ZSTD_isError(n)) throw_error(ErrorCode::kInternal, std::string("zstd: ") + ZSTD_getErrorName(n));
  out.resize(start + n);
}

void zstd_exact(std::span<const uint8_t> frame, uint8_t* dst, size_t size, const char* what) {
  const unsigned long long declared = ZSTD_getFrameContentSize(frame.data(), frame.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) invalid(std::string(what) + ": not a zstd frame");
  if (declared != ZSTD_CONTENTSIZE_UNKNOWN && declared != size) {
    invalid(std::string(what) + ": zstd content size disagrees with the header");
  }
  const size_t frame_bytes = ZSTD_findFrameCompressedSize(frame.data(), frame.size());
  if (ZSTD_isError(frame_bytes) || frame_bytes != frame.size()) {
    invalid(std::string(what) + ": payload is not exactly one zstd frame");
  }
  const size_t n = ZSTD_decompressDCtx(zstd_contexts().dctx.get(), dst, size, frame.data(), frame.size());
  if (ZSTD_isError(n)) invalid(std::string(what) + ": zstd: " + ZSTD_getErrorName(n));
  if (n != size) invalid(std::string(what) + ": zstd content shorter than the header says");
}

}  // namespace slamcast::codec::detail

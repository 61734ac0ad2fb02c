// Placeholder while libs/fusion has no CUDA sources: in a build with CUDA, SLAMCAST_WITH_CUDA
// comes from libs/hashing and pipeline.cpp asks for the CUDA backend, which does not exist yet.
// Until it does, asking for it is Error(kUnavailable) (services fall back to the CPU backend).
// Delete this file (and its line in CMakeLists.txt) when src/cuda/ defines make_cuda_backend.

#include "backend.h"
#include "slamcast/core/error.h"

#if SLAMCAST_WITH_CUDA
namespace slamcast::fusion::detail {

std::unique_ptr<Backend> make_cuda_backend(const FusionOptions&, BlockMap&) {
  throw_error(ErrorCode::kUnavailable, "fusion: the CUDA backend is not part of this build yet");
}

}  // namespace slamcast::fusion::detail
#endif

#include <string>

#include "cpu/cpu_table.h"
#include "slamcast/core/error.h"
#include "slamcast/hashing/detail/table_impl.h"
#include "slamcast/hashing/types.h"
#if SLAMCAST_WITH_CUDA
#include "cuda/cuda_table.h"
#endif

namespace slamcast::hashing {

std::string_view to_string(Status status) {
  switch (status) {
    case Status::kInserted: return "inserted";
    case Status::kPresent: return "already present";
    case Status::kAssigned: return "assigned";
    case Status::kErased: return "erased";
    case Status::kNotFound: return "not found";
    case Status::kFound: return "found";
    case Status::kFull: return "full";
    case Status::kInvalidKey: return "invalid key";
  }
  return "unknown";
}

std::string_view to_string(Layout layout) { return layout == Layout::kBuckets ? "buckets" : "paper"; }

std::string_view to_string(Insertion insertion) { return insertion == Insertion::kLockFree ? "lock-free" : "locked"; }

namespace detail {

template <class V>
std::unique_ptr<TableImpl<V>> make_table(const TableOptions& options) {
  require(options.capacity <= options.max_capacity, ErrorCode::kInvalidArgument,
          "hash table: capacity is larger than max_capacity");
  require(options.capacity <= (size_t{1} << 40), ErrorCode::kInvalidArgument, "hash table: capacity over 2^40 slots");
  if (options.backend == Backend::kCpu) return make_cpu_table<V>(options);
#if SLAMCAST_WITH_CUDA
  if (!cuda_available()) throw Error(ErrorCode::kUnavailable, "hash table: no CUDA device is available");
  return make_cuda_table<V>(options);
#else
  throw Error(ErrorCode::kUnavailable, "hash table: this build has no CUDA backend");
#endif
}

template std::unique_ptr<TableImpl<NoValue>> make_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint32_t>> make_table(const TableOptions&);
template std::unique_ptr<TableImpl<uint64_t>> make_table(const TableOptions&);

}  // namespace detail
}  // namespace slamcast::hashing

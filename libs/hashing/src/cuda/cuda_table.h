#pragma once
#include <memory>

#include "slamcast/hashing/detail/table_impl.h"

namespace slamcast::hashing::detail {
// Requires a CUDA device (the caller checks).
template <class V>
std::unique_ptr<TableImpl<V>> make_cuda_table(const TableOptions& options);
}  // namespace slamcast::hashing::detail

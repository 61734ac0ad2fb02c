#pragma once
#include <memory>

#include "slamcast/hashing/detail/table_impl.h"

namespace slamcast::hashing::detail {
template <class V>
std::unique_ptr<TableImpl<V>> make_cpu_table(const TableOptions& options);
}  // namespace slamcast::hashing::detail

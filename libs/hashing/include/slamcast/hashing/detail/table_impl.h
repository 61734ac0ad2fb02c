#pragma once
// The untyped table behind HashSet / HashMap: keys are 64-bit words, values
// NoValue (sets) or 32/64-bit words. One implementation per backend and layout
// (src/cpu, src/cuda); the typed front ends only convert.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>

#include "slamcast/hashing/detail/bucket_core.h"
#include "slamcast/hashing/detail/paper_core.h"
#include "slamcast/hashing/types.h"

// cudaStream_t is `CUstream_st*`; naming the struct keeps CUDA headers out.
struct CUstream_st;

namespace slamcast::hashing::detail {

template <class V>
class TableImpl {
 public:
  virtual ~TableImpl() = default;

  virtual const TableOptions& options() const = 0;
  virtual size_t size() const = 0;
  virtual size_t capacity() const = 0;
  virtual size_t memory_bytes() const = 0;
  virtual uint64_t bucket_of(uint64_t key) const = 0;

  // Bulk calls on host arrays. Keys equal to a reserved value get kInvalidKey.
  virtual void upsert(UpsertMode mode, const uint64_t* keys, const V* values, size_t n, Status* status) = 0;
  virtual void erase(const uint64_t* keys, size_t n, Status* status) = 0;
  virtual void find(const uint64_t* keys, size_t n, Status* status, V* values) const = 0;
  virtual void apply(const OpKind* kinds, const uint64_t* keys, const V* values, size_t n, Status* status,
                     V* found) = 0;
  // Removes up to n keys, writes them (and values) to the arrays; returns how many.
  virtual size_t extract(size_t n, ExtractOrder order, uint64_t* keys, V* values) = 0;
  virtual void for_each(const std::function<void(uint64_t, V)>& fn) const = 0;
  virtual void clear() = 0;
  // Rebuilds with at least `capacity` slots (and enough for every key).
  virtual void rehash(size_t capacity) = 0;
  // Rebuilds at the same size when erased slots wait for it; whether it did.
  virtual bool reclaim_erased() = 0;
  virtual ValidationReport validate() const = 0;

  // One key, from any number of threads at once.
  virtual Status upsert_one(UpsertMode mode, uint64_t key, V value) = 0;
  virtual Status erase_one(uint64_t key) = 0;
  virtual Status find_one(uint64_t key, V* value) const = 0;

  // Storage views (memory of the backend: host or device) and the counters
  // (kCounters words, view.h) that view operations update.
  virtual BucketCore<V> bucket_core() const = 0;
  virtual PaperCore<V> paper_core() const = 0;
  virtual uint64_t* view_counters() const = 0;

  // CUDA backend: device arrays, asynchronous on `stream`, no growth.
  virtual void upsert_device(UpsertMode mode, const uint64_t* keys, const V* values, size_t n, Status* status,
                             CUstream_st* stream) = 0;
  virtual void erase_device(const uint64_t* keys, size_t n, Status* status, CUstream_st* stream) = 0;
  virtual void find_device(const uint64_t* keys, size_t n, Status* status, V* values, CUstream_st* stream) const = 0;
  virtual size_t extract_device(size_t n, ExtractOrder order, uint64_t* keys, V* values, CUstream_st* stream) = 0;
};

template <class V>
std::unique_ptr<TableImpl<V>> make_table(const TableOptions& options);

}  // namespace slamcast::hashing::detail

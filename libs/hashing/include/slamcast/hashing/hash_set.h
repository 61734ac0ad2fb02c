#pragma once
// HashSet<Key>: a concurrent hash set of 64-bit keys (uint64_t or BlockKey) on
// the CPU or a CUDA device. Every call is safe while any other runs, from any
// number of threads; each key is stored at most once; no operation is lost:
// every call reports per key what it did, and an insertion that finds no room
// grows the table (rehash into a larger one, all keys kept) or, with growth off,
// reports kFull and changes nothing. See libs/hashing/README.md.
//
// Growth and concurrent calls: every call holds the table's shared gate while it
// works; a rehash takes it exclusively, so calls that arrive during a rehash
// wait for it and then see the larger table.

#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "slamcast/hashing/detail/front.h"
#include "slamcast/hashing/detail/table_impl.h"
#include "slamcast/hashing/types.h"
#include "slamcast/hashing/view.h"

namespace slamcast::hashing {

template <class Key>
struct SetOp {
  OpKind kind = OpKind::kInsert;  // kInsertOrAssign acts as kInsert
  Key key{};
};

template <class Key>
class HashSet {
  static_assert(detail::kSupportedKey<Key>, "keys are uint64_t or BlockKey");
  using Impl = detail::TableImpl<detail::NoValue>;

 public:
  using key_type = Key;

  // Throws Error(kUnavailable) for Backend::kCuda without CUDA support or device,
  // Error(kInvalidArgument) for a capacity over max_capacity.
  explicit HashSet(const TableOptions& options = {}) : impl_(detail::make_table<detail::NoValue>(options)) {}

  Backend backend() const { return impl_->options().backend; }
  Layout layout() const { return impl_->options().layout; }
  Insertion insertion() const { return impl_->options().insertion; }
  const TableOptions& options() const { return impl_->options(); }
  // Exact when no call runs at the same time.
  size_t size() const { return impl_->size(); }
  bool empty() const { return size() == 0; }
  size_t capacity() const { return impl_->capacity(); }
  size_t memory_bytes() const { return impl_->memory_bytes(); }
  // Home bucket of `key` (tests use it to build colliding keys).
  uint64_t bucket_of(Key key) const { return impl_->bucket_of(KeyTraits<Key>::to_word(key)); }

  // kInserted / kPresent / kFull / kInvalidKey per key.
  std::vector<Status> insert(std::span<const Key> keys) {
    std::vector<Status> status(keys.size());
    insert(keys, status);
    return status;
  }
  void insert(std::span<const Key> keys, std::span<Status> status) {
    detail::require_same_size(keys.size(), status.size(), "insert: one status per key");
    impl_->upsert(detail::UpsertMode::kInsert, detail::key_words(keys.data()), nullptr, keys.size(), status.data());
  }
  // kErased / kNotFound / kInvalidKey per key.
  std::vector<Status> erase(std::span<const Key> keys) {
    std::vector<Status> status(keys.size());
    erase(keys, status);
    return status;
  }
  void erase(std::span<const Key> keys, std::span<Status> status) {
    detail::require_same_size(keys.size(), status.size(), "erase: one status per key");
    impl_->erase(detail::key_words(keys.data()), keys.size(), status.data());
  }
  // kFound / kNotFound / kInvalidKey per key.
  std::vector<Status> find(std::span<const Key> keys) const {
    std::vector<Status> status(keys.size());
    find(keys, status);
    return status;
  }
  void find(std::span<const Key> keys, std::span<Status> status) const {
    detail::require_same_size(keys.size(), status.size(), "find: one status per key");
    impl_->find(detail::key_words(keys.data()), keys.size(), status.data(), nullptr);
  }
  std::vector<bool> contains(std::span<const Key> keys) const {
    const std::vector<Status> status = find(keys);
    std::vector<bool> out(status.size());
    for (size_t i = 0; i < status.size(); ++i) out[i] = status[i] == Status::kFound;
    return out;
  }
  // A mixed batch, all operations running concurrently (their order is not
  // defined, so give each key at most once if the results must be predictable).
  std::vector<Status> apply(std::span<const SetOp<Key>> ops) {
    std::vector<OpKind> kinds(ops.size());
    std::vector<Key> keys(ops.size());
    for (size_t i = 0; i < ops.size(); ++i) {
      kinds[i] = ops[i].kind;
      keys[i] = ops[i].key;
    }
    std::vector<Status> status(ops.size());
    impl_->apply(kinds.data(), detail::key_words(keys.data()), nullptr, ops.size(), status.data(), nullptr);
    return status;
  }

  // Removes and returns up to n keys (fewer only when the set holds fewer, up to
  // keys inserted while it runs). Safe while other threads insert and erase:
  // each stored key is returned by exactly one extraction.
  std::vector<Key> extract(size_t n, ExtractOrder order = ExtractOrder::kArbitrary) {
    std::vector<Key> out;
    size_t got = 0;
    while (got < n) {
      // A buffer about the size of the set, grown if inserts keep coming.
      const size_t room = std::min(n - got, std::max<size_t>(size() + 64, 1024));
      out.resize(got + room);
      const size_t k = impl_->extract(room, order, detail::key_words(out.data() + got), nullptr);
      got += k;
      if (k < room) break;  // the set ran dry
    }
    out.resize(got);
    return out;
  }

  std::vector<Key> keys() const {
    std::vector<Key> out;
    out.reserve(size());
    for_each([&](Key k) { out.push_back(k); });
    return out;
  }
  // Calls fn for every stored key (from the calling thread). Concurrent changes
  // may or may not be seen; a key stored throughout is seen exactly once.
  void for_each(const std::function<void(Key)>& fn) const {
    impl_->for_each([&](uint64_t k, detail::NoValue) { fn(KeyTraits<Key>::from_word(k)); });
  }
  void clear() { impl_->clear(); }
  // Room for n keys without growing.
  void reserve(size_t n) {
    if (n > capacity() * 4 / 5) impl_->rehash(n + n / 4);
  }
  void rehash(size_t capacity) { impl_->rehash(capacity); }
  // Lock-free insertion (the default) never reuses an erased slot: host calls
  // that insert rebuild the table at its size when erased slots crowd it, but
  // views and device calls report kFull instead. Their owner calls this then
  // (or now and then): rebuilds at the same size if any slot is erased, and
  // says whether it did. Invalidates views.
  bool reclaim_erased() { return impl_->reclaim_erased(); }
  // Checks every invariant of the storage; call while no other call runs.
  ValidationReport validate() const { return impl_->validate(); }

  // Single keys, from any number of threads at once (on the CUDA backend each
  // is a kernel launch: use the bulk calls there).
  Status insert_one(Key key) { return impl_->upsert_one(detail::UpsertMode::kInsert, KeyTraits<Key>::to_word(key), {}); }
  Status erase_one(Key key) { return impl_->erase_one(KeyTraits<Key>::to_word(key)); }
  bool contains_one(Key key) const {
    detail::NoValue v;
    return impl_->find_one(KeyTraits<Key>::to_word(key), &v) == Status::kFound;
  }

  // The view for kernels (CUDA backend) or host threads (CPU backend); see
  // view.h for its lifetime. L must be the table's layout.
  template <Layout L = Layout::kBuckets>
  SetView<Key, L> view() {
    require(layout() == L, ErrorCode::kFailedPrecondition, "view: the table has another layout");
    if constexpr (L == Layout::kBuckets) {
      return SetView<Key, L>(impl_->bucket_core(), impl_->view_counters());
    } else {
      return SetView<Key, L>(impl_->paper_core(), impl_->view_counters());
    }
  }

  // CUDA backend: arrays in device memory, asynchronous on `stream` (nullptr:
  // the legacy default stream); these never grow the table (kFull instead).
  void insert_device(const Key* keys, size_t n, Status* status, CUstream_st* stream = nullptr) {
    impl_->upsert_device(detail::UpsertMode::kInsert, detail::key_words(keys), nullptr, n, status, stream);
  }
  void erase_device(const Key* keys, size_t n, Status* status, CUstream_st* stream = nullptr) {
    impl_->erase_device(detail::key_words(keys), n, status, stream);
  }
  void find_device(const Key* keys, size_t n, Status* status, CUstream_st* stream = nullptr) const {
    impl_->find_device(detail::key_words(keys), n, status, nullptr, stream);
  }
  // Removes up to n keys into device array `keys`; returns how many (synchronous).
  size_t extract_device(size_t n, ExtractOrder order, Key* keys, CUstream_st* stream = nullptr) {
    return impl_->extract_device(n, order, detail::key_words(keys), nullptr, stream);
  }

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::hashing

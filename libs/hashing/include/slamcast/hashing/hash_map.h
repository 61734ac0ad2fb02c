#pragma once
// HashMap<Key, Value>: a concurrent hash map from 64-bit keys (uint64_t or
// BlockKey) to 4- or 8-byte trivially copyable values, on the CPU or a CUDA
// device. Same guarantees as HashSet (hash_set.h); in addition a value is read
// and replaced atomically, and a find never returns the value of another key.

#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "slamcast/hashing/detail/front.h"
#include "slamcast/hashing/detail/table_impl.h"
#include "slamcast/hashing/types.h"
#include "slamcast/hashing/view.h"

namespace slamcast::hashing {

template <class Key, class Value>
struct MapOp {
  OpKind kind = OpKind::kInsert;
  Key key{};
  Value value{};  // for kInsert / kInsertOrAssign
};

template <class Value>
struct FindResult {
  std::vector<Status> status;  // kFound / kNotFound / kInvalidKey
  std::vector<Value> values;   // meaningful where status is kFound
};

template <class Key, class Value>
class HashMap {
  static_assert(detail::kSupportedKey<Key>, "keys are uint64_t or BlockKey");
  static_assert(detail::kStorableValue<Value>, "map values are trivially copyable and 4 or 8 bytes");
  using Word = detail::ValueWord<Value>;
  using Impl = detail::TableImpl<Word>;

 public:
  using key_type = Key;
  using mapped_type = Value;

  explicit HashMap(const TableOptions& options = {}) : impl_(detail::make_table<Word>(options)) {}

  Backend backend() const { return impl_->options().backend; }
  Layout layout() const { return impl_->options().layout; }
  Insertion insertion() const { return impl_->options().insertion; }
  const TableOptions& options() const { return impl_->options(); }
  size_t size() const { return impl_->size(); }
  bool empty() const { return size() == 0; }
  size_t capacity() const { return impl_->capacity(); }
  size_t memory_bytes() const { return impl_->memory_bytes(); }
  uint64_t bucket_of(Key key) const { return impl_->bucket_of(KeyTraits<Key>::to_word(key)); }

  // kInserted / kPresent (value unchanged) / kFull / kInvalidKey per key.
  std::vector<Status> insert(std::span<const Key> keys, std::span<const Value> values) {
    return upsert(detail::UpsertMode::kInsert, keys, values);
  }
  // kInserted / kAssigned / kFull / kInvalidKey per key.
  std::vector<Status> insert_or_assign(std::span<const Key> keys, std::span<const Value> values) {
    return upsert(detail::UpsertMode::kInsertOrAssign, keys, values);
  }
  // kAssigned / kNotFound / kInvalidKey per key: replaces values of stored keys only.
  std::vector<Status> assign(std::span<const Key> keys, std::span<const Value> values) {
    return upsert(detail::UpsertMode::kAssign, keys, values);
  }
  std::vector<Status> erase(std::span<const Key> keys) {
    std::vector<Status> status(keys.size());
    impl_->erase(detail::key_words(keys.data()), keys.size(), status.data());
    return status;
  }
  FindResult<Value> find(std::span<const Key> keys) const {
    FindResult<Value> r;
    r.status.resize(keys.size());
    std::vector<Word> words(keys.size());
    impl_->find(detail::key_words(keys.data()), keys.size(), r.status.data(), words.data());
    r.values.resize(keys.size());
    for (size_t i = 0; i < keys.size(); ++i) {
      r.values[i] = r.status[i] == Status::kFound ? detail::word_cast<Value>(words[i]) : Value{};
    }
    return r;
  }
  std::vector<bool> contains(std::span<const Key> keys) const {
    const FindResult<Value> r = find(keys);
    std::vector<bool> out(keys.size());
    for (size_t i = 0; i < keys.size(); ++i) out[i] = r.status[i] == Status::kFound;
    return out;
  }
  // A mixed batch, all operations running concurrently. values[i] holds the
  // found value of a kFind.
  FindResult<Value> apply(std::span<const MapOp<Key, Value>> ops) {
    std::vector<OpKind> kinds(ops.size());
    std::vector<Key> keys(ops.size());
    std::vector<Word> values(ops.size()), found(ops.size());
    for (size_t i = 0; i < ops.size(); ++i) {
      kinds[i] = ops[i].kind;
      keys[i] = ops[i].key;
      values[i] = detail::word_cast<Word>(ops[i].value);
    }
    FindResult<Value> r;
    r.status.resize(ops.size());
    impl_->apply(kinds.data(), detail::key_words(keys.data()), values.data(), ops.size(), r.status.data(), found.data());
    r.values.resize(ops.size());
    for (size_t i = 0; i < ops.size(); ++i) {
      r.values[i] = r.status[i] == Status::kFound ? detail::word_cast<Value>(found[i]) : Value{};
    }
    return r;
  }

  // Removes and returns up to n entries; see HashSet::extract.
  std::vector<std::pair<Key, Value>> extract(size_t n, ExtractOrder order = ExtractOrder::kArbitrary) {
    std::vector<uint64_t> keys;
    std::vector<Word> values;
    size_t got = 0;
    while (got < n) {
      const size_t room = std::min(n - got, std::max<size_t>(size() + 64, 1024));
      keys.resize(got + room);
      values.resize(got + room);
      const size_t k = impl_->extract(room, order, keys.data() + got, values.data() + got);
      got += k;
      if (k < room) break;
    }
    std::vector<std::pair<Key, Value>> out(got);
    for (size_t i = 0; i < got; ++i) out[i] = {KeyTraits<Key>::from_word(keys[i]), detail::word_cast<Value>(values[i])};
    return out;
  }

  std::vector<std::pair<Key, Value>> items() const {
    std::vector<std::pair<Key, Value>> out;
    out.reserve(size());
    for_each([&](Key k, Value v) { out.emplace_back(k, v); });
    return out;
  }
  std::vector<Key> keys() const {
    std::vector<Key> out;
    out.reserve(size());
    for_each([&](Key k, Value) { out.push_back(k); });
    return out;
  }
  void for_each(const std::function<void(Key, Value)>& fn) const {
    impl_->for_each([&](uint64_t k, Word v) { fn(KeyTraits<Key>::from_word(k), detail::word_cast<Value>(v)); });
  }
  void clear() { impl_->clear(); }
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
  ValidationReport validate() const { return impl_->validate(); }

  // Single keys, from any number of threads at once.
  Status insert_one(Key key, Value value) { return upsert_one(detail::UpsertMode::kInsert, key, value); }
  Status insert_or_assign_one(Key key, Value value) {
    return upsert_one(detail::UpsertMode::kInsertOrAssign, key, value);
  }
  Status assign_one(Key key, Value value) { return upsert_one(detail::UpsertMode::kAssign, key, value); }
  Status erase_one(Key key) { return impl_->erase_one(KeyTraits<Key>::to_word(key)); }
  std::optional<Value> find_one(Key key) const {
    Word w{};
    if (impl_->find_one(KeyTraits<Key>::to_word(key), &w) != Status::kFound) return std::nullopt;
    return detail::word_cast<Value>(w);
  }
  bool contains_one(Key key) const { return find_one(key).has_value(); }

  template <Layout L = Layout::kBuckets>
  MapView<Key, Value, L> view() {
    require(layout() == L, ErrorCode::kFailedPrecondition, "view: the table has another layout");
    if constexpr (L == Layout::kBuckets) {
      return MapView<Key, Value, L>(impl_->bucket_core(), impl_->view_counters());
    } else {
      return MapView<Key, Value, L>(impl_->paper_core(), impl_->view_counters());
    }
  }

  // CUDA backend, device arrays, asynchronous, no growth (see HashSet).
  void insert_device(const Key* keys, const Value* values, size_t n, Status* status, CUstream_st* stream = nullptr) {
    impl_->upsert_device(detail::UpsertMode::kInsert, detail::key_words(keys), reinterpret_cast<const Word*>(values), n,
                         status, stream);
  }
  void insert_or_assign_device(const Key* keys, const Value* values, size_t n, Status* status,
                               CUstream_st* stream = nullptr) {
    impl_->upsert_device(detail::UpsertMode::kInsertOrAssign, detail::key_words(keys),
                         reinterpret_cast<const Word*>(values), n, status, stream);
  }
  void erase_device(const Key* keys, size_t n, Status* status, CUstream_st* stream = nullptr) {
    impl_->erase_device(detail::key_words(keys), n, status, stream);
  }
  void find_device(const Key* keys, size_t n, Status* status, Value* values, CUstream_st* stream = nullptr) const {
    impl_->find_device(detail::key_words(keys), n, status, reinterpret_cast<Word*>(values), stream);
  }
  size_t extract_device(size_t n, ExtractOrder order, Key* keys, Value* values, CUstream_st* stream = nullptr) {
    return impl_->extract_device(n, order, detail::key_words(keys), reinterpret_cast<Word*>(values), stream);
  }

 private:
  std::vector<Status> upsert(detail::UpsertMode mode, std::span<const Key> keys, std::span<const Value> values) {
    detail::require_same_size(keys.size(), values.size(), "one value per key");
    std::vector<Status> status(keys.size());
    const detail::ValueWords<Value> words(values);
    impl_->upsert(mode, detail::key_words(keys.data()), words.data(), keys.size(), status.data());
    return status;
  }
  Status upsert_one(detail::UpsertMode mode, Key key, Value value) {
    return impl_->upsert_one(mode, KeyTraits<Key>::to_word(key), detail::word_cast<Word>(value));
  }

  std::unique_ptr<Impl> impl_;
};

}  // namespace slamcast::hashing

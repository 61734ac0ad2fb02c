#pragma once
// Helpers of the typed front ends (HashSet / HashMap).

#include <span>
#include <type_traits>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/error.h"
#include "slamcast/hashing/view.h"

namespace slamcast::hashing::detail {

template <class Key>
inline constexpr bool kSupportedKey = std::is_same_v<Key, uint64_t> || std::is_same_v<Key, BlockKey>;

// Both key types are one 64-bit word (BlockKey is standard-layout around its
// packed word), so key arrays are passed on without copying.
template <class Key>
const uint64_t* key_words(const Key* keys) {
  static_assert(sizeof(Key) == 8 && std::is_standard_layout_v<Key> && std::is_trivially_copyable_v<Key>);
  return reinterpret_cast<const uint64_t*>(keys);
}
template <class Key>
uint64_t* key_words(Key* keys) {
  return reinterpret_cast<uint64_t*>(keys);
}

// Host values as words: no copy when Value already is the word type.
template <class Value>
class ValueWords {
 public:
  using Word = ValueWord<Value>;
  explicit ValueWords(std::span<const Value> values) {
    if constexpr (std::is_same_v<Value, Word>) {
      data_ = values.data();
    } else {
      copy_.resize(values.size());
      for (size_t i = 0; i < values.size(); ++i) copy_[i] = word_cast<Word>(values[i]);
      data_ = copy_.data();
    }
  }
  const Word* data() const { return data_; }

 private:
  const Word* data_ = nullptr;
  std::vector<Word> copy_;
};

inline void require_same_size(size_t a, size_t b, const char* what) {
  require(a == b, ErrorCode::kInvalidArgument, what);
}

}  // namespace slamcast::hashing::detail

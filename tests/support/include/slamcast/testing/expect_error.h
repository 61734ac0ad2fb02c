#pragma once
// The tests' check for refused input: `fn` must throw slamcast::Error with `code` and a message
// that contains `fragment` (any message when it is empty).

#include <gtest/gtest.h>

#include <string>
#include <string_view>

#include "slamcast/core/error.h"

namespace slamcast::test_support {

template <class Fn>
void expect_error(Fn&& fn, ErrorCode code, std::string_view fragment = {}) {
  try {
    fn();
    ADD_FAILURE() << "no error thrown; expected " << to_string(code) << " mentioning '" << fragment << "'";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), code) << e.what();
    EXPECT_NE(std::string_view(e.what()).find(fragment), std::string_view::npos) << e.what();
  }
}

}  // namespace slamcast::test_support

#pragma once
// The Markdown tables the benchmarks print (and docs/BENCHMARKS.md quotes).

#include <initializer_list>
#include <string_view>

namespace slamcast::bench {

// Prints "| a | b |" and its separator row to stdout. align holds one character per column:
// 'r' right-aligns it ("---:"); any other character, or none, leaves it plain ("---").
void print_table_header(std::initializer_list<std::string_view> titles, std::string_view align = {});

}  // namespace slamcast::bench

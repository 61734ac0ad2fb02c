#include "slamcast/bench/table.h"

#include <cstdio>
#include <string>

namespace slamcast::bench {

void print_table_header(std::initializer_list<std::string_view> titles, std::string_view align) {
  std::string header = "|", separator = "|";
  size_t column = 0;
  for (std::string_view title : titles) {
    header.append(" ").append(title).append(" |");
    separator.append(column < align.size() && align[column] == 'r' ? "---:|" : "---|");
    ++column;
  }
  std::printf("%s\n%s\n", header.c_str(), separator.c_str());
}

}  // namespace slamcast::bench

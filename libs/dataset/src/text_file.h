#pragma once
// Line-oriented parsing of the small text files of dataset layouts, with errors
// that name the file and line.

#include <charconv>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "slamcast/core/error.h"

namespace slamcast::dataset::detail {

inline std::string quoted(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

inline std::string read_text_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    std::error_code ec;
    const bool exists = std::filesystem::exists(file, ec);
    throw_error(exists ? ErrorCode::kInvalidArgument : ErrorCode::kNotFound,
                (exists ? "cannot read " : "missing file ") + quoted(file));
  }
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

inline std::vector<std::string_view> split_whitespace(std::string_view line) {
  std::vector<std::string_view> tokens;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == ',')) ++i;
    const size_t start = i;
    while (i < line.size() && !(line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == ',')) ++i;
    if (i > start) tokens.push_back(line.substr(start, i - start));
  }
  return tokens;
}

// Calls fn(tokens, line_number) for every line that is not empty or a '#' comment.
template <class Fn>
void for_each_line(const std::string& text, Fn&& fn) {
  size_t line_number = 0;
  size_t pos = 0;
  while (pos <= text.size()) {
    const size_t end = std::min(text.find('\n', pos), text.size());
    ++line_number;
    std::string_view line(text.data() + pos, end - pos);
    const size_t hash = line.find('#');
    if (hash != std::string_view::npos) line = line.substr(0, hash);
    auto tokens = split_whitespace(line);
    if (!tokens.empty()) fn(tokens, line_number);
    if (end == text.size()) break;
    pos = end + 1;
  }
}

[[noreturn]] inline void throw_parse_error(const std::filesystem::path& file, size_t line, const std::string& what) {
  throw_error(ErrorCode::kInvalidArgument, quoted(file) + " line " + std::to_string(line) + ": " + what);
}

inline double parse_double(std::string_view token, const std::filesystem::path& file, size_t line) {
  double value = 0.0;
  const char* begin = token.data();
  if (!token.empty() && token.front() == '+') ++begin;
  const auto [ptr, ec] = std::from_chars(begin, token.data() + token.size(), value);
  if (ec != std::errc() || ptr != token.data() + token.size()) {
    throw_parse_error(file, line, "'" + std::string(token) + "' is not a number");
  }
  return value;
}

}  // namespace slamcast::dataset::detail

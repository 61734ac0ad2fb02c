#include "slamcast/rpc/address.h"

#include <charconv>

#include "slamcast/core/error.h"

namespace slamcast::rpc {

HostPort parse_host_port(std::string_view address) {
  const auto fail = [&](const char* why) -> HostPort {
    throw Error(ErrorCode::kInvalidArgument, "address '" + std::string(address) + "': " + why + " (want HOST:PORT)");
  };
  const size_t colon = address.rfind(':');
  if (colon == std::string_view::npos) return fail("no port");
  std::string_view host = address.substr(0, colon);
  const std::string_view port_text = address.substr(colon + 1);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  } else if (host.find(':') != std::string_view::npos) {
    return fail("IPv6 hosts need brackets");
  }
  if (host.empty()) return fail("empty host");
  int port = -1;
  const auto [end, ec] = std::from_chars(port_text.data(), port_text.data() + port_text.size(), port);
  if (port_text.empty() || ec != std::errc() || end != port_text.data() + port_text.size() || port < 0 ||
      port > 65535) {
    return fail("port must be a number in 0..65535");
  }
  return HostPort{std::string(host), port};
}

std::string format_host_port(std::string_view host, int port) {
  const bool ipv6 = host.find(':') != std::string_view::npos;
  std::string out;
  if (ipv6) out += '[';
  out += host;
  if (ipv6) out += ']';
  out += ':';
  out += std::to_string(port);
  return out;
}

}  // namespace slamcast::rpc

#pragma once
// HOST:PORT addresses of the --listen style flags. IPv6 hosts are bracketed ("[::1]:50051").

#include <string>
#include <string_view>

namespace slamcast::rpc {

struct HostPort {
  std::string host;  // without brackets
  int port = 0;      // 0..65535; 0 asks the system for a free port
};

// Throws Error(kInvalidArgument) for a missing or empty host, a missing, non-numeric or
// out-of-range port.
HostPort parse_host_port(std::string_view address);

// "host:port", brackets added around IPv6 hosts.
std::string format_host_port(std::string_view host, int port);

}  // namespace slamcast::rpc

#pragma once
// Which clients of a mutual-TLS server may call what: the rules of --tls-client-allow.
//
// A client CA vouches that a certificate is genuine, not that its holder may use every service
// (the CA may sign viewers' gateways, capture devices and operators alike). A rule is
//
//   [SCOPE=]PATTERN
//
// SCOPE       "pkg.Service" or "pkg.Service/Method": the rule applies to those calls only;
//             without a scope it applies to every call except grpc.health.v1.Health (probes
//             need a certificate of the client CA, not a listed identity).
// PATTERN     "dns:NAME" (a DNS subject alternative name), "uri:URI" (a URI SAN, e.g. a SPIFFE
//             id), "cn:NAME" (the subject's common name), or a bare NAME matching any of the
//             three. "*" matches any run of characters (dots and slashes too), so
//             "dns:*.slamcast.svc.cluster.local" admits every name of that namespace. DNS names
//             compare case-insensitively, URIs and common names exactly.
//
// A call to /S/M is checked against the rules scoped to S/M if there are any, else those
// scoped to S, else the unscoped ones; it is allowed when one of them matches, or when no rule
// applies at all. So "slamcast.v1.Ingest=dns:reconstruction.*" alone limits Ingest and leaves
// the other services open to every certificate of the client CA.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <grpcpp/security/auth_context.h>

namespace slamcast::rpc {

// The names of a peer's (client) certificate, from the connection's authentication context.
struct PeerIdentity {
  std::string common_name;
  std::vector<std::string> dns_names;
  std::vector<std::string> uris;

  static PeerIdentity from(const grpc::AuthContext& context);
  // "CN=alice, DNS:alice.example, URI:spiffe://x/alice" (or "no client certificate").
  std::string describe() const;
};

class ClientAllowList {
 public:
  ClientAllowList() = default;
  // Throws Error(kInvalidArgument) "<setting>: <why>" for a malformed rule.
  explicit ClientAllowList(const std::vector<std::string>& rules, std::string_view setting = "--tls-client-allow");

  bool empty() const { return rules_.empty(); }

  // nullopt when `peer` may call `method` ("/pkg.Service/Method"), else why not (for the
  // PERMISSION_DENIED status).
  std::optional<std::string> check(std::string_view method, const PeerIdentity& peer) const;

  // Why `rule` is malformed; nullopt when it is fine.
  static std::optional<std::string> rule_error(std::string_view rule);

 private:
  enum class Kind { kAny, kDns, kUri, kCommonName };
  struct Rule {
    std::string service;  // empty: unscoped
    std::string method;   // empty: every method of service
    Kind kind = Kind::kAny;
    std::string pattern;
  };
  static bool matches(const Rule& rule, const PeerIdentity& peer);

  std::vector<Rule> rules_;
};

}  // namespace slamcast::rpc

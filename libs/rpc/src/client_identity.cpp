#include "slamcast/rpc/client_identity.h"

#include <algorithm>
#include <cctype>

#include "slamcast/core/error.h"

namespace slamcast::rpc {
namespace {

constexpr std::string_view kHealthService = "grpc.health.v1.Health";

std::string lowercase(std::string_view text) {
  std::string out(text);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// `*` matches any run of characters; nothing else is special.
bool glob_match(std::string_view pattern, std::string_view text) {
  size_t p = 0, t = 0;
  size_t star = std::string_view::npos, star_text = 0;
  while (t < text.size()) {
    if (p < pattern.size() && pattern[p] == '*') {
      star = p++;
      star_text = t;
    } else if (p < pattern.size() && pattern[p] == text[t]) {
      ++p;
      ++t;
    } else if (star != std::string_view::npos) {
      p = star + 1;
      t = ++star_text;
    } else {
      return false;
    }
  }
  while (p < pattern.size() && pattern[p] == '*') ++p;
  return p == pattern.size();
}

bool is_identifier(std::string_view s, bool dots) {
  if (s.empty() || std::isdigit(static_cast<unsigned char>(s.front())) || s.front() == '.' || s.back() == '.') {
    return false;
  }
  return std::all_of(s.begin(), s.end(), [dots](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || (dots && c == '.');
  });
}

struct ParsedRule {
  std::string service, method, kind, pattern;
};

// Splits a rule; the error when it is malformed.
std::optional<std::string> parse_rule(std::string_view rule, ParsedRule& out) {
  std::string_view pattern = rule;
  const size_t equals = rule.find('=');
  // A '=' after a ':' belongs to the pattern (a URI's query).
  if (equals != std::string_view::npos && rule.substr(0, equals).find(':') == std::string_view::npos) {
    std::string_view scope = rule.substr(0, equals);
    pattern = rule.substr(equals + 1);
    if (!scope.empty() && scope.front() == '/') scope.remove_prefix(1);
    const size_t slash = scope.find('/');
    out.service = std::string(scope.substr(0, slash));
    if (slash != std::string_view::npos) out.method = std::string(scope.substr(slash + 1));
    if (!is_identifier(out.service, true) || (slash != std::string_view::npos && !is_identifier(out.method, false))) {
      return "'" + std::string(rule.substr(0, equals)) +
             "' is not a service (pkg.Service) or method (pkg.Service/Method) to scope a rule to";
    }
  }
  const size_t colon = pattern.find(':');
  if (colon != std::string_view::npos) {
    const std::string kind = lowercase(pattern.substr(0, colon));
    if (kind == "dns" || kind == "uri" || kind == "cn") {
      out.kind = kind;
      pattern.remove_prefix(colon + 1);
    }
  }
  if (pattern.empty()) return "'" + std::string(rule) + "' has no identity pattern (dns:NAME, uri:URI, cn:NAME or NAME)";
  out.pattern = std::string(pattern);
  return std::nullopt;
}

}  // namespace

PeerIdentity PeerIdentity::from(const grpc::AuthContext& context) {
  PeerIdentity peer;
  const auto text = [](const grpc::string_ref& value) { return std::string(value.data(), value.size()); };
  for (const auto& value : context.FindPropertyValues("x509_common_name")) peer.common_name = text(value);
  for (const auto& value : context.FindPropertyValues("peer_dns")) peer.dns_names.push_back(text(value));
  for (const auto& value : context.FindPropertyValues("peer_uri")) peer.uris.push_back(text(value));
  return peer;
}

std::string PeerIdentity::describe() const {
  std::string out;
  const auto add = [&out](std::string_view part) {
    if (!out.empty()) out += ", ";
    out += part;
  };
  if (!common_name.empty()) add("CN=" + common_name);
  for (const auto& name : dns_names) add("DNS:" + name);
  for (const auto& uri : uris) add("URI:" + uri);
  return out.empty() ? "no client certificate" : out;
}

std::optional<std::string> ClientAllowList::rule_error(std::string_view rule) {
  ParsedRule parsed;
  return parse_rule(rule, parsed);
}

ClientAllowList::ClientAllowList(const std::vector<std::string>& rules, std::string_view setting) {
  for (const std::string& text : rules) {
    ParsedRule parsed;
    if (auto error = parse_rule(text, parsed)) {
      throw Error(ErrorCode::kInvalidArgument, std::string(setting) + ": " + *error);
    }
    Rule rule;
    rule.service = std::move(parsed.service);
    rule.method = std::move(parsed.method);
    rule.kind = parsed.kind == "dns"  ? Kind::kDns
                : parsed.kind == "uri" ? Kind::kUri
                : parsed.kind == "cn"  ? Kind::kCommonName
                                       : Kind::kAny;
    rule.pattern = std::move(parsed.pattern);
    rules_.push_back(std::move(rule));
  }
}

bool ClientAllowList::matches(const Rule& rule, const PeerIdentity& peer) {
  if (rule.kind == Kind::kAny || rule.kind == Kind::kDns) {
    const std::string pattern = lowercase(rule.pattern);
    for (const auto& name : peer.dns_names) {
      if (glob_match(pattern, lowercase(name))) return true;
    }
  }
  if (rule.kind == Kind::kAny || rule.kind == Kind::kUri) {
    for (const auto& uri : peer.uris) {
      if (glob_match(rule.pattern, uri)) return true;
    }
  }
  if (rule.kind == Kind::kAny || rule.kind == Kind::kCommonName) {
    if (!peer.common_name.empty() && glob_match(rule.pattern, peer.common_name)) return true;
  }
  return false;
}

std::optional<std::string> ClientAllowList::check(std::string_view method, const PeerIdentity& peer) const {
  if (rules_.empty()) return std::nullopt;
  std::string_view path = method;
  if (!path.empty() && path.front() == '/') path.remove_prefix(1);
  const size_t slash = path.find('/');
  const std::string_view service = path.substr(0, slash);
  const std::string_view method_name = slash == std::string_view::npos ? std::string_view() : path.substr(slash + 1);

  // The most specific rules that apply: the method's, else the service's, else the server's.
  std::vector<const Rule*> applicable;
  const auto collect = [&](auto&& applies) {
    for (const Rule& rule : rules_) {
      if (applies(rule)) applicable.push_back(&rule);
    }
  };
  collect([&](const Rule& r) { return r.service == service && !r.method.empty() && r.method == method_name; });
  if (applicable.empty()) collect([&](const Rule& r) { return r.service == service && r.method.empty(); });
  if (applicable.empty() && service != kHealthService) collect([](const Rule& r) { return r.service.empty(); });
  if (applicable.empty()) return std::nullopt;
  for (const Rule* rule : applicable) {
    if (matches(*rule, peer)) return std::nullopt;
  }
  return "the client certificate (" + peer.describe() + ") may not call " + std::string(method) +
         ": no --tls-client-allow rule of this server admits it";
}

}  // namespace slamcast::rpc

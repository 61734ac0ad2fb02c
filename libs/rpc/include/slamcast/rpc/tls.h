#pragma once
// The PEM files of TLS settings, read and checked when a program starts: a wrong path or a file
// of the wrong kind stops it with a message naming the setting, instead of every handshake
// failing later with an opaque error. `setting` names the flag or option in those messages
// ("--tls-client-ca"; empty: the message alone); every failure is Error(kInvalidArgument).

#include <string>
#include <string_view>

namespace slamcast::rpc {

// The text of a PEM file holding at least one X.509 certificate (a CA bundle, a chain).
std::string read_pem_certificates(const std::string& path, std::string_view setting);

struct PemKeyPair {
  std::string certificate_chain;
  std::string private_key;
};

// A certificate chain and the private key of its first certificate (checked to belong to it).
PemKeyPair read_pem_key_pair(const std::string& certificate_path, std::string_view certificate_setting,
                             const std::string& key_path, std::string_view key_setting);

}  // namespace slamcast::rpc

#include "slamcast/rpc/tls.h"

#include <fstream>
#include <iterator>
#include <memory>

#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include "slamcast/core/error.h"

namespace slamcast::rpc {
namespace {

[[noreturn]] void fail(std::string_view setting, const std::string& message) {
  throw Error(ErrorCode::kInvalidArgument, setting.empty() ? message : std::string(setting) + ": " + message);
}

std::string read_file(const std::string& path, std::string_view setting) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(setting, "cannot read '" + path + "'");
  std::string text(std::istreambuf_iterator<char>(in), {});
  if (in.bad()) fail(setting, "cannot read '" + path + "'");
  return text;
}

using Bio = std::unique_ptr<BIO, decltype(&BIO_free)>;
using Certificate = std::unique_ptr<X509, decltype(&X509_free)>;
using Key = std::unique_ptr<EVP_PKEY, decltype(&EVP_PKEY_free)>;

Bio memory_bio(const std::string& text) {
  Bio bio(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())), BIO_free);
  if (!bio) throw Error(ErrorCode::kInternal, "OpenSSL BIO_new_mem_buf failed");
  return bio;
}

// The first certificate of `text`, null when it holds none. Leaves OpenSSL's error queue empty
// (gRPC's handshakes share the thread's queue).
Certificate first_certificate(const std::string& text) {
  Bio bio = memory_bio(text);
  Certificate certificate(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr), X509_free);
  ERR_clear_error();
  return certificate;
}

}  // namespace

std::string read_pem_certificates(const std::string& path, std::string_view setting) {
  std::string text = read_file(path, setting);
  if (!first_certificate(text)) fail(setting, "'" + path + "' holds no PEM certificate");
  return text;
}

PemKeyPair read_pem_key_pair(const std::string& certificate_path, std::string_view certificate_setting,
                             const std::string& key_path, std::string_view key_setting) {
  PemKeyPair pair;
  pair.certificate_chain = read_pem_certificates(certificate_path, certificate_setting);
  pair.private_key = read_file(key_path, key_setting);
  Bio bio = memory_bio(pair.private_key);
  // No passphrase callback: an encrypted key fails here instead of prompting on the terminal.
  Key key(PEM_read_bio_PrivateKey(bio.get(), nullptr, [](char*, int, int, void*) { return 0; }, nullptr),
          EVP_PKEY_free);
  ERR_clear_error();
  if (!key) fail(key_setting, "'" + key_path + "' holds no unencrypted PEM private key");
  const Certificate certificate = first_certificate(pair.certificate_chain);
  const bool matches = X509_check_private_key(certificate.get(), key.get()) == 1;
  ERR_clear_error();
  if (!matches) fail(key_setting, "'" + key_path + "' is not the key of the certificate '" + certificate_path + "'");
  return pair;
}

}  // namespace slamcast::rpc

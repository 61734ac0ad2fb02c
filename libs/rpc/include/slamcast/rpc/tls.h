#pragma once
// The PEM files of TLS settings, read and checked when a program starts: a wrong path or a file
// of the wrong kind stops it with a message naming the setting, instead of every handshake
// failing later with an opaque error. `setting` names the flag or option in those messages
// ("--tls-client-ca"; empty: the message alone); every failure is Error(kInvalidArgument).
//
// And the same files re-read while the program runs (certificate rotation, e.g. cert-manager
// renewing a mounted Kubernetes secret): TlsFileWatcher.

#include <chrono>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>

#include <grpcpp/security/tls_certificate_provider.h>

namespace slamcast::rpc {

// The text of a PEM file holding at least one X.509 certificate (a CA bundle, a chain); every
// certificate in it must parse (a truncated or half-written bundle fails here, not in handshakes).
std::string read_pem_certificates(const std::string& path, std::string_view setting);

struct PemKeyPair {
  std::string certificate_chain;
  std::string private_key;
};

// A certificate chain and the private key of its first certificate (checked to belong to it).
PemKeyPair read_pem_key_pair(const std::string& certificate_path, std::string_view certificate_setting,
                             const std::string& key_path, std::string_view key_setting);

// notAfter of the first certificate of a PEM text (epoch when there is none).
std::chrono::system_clock::time_point certificate_expiry(const std::string& pem_certificates);

// The TLS files of one side of a connection and the names of their settings (for messages).
struct TlsFiles {
  // Own certificate chain and private key (both or neither).
  std::string cert_file;
  std::string key_file;
  // Roots that verify the peer; empty: none watched (a server asking no client certificate, a
  // client using the system's roots).
  std::string ca_file;
  std::string cert_setting = "TLS certificate";
  std::string key_setting = "TLS key";
  std::string ca_setting = "TLS CA file";

  auto operator<=>(const TlsFiles&) const = default;
};

// One check of the files by a TlsFileWatcher that found them changed.
struct TlsReloadEvent {
  bool applied = false;   // true: new credentials are in use for new handshakes
  std::string error;      // why the new content was rejected (applied == false)
  // notAfter of the own certificate now in use (epoch when there is none).
  std::chrono::system_clock::time_point certificate_expiry;
};

// Watches TLS files and hands gRPC's FileWatcherCertificateProvider only content that passed
// the checks above: a rotated file that is broken (half-written, key of another certificate)
// is rejected with a warning and the last good credentials stay in use; once the files are
// good again they are taken. New handshakes use new credentials; open connections keep theirs.
//
// One watcher per distinct (files, interval) in a process, alive until the process ends (its
// thread is detached): gRPC's provider, kept by channels and servers that may outlive any owner
// of ours, reads the checked copies (anonymous in-memory files) for as long as it lives.
class TlsFileWatcher {
 public:
  // Checks the files now (throws what read_pem_certificates / read_pem_key_pair throw, with the
  // settings' names) and returns the process's watcher of them; interval > 0.
  static std::shared_ptr<TlsFileWatcher> watch(const TlsFiles& files, std::chrono::milliseconds interval);

  TlsFileWatcher(const TlsFileWatcher&) = delete;
  TlsFileWatcher& operator=(const TlsFileWatcher&) = delete;

  // For grpc::experimental::Tls{Server,Channel}CredentialsOptions: identity pair when
  // cert_file is set, roots when ca_file is set.
  std::shared_ptr<grpc::experimental::CertificateProviderInterface> provider() const { return provider_; }
  const TlsFiles& files() const { return files_; }
  // notAfter of the own certificate in use (epoch when there is none).
  std::chrono::system_clock::time_point certificate_expiry() const;

  // Called on the watcher's thread after every change of the files it noticed, applied or
  // rejected (a broken version is reported once, not at every check), until the returned handle
  // is destroyed (which waits for a running call). The listener must not block.
  using Listener = std::function<void(const TlsReloadEvent&)>;
  class Subscription {
   public:
    Subscription() = default;
    Subscription(Subscription&& other) noexcept;
    Subscription& operator=(Subscription&& other) noexcept;
    ~Subscription();

   private:
    friend class TlsFileWatcher;
    TlsFileWatcher* watcher_ = nullptr;
    std::list<Listener>::iterator entry_;
  };
  Subscription subscribe(Listener listener);

 private:
  TlsFileWatcher(TlsFiles files, std::chrono::milliseconds interval);
  void check();
  void report(const TlsReloadEvent& event);

  // An anonymous in-memory file whose /proc/self/fd path gRPC reads; publish() replaces its
  // content atomically (dup3 of a new file onto the same descriptor number).
  struct MemoryFile {
    int fd = -1;
    std::string text;
    int64_t mtime = 0;
    std::string path() const;
    void publish(std::string new_text);
  };

  const TlsFiles files_;
  const std::chrono::milliseconds interval_;
  MemoryFile identity_;  // private key followed by the certificate chain
  MemoryFile roots_;
  std::string identity_error_;  // the rejection last reported (each is reported once)
  std::string roots_error_;
  std::shared_ptr<grpc::experimental::CertificateProviderInterface> provider_;

  mutable std::mutex mutex_;  // expiry_
  std::chrono::system_clock::time_point expiry_;
  std::mutex listeners_mutex_;
  std::list<Listener> listeners_;
};

}  // namespace slamcast::rpc

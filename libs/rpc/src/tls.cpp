#include "slamcast/rpc/tls.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iterator>
#include <map>
#include <thread>
#include <utility>

#include <openssl/bio.h>
#include <openssl/crypto.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <spdlog/spdlog.h>

#include "slamcast/core/error.h"

namespace slamcast::rpc {
namespace {

// gRPC re-reads the checked in-memory copies this often (its minimum); reading a few KiB of
// memory per second costs nothing, and new files are in use at most this long after our check.
constexpr unsigned kGrpcRefreshSeconds = 1;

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

// How many certificates `text` holds (other PEM blocks are skipped, as gRPC does); -1 when one
// does not parse, e.g. a file cut short in the middle of a certificate.
int count_certificates(const std::string& text) {
  Bio bio = memory_bio(text);
  int count = 0;
  while (true) {
    Certificate certificate(PEM_read_bio_X509(bio.get(), nullptr, nullptr, nullptr), X509_free);
    if (!certificate) break;
    ++count;
  }
  const unsigned long error = ERR_peek_last_error();
  const bool clean_end = ERR_GET_LIB(error) == ERR_LIB_PEM && ERR_GET_REASON(error) == PEM_R_NO_START_LINE;
  ERR_clear_error();
  return clean_end ? count : -1;
}

}  // namespace

std::chrono::system_clock::time_point certificate_expiry(const std::string& pem_certificates) {
  const Certificate certificate = first_certificate(pem_certificates);
  std::tm tm{};
  if (!certificate || ASN1_TIME_to_tm(X509_get0_notAfter(certificate.get()), &tm) != 1) {
    ERR_clear_error();
    return {};
  }
  return std::chrono::system_clock::from_time_t(timegm(&tm));
}

std::string read_pem_certificates(const std::string& path, std::string_view setting) {
  std::string text = read_file(path, setting);
  const int count = count_certificates(text);
  if (count < 0) fail(setting, "'" + path + "' holds a PEM certificate that does not parse (cut short?)");
  if (count == 0) fail(setting, "'" + path + "' holds no PEM certificate");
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

// --- TlsFileWatcher ---------------------------------------------------------------------------

std::string TlsFileWatcher::MemoryFile::path() const { return "/proc/self/fd/" + std::to_string(fd); }

void TlsFileWatcher::MemoryFile::publish(std::string new_text) {
  const int file = memfd_create("slamcast-tls", MFD_CLOEXEC);
  if (file < 0) throw Error(ErrorCode::kInternal, std::string("memfd_create failed: ") + std::strerror(errno));
  size_t written = 0;
  while (written < new_text.size()) {
    const ssize_t n = ::write(file, new_text.data() + written, new_text.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      ::close(file);
      throw Error(ErrorCode::kInternal, std::string("writing a TLS copy failed: ") + std::strerror(errno));
    }
    written += static_cast<size_t>(n);
  }
  // gRPC reads the key and the chain (both from this file) one after the other and retries when
  // the modification time (whole seconds) changed in between: every version gets a later one.
  mtime = std::max<int64_t>(std::time(nullptr), mtime + 1);
  const timespec times[2] = {{0, UTIME_OMIT}, {static_cast<time_t>(mtime), 0}};
  futimens(file, times);
  if (fd < 0) {
    fd = file;
  } else {
    const int replaced = dup3(file, fd, O_CLOEXEC);
    ::close(file);
    if (replaced < 0) throw Error(ErrorCode::kInternal, std::string("dup3 failed: ") + std::strerror(errno));
  }
  text = std::move(new_text);
}

namespace {

struct CheckedIdentity {
  std::string text;  // key, then chain: one file, so that gRPC never pairs a key with another chain
  std::chrono::system_clock::time_point expiry;
};

// The watchers' checks stop when the process exits: an atexit handler registered after OpenSSL's
// and spdlog's set-up (so it runs before their clean-up) waits for a check in progress and lets
// no other start.
struct ExitGuard {
  std::mutex mutex;
  bool exiting = false;
};

ExitGuard& exit_guard() {
  static ExitGuard* guard = [] {
    OPENSSL_init_crypto(0, nullptr);
    spdlog::default_logger_raw();
    auto* g = new ExitGuard;  // never destroyed: detached threads use it until the end
    std::atexit([] {
      std::lock_guard lock(exit_guard().mutex);
      exit_guard().exiting = true;
    });
    return g;
  }();
  return *guard;
}

CheckedIdentity check_identity(const TlsFiles& files) {
  PemKeyPair pair = read_pem_key_pair(files.cert_file, files.cert_setting, files.key_file, files.key_setting);
  CheckedIdentity identity;
  identity.expiry = certificate_expiry(pair.certificate_chain);
  identity.text = std::move(pair.private_key);
  if (!identity.text.empty() && identity.text.back() != '\n') identity.text += '\n';
  identity.text += pair.certificate_chain;
  return identity;
}

}  // namespace

std::shared_ptr<TlsFileWatcher> TlsFileWatcher::watch(const TlsFiles& files, std::chrono::milliseconds interval) {
  if (interval.count() <= 0) throw Error(ErrorCode::kInvalidArgument, "a TLS reload interval must be > 0");
  if (files.cert_file.empty() != files.key_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument, files.cert_setting + " and " + files.key_setting + " go together");
  }
  if (files.cert_file.empty() && files.ca_file.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "no TLS files to watch");
  }
  // Checked for every caller: a program starting with broken files stops, even when another part
  // of it watches the same files already.
  if (!files.cert_file.empty()) check_identity(files);
  if (!files.ca_file.empty()) read_pem_certificates(files.ca_file, files.ca_setting);

  // Never destroyed (see the header): gRPC may read the copies until the process ends.
  static auto* mutex = new std::mutex;
  static auto* watchers = new std::map<std::pair<TlsFiles, int64_t>, std::shared_ptr<TlsFileWatcher>>;
  std::lock_guard lock(*mutex);
  auto& watcher = (*watchers)[{files, interval.count()}];
  if (!watcher) {
    watcher.reset(new TlsFileWatcher(files, interval));
    ExitGuard& guard = exit_guard();
    std::thread([w = watcher.get(), &guard] {
      while (true) {
        std::this_thread::sleep_for(w->interval_);
        std::lock_guard exit_lock(guard.mutex);
        if (guard.exiting) return;
        try {
          w->check();
        } catch (const std::exception& e) {
          spdlog::error("checking the TLS files failed: {}", e.what());
        }
      }
    }).detach();
  }
  return watcher;
}

TlsFileWatcher::TlsFileWatcher(TlsFiles files, std::chrono::milliseconds interval)
    : files_(std::move(files)), interval_(interval) {
  if (!files_.cert_file.empty()) {
    CheckedIdentity identity = check_identity(files_);
    expiry_ = identity.expiry;
    identity_.publish(std::move(identity.text));
  }
  if (!files_.ca_file.empty()) roots_.publish(read_pem_certificates(files_.ca_file, files_.ca_setting));
  using grpc::experimental::FileWatcherCertificateProvider;
  if (files_.cert_file.empty()) {
    provider_ = std::make_shared<FileWatcherCertificateProvider>(roots_.path(), kGrpcRefreshSeconds);
  } else if (files_.ca_file.empty()) {
    provider_ = std::make_shared<FileWatcherCertificateProvider>(identity_.path(), identity_.path(), kGrpcRefreshSeconds);
  } else {
    provider_ = std::make_shared<FileWatcherCertificateProvider>(identity_.path(), identity_.path(), roots_.path(),
                                                                 kGrpcRefreshSeconds);
  }
}

std::chrono::system_clock::time_point TlsFileWatcher::certificate_expiry() const {
  std::lock_guard lock(mutex_);
  return expiry_;
}

void TlsFileWatcher::check() {
  if (!files_.cert_file.empty()) {
    try {
      CheckedIdentity identity = check_identity(files_);
      identity_error_.clear();
      if (identity.text != identity_.text) {
        identity_.publish(std::move(identity.text));
        {
          std::lock_guard lock(mutex_);
          expiry_ = identity.expiry;
        }
        const std::time_t expires = std::chrono::system_clock::to_time_t(identity.expiry);
        char when[32];
        std::strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S UTC", std::gmtime(&expires));
        spdlog::info("TLS certificate {} reloaded (valid until {}): new connections use it", files_.cert_file, when);
        report({true, "", identity.expiry});
      }
    } catch (const Error& e) {
      if (e.what() != identity_error_) {
        identity_error_ = e.what();
        spdlog::warn("rotated TLS certificate rejected, the last good one stays in use: {}", identity_error_);
        report({false, identity_error_, certificate_expiry()});
      }
    }
  }
  if (!files_.ca_file.empty()) {
    try {
      std::string roots = read_pem_certificates(files_.ca_file, files_.ca_setting);
      roots_error_.clear();
      if (roots != roots_.text) {
        roots_.publish(std::move(roots));
        spdlog::info("TLS roots {} reloaded: new connections verify peers with them", files_.ca_file);
        report({true, "", certificate_expiry()});
      }
    } catch (const Error& e) {
      if (e.what() != roots_error_) {
        roots_error_ = e.what();
        spdlog::warn("rotated TLS roots rejected, the last good ones stay in use: {}", roots_error_);
        report({false, roots_error_, certificate_expiry()});
      }
    }
  }
}

void TlsFileWatcher::report(const TlsReloadEvent& event) {
  std::lock_guard lock(listeners_mutex_);
  for (const Listener& listener : listeners_) listener(event);
}

TlsFileWatcher::Subscription TlsFileWatcher::subscribe(Listener listener) {
  std::lock_guard lock(listeners_mutex_);
  Subscription subscription;
  subscription.watcher_ = this;
  subscription.entry_ = listeners_.insert(listeners_.end(), std::move(listener));
  return subscription;
}

TlsFileWatcher::Subscription::Subscription(Subscription&& other) noexcept
    : watcher_(std::exchange(other.watcher_, nullptr)), entry_(other.entry_) {}

TlsFileWatcher::Subscription& TlsFileWatcher::Subscription::operator=(Subscription&& other) noexcept {
  if (this != &other) {
    Subscription old(std::move(*this));
    watcher_ = std::exchange(other.watcher_, nullptr);
    entry_ = other.entry_;
  }
  return *this;
}

TlsFileWatcher::Subscription::~Subscription() {
  if (watcher_ == nullptr) return;
  std::lock_guard lock(watcher_->listeners_mutex_);
  watcher_->listeners_.erase(entry_);
}

}  // namespace slamcast::rpc

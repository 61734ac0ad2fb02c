#pragma once
// Helpers of the rpc tests: temporary files, a plain-socket HTTP GET, self-signed TLS
// certificates, and child processes with a readable stdout.

#include <sys/types.h>

#include <chrono>
#include <optional>
#include <string>
#include <vector>

namespace slamcast::test {

// A fresh directory, removed with its content at destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::string& path() const { return path_; }
  // Writes `content` to path()/name and returns the full path.
  std::string write(const std::string& name, const std::string& content) const;
  // The same through a temporary file renamed over path()/name: readers see the old or the new
  // content, never a part (how a rotated secret should be written).
  std::string replace(const std::string& name, const std::string& content) const;

 private:
  std::string path_;
};

struct HttpResponse {
  int status = 0;
  std::string body;
};

// HTTP/1.0 GET on a new connection; throws std::runtime_error on socket errors.
HttpResponse http_get(const std::string& host, int port, const std::string& path);

// Finds `name{labels} value` (labels as they appear, "" for none) in Prometheus text format;
// nullopt when the series is absent.
std::optional<double> prometheus_value(const std::string& text, const std::string& name,
                                       const std::string& labels = "");

struct Certificate {
  std::string cert_pem;
  std::string key_pem;
};

// A self-signed certificate for "localhost" and 127.0.0.1 (EC P-256, valid one day).
Certificate make_self_signed_certificate();

// A certificate authority of its own (self-signed, EC P-256, valid one day) and the leaf
// certificates it signs: for "localhost" and 127.0.0.1 (or the given subject alternative names,
// OpenSSL's syntax: "DNS:a.example,URI:spiffe://x/a"), fit for a server or a client (mutual
// TLS). Every certificate gets a new serial number.
class CertificateAuthority {
 public:
  explicit CertificateAuthority(const std::string& name = "slamcast test CA");
  // The CA's certificate: the roots a peer trusts.
  const std::string& cert_pem() const { return own_.cert_pem; }
  Certificate issue(const std::string& common_name,
                    const std::string& subject_alt_names = "DNS:localhost,IP:127.0.0.1") const;

 private:
  Certificate own_;
};

// A child process whose stdout (stderr stays inherited) is read line by line; extra_env
// ("NAME=value") is added to the inherited environment and overrides variables of that name.
class Subprocess {
 public:
  explicit Subprocess(const std::vector<std::string>& argv, const std::vector<std::string>& extra_env = {});
  ~Subprocess();  // kills the child if it is still running

  // The next stdout line without its newline; nullopt at end of file or timeout.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // Reads lines until one starts with `prefix`; returns the rest of it.
  std::optional<std::string> wait_for_line(const std::string& prefix,
                                           std::chrono::milliseconds timeout = std::chrono::seconds(20));
  void signal(int signo);
  // Exit code (128 + signal when killed by one); nullopt on timeout.
  std::optional<int> wait(std::chrono::milliseconds timeout = std::chrono::seconds(20));
  // Everything read from stdout so far.
  const std::string& output() const { return all_; }

 private:
  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  std::string buffer_;
  std::string all_;
  std::optional<int> exit_code_;
};

// Runs a command to completion; returns exit code and stdout.
struct CommandResult {
  int exit_code = -1;
  std::string out;
};
CommandResult run_command(const std::vector<std::string>& argv, const std::vector<std::string>& extra_env = {});

}  // namespace slamcast::test

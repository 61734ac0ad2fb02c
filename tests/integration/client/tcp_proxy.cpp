#include "tcp_proxy.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <memory>
#include <stdexcept>

namespace slamcast::test {

TcpProxy::TcpProxy(int target_port) : target_port_(target_port) {
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
  int one = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(listen_fd_, 64) != 0) {
    throw std::runtime_error("proxy: cannot listen");
  }
  socklen_t len = sizeof addr;
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  if (::pipe(wake_) != 0) throw std::runtime_error("proxy: pipe");
  acceptor_ = std::thread([this] { accept_loop(); });
}

TcpProxy::~TcpProxy() {
  stopping_ = true;
  (void)!::write(wake_[1], "x", 1);
  acceptor_.join();
  cut();
  ::close(listen_fd_);
  ::close(wake_[0]);
  ::close(wake_[1]);
}

void TcpProxy::accept_loop() {
  while (!stopping_) {
    pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
    if (::poll(fds, 2, -1) <= 0) continue;
    if (fds[1].revents != 0) return;
    const int client = ::accept(listen_fd_, nullptr, nullptr);
    if (client < 0) continue;
    if (refusing_) {
      ::close(client);
      continue;
    }
    const int server = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(static_cast<uint16_t>(target_port_));
    if (::connect(server, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      ::close(server);
      ::close(client);
      continue;
    }
    int one = 1;
    ::setsockopt(client, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ::setsockopt(server, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ++accepted_;
    auto pipe = std::make_unique<Pipe>();
    pipe->client = client;
    pipe->server = server;
    Pipe* raw = pipe.get();
    std::lock_guard lock(mutex_);
    const std::chrono::milliseconds delay(handshake_delay_ms_.load());
    pipe->thread = std::thread([raw, delay] { relay(raw, delay); });
    pipes_.push_back(std::move(pipe));
  }
}

void TcpProxy::relay(Pipe* pipe, std::chrono::milliseconds delay) {
  const auto start = std::chrono::steady_clock::now() + delay;
  while (!pipe->closed && std::chrono::steady_clock::now() < start) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  char buffer[64 * 1024];
  while (!pipe->closed) {
    pollfd fds[2] = {{pipe->client, POLLIN, 0}, {pipe->server, POLLIN, 0}};
    if (::poll(fds, 2, 50) < 0) break;
    bool broken = false;
    for (int i = 0; i < 2 && !broken; ++i) {
      if (fds[i].revents == 0) continue;
      const ssize_t n = ::read(fds[i].fd, buffer, sizeof buffer);
      if (n <= 0) {
        broken = true;
        break;
      }
      const int to = i == 0 ? pipe->server : pipe->client;
      for (ssize_t sent = 0; sent < n;) {
        const ssize_t w = ::send(to, buffer + sent, static_cast<size_t>(n - sent), MSG_NOSIGNAL);
        if (w <= 0) {
          broken = true;
          break;
        }
        sent += w;
      }
    }
    if (broken) break;
  }
  ::shutdown(pipe->client, SHUT_RDWR);
  ::shutdown(pipe->server, SHUT_RDWR);
}

size_t TcpProxy::cut() {
  std::vector<std::unique_ptr<Pipe>> pipes;
  {
    std::lock_guard lock(mutex_);
    pipes.swap(pipes_);
  }
  for (auto& p : pipes) {
    p->closed = true;
    ::shutdown(p->client, SHUT_RDWR);
    ::shutdown(p->server, SHUT_RDWR);
  }
  for (auto& p : pipes) {
    p->thread.join();
    ::close(p->client);
    ::close(p->server);
  }
  return pipes.size();
}

}  // namespace slamcast::test

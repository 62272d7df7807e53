#include "ballu/sync/socket_io.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <vector>

#include "ballu/bus/clock.hpp"

namespace ballu::sync {

std::string errno_text(int err) {
  std::string s = std::strerror(err);
  if (!s.empty()) s[0] = static_cast<char>(std::tolower(static_cast<unsigned char>(s[0])));
  return s;
}

bool send_all(int fd, const std::byte* p, size_t n) {
  while (n > 0) {
    const ssize_t k = ::send(fd, p, n, MSG_NOSIGNAL);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return false;
    p += k;
    n -= static_cast<size_t>(k);
  }
  return true;
}

bool wait_readable(int fd, int64_t deadline_ns, const std::atomic<bool>* stop) {
  for (;;) {
    if (stop != nullptr && stop->load()) return false;
    const int64_t left = deadline_ns - bus::monotonic_ns();
    if (left <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    const int r = ::poll(&p, 1, static_cast<int>(std::min<int64_t>(left / 1'000'000 + 1, 100)));
    if (r > 0) return true;
    if (r < 0 && errno != EINTR) return false;
  }
}

int tcp_socket() {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd >= 0) {
    const int one = 1;
    ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ::setsockopt(fd, SOL_SOCKET, SO_KEEPALIVE, &one, sizeof one);
  }
  return fd;
}

void set_nodelay(int fd) {
  const int one = 1;
  ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
}

void set_keepalive(int fd, int idle_s, int interval_s, int count) {
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_KEEPALIVE, &one, sizeof one);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPIDLE, &idle_s, sizeof idle_s);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPINTVL, &interval_s, sizeof interval_s);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPCNT, &count, sizeof count);
}

std::optional<sockaddr_in> resolve(const std::string& host, uint16_t port, std::string& why) {
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  const int rc = ::getaddrinfo(host.c_str(), nullptr, &hints, &res);
  if (rc != 0 || res == nullptr) {
    why = "cannot resolve '" + host + "': " + gai_strerror(rc);
    return std::nullopt;
  }
  sockaddr_in a{};
  std::memcpy(&a, res->ai_addr, sizeof a);
  a.sin_port = htons(port);
  ::freeaddrinfo(res);
  return a;
}

int connect_tcp(const std::string& host, uint16_t port, double timeout_s, std::string& why) {
  const auto addr = resolve(host, port, why);
  if (!addr) return -1;
  const std::string where = host + ":" + std::to_string(port);
  const int fd = tcp_socket();
  if (fd < 0) {
    why = "cannot make a socket: " + errno_text(errno);
    return -1;
  }
  const int flags = ::fcntl(fd, F_GETFL);
  ::fcntl(fd, F_SETFL, flags | O_NONBLOCK);
  int err = 0;
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&*addr), sizeof *addr) != 0) {
    err = errno;
    if (err == EINPROGRESS) {
      const int64_t deadline = bus::monotonic_ns() + static_cast<int64_t>(std::llround(timeout_s * 1e9));
      for (;;) {
        const int64_t left = deadline - bus::monotonic_ns();
        if (left <= 0) {
          ::close(fd);
          why = "connecting to " + where + " timed out";
          return -1;
        }
        pollfd p{fd, POLLOUT, 0};
        const int r = ::poll(&p, 1, static_cast<int>(left / 1'000'000 + 1));
        if (r < 0 && errno == EINTR) continue;
        if (r > 0) break;
        if (r < 0) {
          err = errno;
          break;
        }
      }
      if (err == EINPROGRESS) {
        socklen_t len = sizeof err;
        if (::getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len) != 0) err = errno;
      }
    }
  }
  if (err != 0) {
    ::close(fd);
    why = "cannot connect to " + where + ": " + errno_text(err);
    return -1;
  }
  ::fcntl(fd, F_SETFL, flags);
  return fd;
}

std::optional<SecureChannel> run_handshake(int fd, Handshake& hs, FrameReader& reader, int64_t deadline_ns,
                                           const std::atomic<bool>* stop, std::string& why,
                                           IoCounters counters) {
  std::vector<std::byte> buf(64 * 1024);
  auto flush = [&] {
    for (const auto& f : hs.outgoing()) {
      std::vector<std::byte> wire;
      append_frame(wire, f);
      if (!send_all(fd, wire.data(), wire.size())) return false;
      if (counters.bytes_sent) *counters.bytes_sent += wire.size();
    }
    return true;
  };
  if (!flush()) {
    why = "send failed during the handshake: " + errno_text(errno);
    return std::nullopt;
  }
  while (hs.status() == HandshakeStatus::kContinue) {
    if (!wait_readable(fd, deadline_ns, stop)) {
      why = stop != nullptr && stop->load() ? "stopping" : "handshake timed out";
      return std::nullopt;
    }
    const ssize_t n = ::recv(fd, buf.data(), buf.size(), 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      why = "the peer closed the connection during the handshake (it refused us?)";
      return std::nullopt;
    }
    if (counters.bytes_received) *counters.bytes_received += static_cast<uint64_t>(n);
    if (reader.push({buf.data(), static_cast<size_t>(n)}) != FrameStatus::kOk) {
      why = "handshake refused: " + reader.error();
      return std::nullopt;
    }
    while (hs.status() == HandshakeStatus::kContinue) {
      auto f = reader.pop();
      if (!f) break;
      if (hs.receive(*f) == HandshakeStatus::kFailed) break;
      if (!flush()) {
        why = "send failed during the handshake: " + errno_text(errno);
        return std::nullopt;
      }
    }
  }
  if (hs.status() != HandshakeStatus::kDone) {
    why = "handshake failed: " + hs.error();
    return std::nullopt;
  }
  return SecureChannel(hs.keys());
}

}  // namespace ballu::sync

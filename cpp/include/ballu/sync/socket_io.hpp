// The sync link's socket plumbing, shared by the daemon (daemon.hpp) and the control client
// (control_client.hpp): blocking sends, deadline waits, TCP options, name resolution, a connect with a
// timeout, and the handshake (handshake.hpp) driven over a connected socket.
//
// Every function reports failure as a false/nullopt with a sentence in `why` (errno's text in lower case:
// "cannot connect to 10.0.0.2:7447: connection refused"); none throws for a network error.
#pragma once

#include <netinet/in.h>

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>

#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/secure_channel.hpp"

namespace ballu::sync {

// strerror(err) with its first letter in lower case, for messages that go on after a colon.
std::string errno_text(int err);

// Sends all n bytes (MSG_NOSIGNAL, retrying on EINTR); false on an error (errno set) or a closed socket.
bool send_all(int fd, const std::byte* p, size_t n);

// Waits until fd is readable (or has an error / a hang-up to report), the deadline (CLOCK_MONOTONIC ns) passes
// or *stop is set (checked every 100 ms; stop may be null). True when readable.
bool wait_readable(int fd, int64_t deadline_ns, const std::atomic<bool>* stop = nullptr);

// A TCP socket with TCP_NODELAY and SO_KEEPALIVE (SOCK_CLOEXEC); -1 with errno on failure.
int tcp_socket();
// Sets TCP_NODELAY on an accepted socket.
void set_nodelay(int fd);
// Kernel keepalive probes after `idle_s` of silence, every `interval_s`, `count` times: a vanished peer of an
// idle connection (a control session waiting for its user) is noticed in idle + interval × count seconds.
void set_keepalive(int fd, int idle_s, int interval_s, int count);

// An IPv4 address for host (a name or a dotted quad) and port.
std::optional<sockaddr_in> resolve(const std::string& host, uint16_t port, std::string& why);

// Connects a new tcp_socket() to host:port within timeout_s; the connected fd, or -1 with `why`.
int connect_tcp(const std::string& host, uint16_t port, double timeout_s, std::string& why);

struct IoCounters {
  std::atomic<uint64_t>* bytes_sent = nullptr;      // may be null
  std::atomic<uint64_t>* bytes_received = nullptr;  // may be null
};

// Runs `hs` over the connected socket until it is done, failed, the deadline passes or *stop is set. On
// success the session's secure channel; `reader` then holds whatever the peer sent after its AUTH (its stream
// header, maybe more), to be drained before the next recv(). On failure nullopt and `why`: "handshake timed
// out", "handshake failed: <the handshake's error>", "the peer closed the connection during the handshake
// (it refused us?)", ...
std::optional<SecureChannel> run_handshake(int fd, Handshake& hs, FrameReader& reader, int64_t deadline_ns,
                                           const std::atomic<bool>* stop, std::string& why,
                                           IoCounters counters = {});

}  // namespace ballu::sync

// The client end of a control session (daemon.hpp): a byte tunnel to the robot's agent through the sync
// link's authentication and encryption, for `ballu-rt status|up|stop|restart|logs --host ROBOT`.
//
//   ControlClient c("robot.local", 7447, "/home/me/.config/ballu-rt/sync.key", 5.0);  // connect + handshake
//   c.send(request_bytes);
//   auto got = c.recv(2.0);   // nullopt: timeout; empty: the agent closed its end; else the bytes that came
//
// The bytes are the agent's protocol (JSON lines, not this library's business): the daemon relays them as
// they come, in pieces of any size (CONTROL messages, messages.hpp), so recv() returns whatever arrived, to
// be reassembled by the caller. Every failure is a LinkError with the reason: the key file refused, "cannot
// connect to H:P: connection refused", "handshake timed out", "handshake failed: authentication failed
// (wrong key, or not a ballu-rt peer)", "handshake failed: this daemon does not offer control (no
// --control-socket)", the daemon's CONTROL_ERROR ("the robot's agent is not running (PATH: connection
// refused)"), "the daemon closed the connection" (without a CONTROL_END: it died, or the link broke).
//
// send() and recv() may be called from two threads at once (one each); not two recv()s at once.
#pragma once

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballu/sync/frame.hpp"
#include "ballu/sync/secure_channel.hpp"

namespace ballu::sync {

class LinkError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ControlClient {
 public:
  // Connects (TCP_NODELAY) and runs the handshake as a control client, each within timeout_s. Throws LinkError.
  ControlClient(const std::string& host, uint16_t port, const std::string& key_file, double timeout_s = 5.0);
  ControlClient(const ControlClient&) = delete;
  ControlClient& operator=(const ControlClient&) = delete;
  ~ControlClient();

  // Sends bytes to the agent (in CONTROL messages of at most kMaxPlaintext − 1 bytes). An empty span sends
  // nothing. Throws LinkError (closed, or the link broke).
  void send(std::span<const std::byte> data);
  // What arrived within timeout_s (at least 1 byte), or an empty vector once the agent closed its end (and
  // every later call), or nullopt on a timeout. Throws LinkError for the daemon's error or a broken link.
  std::optional<std::vector<std::byte>> recv(double timeout_s);
  // Ends the session (a final CONTROL_END, then the connection is closed). Idempotent; send()/recv() after it
  // throw LinkError("the control link is closed").
  void close() noexcept;
  bool closed() const noexcept;

 private:
  // Opens the frames buffered in reader_ into pending_; true if a message ended the stream (end_ or error_).
  void drain();

  mutable std::mutex send_mutex_, recv_mutex_;
  int fd_ = -1;
  std::optional<SecureChannel> ch_;
  FrameReader reader_;
  bool have_header_ = false;
  bool end_ = false;     // CONTROL_END received: recv() returns empty
  std::string error_;    // a CONTROL_ERROR or a refused frame: recv() throws it
  std::vector<std::byte> pending_;
  std::string where_;
};

}  // namespace ballu::sync

// ballu-syncd: mirrors configured channels between this host's bus and another host's, over one TCP
// connection, authenticated and encrypted (handshake.hpp, secure_channel.hpp), resilient.
//
// Roles: the robot listens (server), the workstation connects (client). Each side sends its `send` channels and
// receives its `recv` channels; both declare all of them in the HELLO, so a schema difference in any mirrored
// channel fails the handshake naming the channel and field.
//
// A session: TCP (TCP_NODELAY), the handshake, each side's secretstream header, then RESUME for every channel
// this side receives (its head + 1: a stream resumes exactly where it stopped, mirror.hpp; a sender sends
// nothing on a channel before its RESUME), then:
//   - one sender thread per sent channel: waits on its bus channel, turns what is new into DATA messages;
//   - one receiver thread: frames → open → messages; DATA into the bus (Writer::write_at), RESUME repositions a
//     sender, PING is answered with PONG, PONG gives the round trip and the clock offset;
//   - the main thread: a PING every heartbeat, the node's heartbeat on the bus (`node_<name>`), the `link`
//     record, and the session's liveness: nothing received for `link_timeout_s` ends the session (a stalled
//     link is lost, not waited for).
// Any failure (a refused handshake, a tampered frame, a reset, a timeout) ends the session with a log line
// naming why; the next one starts after a backoff that doubles up to `backoff_max_s`.
//
// Times: a mirrored record is written with the sender's publish time translated into this host's clock with
// the link's offset estimate (t − offset), so "now − t" — a command's age for the servo watchdog, a sample's
// age for an estimator — means the same on both hosts; the offset itself is on the `link` channel.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

namespace ballu::sync {

struct DaemonConfig {
  std::string ns;                  // this host's bus namespace
  std::string name = "sync";       // heartbeat channel node_<name>
  bool server = true;              // listen (robot) or connect (workstation)
  std::string host = "127.0.0.1";  // listen address / peer address
  uint16_t port = 7447;
  std::string key_file;
  std::vector<std::string> send, recv;  // channels this side sends / receives
  double heartbeat_s = 0.2;
  double link_timeout_s = 1.0;
  double backoff_s = 0.2, backoff_max_s = 5.0;
  double handshake_timeout_s = 5.0;
  std::string link_channel = "link";  // "" : no link record
  bool quiet = false;
};

// Runs until `stop` is set (SIGTERM/SIGINT in ballu-syncd). Returns 0, or 2 for a configuration error (a
// channel not on the bus, a key file refused), printed on stderr.
int run_daemon(const DaemonConfig& cfg, const std::atomic<bool>& stop);

}  // namespace ballu::sync

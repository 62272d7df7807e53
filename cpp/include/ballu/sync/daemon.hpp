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
// The server runs every accepted connection on a thread of its own (accepting and handshaking are never held
// up by a running session): several control sessions at once, beside one mirror session. A new mirror session
// while one runs: the newest wins (the peer reconnected; the old connection is likely dead), and the old one
// ends with the log line "replaced by a newer session from the peer".
//
// Renamed channels: a route "from=to" names a channel on both ends: `--recv events=robot_events` receives the
// peer's `events` (the wire name: the sender's channel name, in the HELLO and the channel ids) into the local
// channel `robot_events`; `--send local=wire` sends a local channel under another name. The schemas compared
// are the wire channel's and the local channel's (the same fields, kind and capacity).
//
// A recreated sender bus (its supervisor restarted, numbers from 1 again): the HELLO carries the sender's bus
// epoch; the receiver, seeing a new one, maps the new numbers after its head (epoch_store.hpp), so the new
// records are written, not dropped as duplicates. No loss is counted for the switch: what the old bus held and
// never crossed is not known to anyone any more (the sender's bus is gone), and a made-up count would make
// the loss counters lie; the log line "the peer's bus was recreated" marks it. This daemon's own bus removed
// or replaced under it: the session ends, and the daemon attaches to the new one when it is there.
//
// Control sessions (`--control-socket PATH`, server only): a client that asks for a control session
// (ControlClient, control_client.hpp: `ballu-rt status --host ROBOT`) declares no channels; the daemon
// connects to the Unix stream socket PATH (the robot's agent) and relays bytes both ways (CONTROL messages)
// until either side closes: the agent's close is a CONTROL_END, the client's close closes the socket. If PATH
// cannot be connected the client gets a CONTROL_ERROR "the robot's agent is not running (PATH: connection
// refused)". Control connections have kernel keepalives (a vanished client is noticed within ~15 s). A
// daemon with a control socket and no channels is control-only: no namespace, no bus, no heartbeat, no
// link record; a mirror peer is refused with "this daemon serves control sessions only" (and a control
// client by a daemon without --control-socket with "this daemon does not offer control (no
// --control-socket)").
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

// One mirrored channel: its name on this host's bus and on the wire (the sender's name).
struct Route {
  std::string local, wire;
  bool operator==(const Route&) const = default;
};
// "name" or "from=to" (from → to in the direction the data flows): sending, from is local and to the wire
// name; receiving, from is the wire name and to the local one. Throws bus::Error(kInvalidArgument).
Route parse_route(const std::string& spec, bool receiving);

struct DaemonConfig {
  std::string ns;                  // this host's bus namespace ("" only for a control-only daemon)
  std::string name = "sync";       // heartbeat channel node_<name>
  bool server = true;              // listen (robot) or connect (workstation)
  std::string host = "127.0.0.1";  // listen address / peer address
  uint16_t port = 7447;
  std::string key_file;
  std::vector<Route> send, recv;   // channels this side sends / receives
  std::string control_socket;      // server: relay control sessions to this Unix stream socket ("": none)
  std::string epoch_file;          // EpochStore's file; "" : EpochStore::default_path(ns, name)
  double heartbeat_s = 0.2;
  double link_timeout_s = 1.0;
  double backoff_s = 0.2, backoff_max_s = 5.0;
  double handshake_timeout_s = 5.0;
  // Busy-wait this long (µs) for the next record before sleeping, in each sender thread (on its channel) and
  // in the receiver thread (on the socket): saves a wake-up when records come closer together than this, at
  // the price of that much CPU after every record. 0: sleep at once.
  int spin_us = 0;
  std::string link_channel = "link";  // "" : no link record
  bool quiet = false;
};

// Runs until `stop` is set (SIGTERM/SIGINT in ballu-syncd). Returns 0, or 2 for a configuration error (a
// channel not on the bus, a key file refused, a control socket on a connecting side), printed on stderr.
int run_daemon(const DaemonConfig& cfg, const std::atomic<bool>& stop);

}  // namespace ballu::sync

// ballu-syncd: the sync daemon's process (daemon.hpp). Options:
//   -n NS (default $BALLU_BUS)  --name NAME (default $BALLU_NODE, else "sync")
//   --listen HOST:PORT | --connect HOST:PORT
//   --key FILE (default $BALLU_SYNC_KEY, else $BALLU_CONFIG_DIR/sync.key, else /etc/ballu-rt/sync.key as root,
//               else ~/.config/ballu-rt/sync.key: where `ballu-rt sync keygen` writes it)
//   --send CH[,CH...]  --recv CH[,CH...]  (a channel, or FROM=TO: sending, the local name=the name on the
//               wire; receiving, the peer's name=the local name: --recv events=robot_events)
//   --control-socket PATH  (--listen only) relay control sessions (`ballu-rt status --host`) to the robot's
//               agent on this Unix stream socket; with no --send/--recv the daemon is control-only: no
//               namespace needed, no bus, no heartbeat, no link record
//   --spin-us N  busy-wait N µs for the next record before sleeping (sender and receiver threads; default 0)
//   --heartbeat-s S  --link-timeout-s S  --backoff-s S  --backoff-max-s S  --link-channel CH  -q
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "ballu/sync/daemon.hpp"

namespace {

std::atomic<bool> g_stop{false};

void on_signal(int) { g_stop.store(true); }

std::vector<ballu::sync::Route> routes(const std::string& s, bool receiving);
[[noreturn]] void usage(const char* why);

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  size_t i = 0;
  while (i <= s.size()) {
    const size_t j = s.find(',', i);
    const std::string part = s.substr(i, j == std::string::npos ? std::string::npos : j - i);
    if (!part.empty()) out.push_back(part);
    if (j == std::string::npos) break;
    i = j + 1;
  }
  return out;
}

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr, "ballu-syncd: error: %s\nusage: ballu-syncd [-n NS] [--name NAME] (--listen|--connect) HOST:PORT "
                       "--key FILE [--send CH[=WIRE],...] [--recv CH[=LOCAL],...] [--control-socket PATH] [--spin-us N] [--heartbeat-s S] "
                       "[--link-timeout-s S] [--backoff-s S] [--backoff-max-s S] [--link-channel CH] [-q]\n", why);
  std::exit(2);
}

std::vector<ballu::sync::Route> routes(const std::string& s, bool receiving) {
  std::vector<ballu::sync::Route> out;
  for (const auto& item : split(s)) {
    try {
      out.push_back(ballu::sync::parse_route(item, receiving));
    } catch (const std::exception& e) {
      usage((std::string(receiving ? "--recv: " : "--send: ") + e.what()).c_str());
    }
  }
  return out;
}

double positive(const char* opt, const char* v) {
  char* end = nullptr;
  const double d = std::strtod(v, &end);
  if (end == v || *end != '\0' || !(d > 0) || d > 3600) usage((std::string(opt) + " needs a number of seconds > 0").c_str());
  return d;
}

}  // namespace

int main(int argc, char** argv) {
  ballu::sync::DaemonConfig cfg;
  if (const char* ns = std::getenv("BALLU_BUS")) cfg.ns = ns;
  if (const char* node = std::getenv("BALLU_NODE")) cfg.name = node;
  bool have_addr = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* {
      if (i + 1 >= argc) usage((a + " needs a value").c_str());
      return argv[++i];
    };
    if (a == "-n" || a == "--namespace") {
      cfg.ns = value();
    } else if (a == "--name") {
      cfg.name = value();
    } else if (a == "--listen" || a == "--connect") {
      const std::string hp = value();
      const size_t colon = hp.rfind(':');
      if (colon == std::string::npos) usage("an address is HOST:PORT");
      const long port = std::strtol(hp.c_str() + colon + 1, nullptr, 10);
      if (port <= 0 || port > 65535) usage("a port is 1..65535");
      cfg.host = hp.substr(0, colon);
      cfg.port = static_cast<uint16_t>(port);
      cfg.server = a == "--listen";
      have_addr = true;
    } else if (a == "--key") {
      cfg.key_file = value();
    } else if (a == "--send") {
      cfg.send = routes(value(), false);
    } else if (a == "--recv") {
      cfg.recv = routes(value(), true);
    } else if (a == "--control-socket") {
      cfg.control_socket = value();
    } else if (a == "--spin-us") {
      const char* v = value();
      char* end = nullptr;
      const long n = std::strtol(v, &end, 10);
      if (end == v || *end != '\0' || n < 0 || n > 100'000) usage("--spin-us needs a number of µs, 0..100000");
      cfg.spin_us = static_cast<int>(n);
    } else if (a == "--heartbeat-s") {
      cfg.heartbeat_s = positive("--heartbeat-s", value());
    } else if (a == "--link-timeout-s") {
      cfg.link_timeout_s = positive("--link-timeout-s", value());
    } else if (a == "--backoff-s") {
      cfg.backoff_s = positive("--backoff-s", value());
    } else if (a == "--backoff-max-s") {
      cfg.backoff_max_s = positive("--backoff-max-s", value());
    } else if (a == "--link-channel") {
      cfg.link_channel = value();
    } else if (a == "-q" || a == "--quiet") {
      cfg.quiet = true;
    } else {
      usage(("unknown option " + a).c_str());
    }
  }
  const bool mirror = !cfg.send.empty() || !cfg.recv.empty();
  if (cfg.ns.empty() && mirror) usage("no namespace (-n NS or $BALLU_BUS)");
  if (!have_addr) usage("--listen HOST:PORT (robot) or --connect HOST:PORT (workstation)");
  if (!cfg.control_socket.empty() && !cfg.server) usage("--control-socket goes with --listen (the robot's side)");
  if (cfg.key_file.empty()) {  // where `ballu-rt sync keygen` puts it
    if (const char* k = std::getenv("BALLU_SYNC_KEY"); k && *k) {
      cfg.key_file = k;
    } else if (const char* d = std::getenv("BALLU_CONFIG_DIR"); d && *d) {
      cfg.key_file = std::string(d) + "/sync.key";
    } else if (::geteuid() == 0) {
      cfg.key_file = "/etc/ballu-rt/sync.key";
    } else if (const char* h = std::getenv("HOME"); h && *h) {
      cfg.key_file = std::string(h) + "/.config/ballu-rt/sync.key";
    } else {
      usage("--key FILE (make one with `ballu-rt sync keygen`)");
    }
  }
  if (!mirror && cfg.control_socket.empty()) usage("nothing to mirror (--send, --recv) and no --control-socket");
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  return ballu::sync::run_daemon(cfg, g_stop);
}

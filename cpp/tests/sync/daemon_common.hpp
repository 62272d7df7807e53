// Helpers of the daemon tests (test_daemon.cpp in-process, test_syncd_process.cpp with the ballu-syncd program):
// temporary key files and ports, a Unix echo agent, run_daemon on a thread, control-client shorthands, a table.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/sync/control_client.hpp"
#include "ballu/sync/daemon.hpp"
#include "ballu/sync/epoch_store.hpp"
#include "ballu/sync/key.hpp"
#include "ballu/sync/socket_io.hpp"
#include "bus/common.hpp"
#include "check.hpp"

namespace daemon_test {

using namespace ballu;
using bus_test::field;
using bus_test::unique_ns;


inline bool wait_until(const std::function<bool()>& cond, double seconds) {
  const int64_t deadline = bus::monotonic_ns() + static_cast<int64_t>(seconds * 1e9);
  while (bus::monotonic_ns() < deadline) {
    if (cond()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return cond();
}

inline bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

inline std::string temp_dir() {
  char tmpl[] = "/tmp/ballu-syncd-test-XXXXXX";
  const char* d = ::mkdtemp(tmpl);
  CHECK(d != nullptr);
  return d ? d : "/tmp";
}

inline std::string write_key(const std::string& dir, const std::string& name, const std::string& hex) {
  const std::string path = dir + "/" + name;
  const int fd = ::open(path.c_str(), O_CREAT | O_WRONLY | O_TRUNC, 0600);
  CHECK(fd >= 0);
  const std::string text = hex + "\n";
  CHECK(::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size()));
  ::close(fd);
  return path;
}

inline uint16_t free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

// A Unix stream echo server (the agent's stand-in): each connection on its own thread, echoes what it reads;
// a line "bye\n" makes it answer "ciao\n" and close its end.
class EchoAgent {
 public:
  explicit EchoAgent(std::string path) : path_(std::move(path)) {
    ::unlink(path_.c_str());
    fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path_.c_str());
    CHECK(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    CHECK(::listen(fd_, 16) == 0);
    thread_ = std::thread([this] {
      while (!stop_.load()) {
        if (!sync::wait_readable(fd_, bus::monotonic_ns() + 100'000'000)) continue;
        const int c = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
        if (c < 0) continue;
        ++connections;
        workers_.emplace_back([this, c] { echo(c); });
      }
    });
  }
  ~EchoAgent() {
    stop_.store(true);
    thread_.join();
    for (auto& w : workers_) w.join();
    ::close(fd_);
    ::unlink(path_.c_str());
  }
  std::atomic<int> connections{0};

 private:
  void echo(int c) {
    std::string line;
    char buf[4096];
    while (!stop_.load()) {
      if (!sync::wait_readable(c, bus::monotonic_ns() + 100'000'000)) continue;
      const ssize_t n = ::recv(c, buf, sizeof buf, 0);
      if (n <= 0) break;
      line.append(buf, static_cast<size_t>(n));
      if (line.find("bye\n") != std::string::npos) {
        (void)!::send(c, "ciao\n", 5, MSG_NOSIGNAL);
        break;
      }
      (void)!::send(c, buf, static_cast<size_t>(n), MSG_NOSIGNAL);
    }
    ::close(c);
  }

  std::string path_;
  int fd_ = -1;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::vector<std::thread> workers_;
};

// run_daemon on a thread.
class DaemonThread {
 public:
  explicit DaemonThread(sync::DaemonConfig cfg) : cfg_(std::move(cfg)) {
    thread_ = std::thread([this] { rc = sync::run_daemon(cfg_, stop_); finished = true; });
  }
  ~DaemonThread() { stop(); }
  int stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
    return rc;
  }
  std::atomic<int> rc{-1};
  std::atomic<bool> finished{false};

 private:
  sync::DaemonConfig cfg_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

inline sync::DaemonConfig server_cfg(uint16_t port, const std::string& key) {
  sync::DaemonConfig c;
  c.name = "robot-syncd";
  c.server = true;
  c.port = port;
  c.key_file = key;
  c.heartbeat_s = 0.05;
  c.link_timeout_s = 1.0;
  c.backoff_s = 0.05;
  c.backoff_max_s = 0.2;
  c.quiet = std::getenv("BALLU_TEST_VERBOSE") == nullptr;
  return c;
}

inline std::string text(const std::vector<std::byte>& b) { return std::string(reinterpret_cast<const char*>(b.data()), b.size()); }

inline void send_text(sync::ControlClient& c, const std::string& s) {
  c.send(std::span(reinterpret_cast<const std::byte*>(s.data()), s.size()));
}

// Reads until `want` bytes arrived (or the agent closed, or 5 s).
inline std::string read_text(sync::ControlClient& c, size_t want) {
  std::string got;
  const int64_t deadline = bus::monotonic_ns() + 5'000'000'000;
  while (got.size() < want && bus::monotonic_ns() < deadline) {
    auto b = c.recv(0.5);
    if (!b) continue;
    if (b->empty()) break;
    got += text(*b);
  }
  return got;
}

inline std::string link_error(const std::function<void()>& f) {
  try {
    f();
  } catch (const sync::LinkError& e) {
    return e.what();
  }
  return "(no LinkError)";
}

struct Env {
  std::string dir = temp_dir();
  std::string key_hex = sync::generate_psk_hex();
  std::string key = write_key(dir, "sync.key", key_hex);
  std::string sock = dir + "/agent.sock";
  uint16_t port = free_port();
  ~Env() {
    ::unlink(key.c_str());
    ::rmdir(dir.c_str());
  }
};

inline bus::Table table() {
  std::vector<bus::ChannelSpec> specs;
  specs.push_back({"imu", bus::Kind::kStream, 64, {field("t_ns", "int64"), field("v", "float64[3]")}});
  specs.push_back({"events", bus::Kind::kStream, 64, {field("t_ns", "int64"), field("code", "int32")}});
  specs.push_back({"robot_events", bus::Kind::kStream, 64, {field("t_ns", "int64"), field("code", "int32")}});
  specs.push_back({"knee_cmd", bus::Kind::kLatest, 0, {field("t_ns", "int64"), field("target", "float64[2]")}});
  return bus::Table::from_specs(specs);
}

inline void write_imu(bus::Writer& w, int64_t first, int64_t count) {
  for (int64_t i = first; i < first + count; ++i) {
    struct { int64_t t; double v[3]; } rec{i, {double(i), 0, 0}};
    w.write(&rec, sizeof rec);
  }
}

// The values (v[0]) of every record readable on `r` so far, appended to `got`.
inline void drain_imu(bus::StreamReader& r, std::vector<double>& got, std::vector<uint64_t>* seqs = nullptr) {
  struct { int64_t t; double v[3]; } recs[64];
  uint64_t s[64];
  for (;;) {
    const size_t n = r.read(recs, s, nullptr, 64);
    if (n == 0) return;
    for (size_t i = 0; i < n; ++i) {
      got.push_back(recs[i].v[0]);
      if (seqs) seqs->push_back(s[i]);
    }
  }
}

}  // namespace daemon_test

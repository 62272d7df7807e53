#include "ballu/sync/daemon.hpp"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <linux/sockios.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/bus/error.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/key.hpp"
#include "ballu/sync/messages.hpp"
#include "ballu/sync/mirror.hpp"
#include "ballu/sync/secure_channel.hpp"

namespace ballu::sync {

namespace {

void say(const DaemonConfig& cfg, const char* fmt, ...) {
  if (cfg.quiet) return;
  char buf[512];
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  std::fprintf(stderr, "%s: %s\n", cfg.name.c_str(), buf);
}

int64_t ns_of(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

// Latest channels are coalesced end to end: the receiver ACKs each latest DATA, and the sender keeps at most
// kLatestInFlight of them unacknowledged per channel. On a slow or congested link the values produced
// meanwhile are not queued behind each other — the next one sent is the newest (a window, as TCP's, but of
// values that replace each other). Also not sent while more than kLatestBacklogBytes wait in our socket.
constexpr int kLatestInFlight = 4;
constexpr int kLatestBacklogBytes = 8 * 1024;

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

// Waits until fd is readable or the deadline; false on timeout/stop.
bool wait_readable(int fd, int64_t deadline_ns) {
  for (;;) {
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

std::optional<sockaddr_in> resolve(const std::string& host, uint16_t port, std::string& error) {
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  const int rc = ::getaddrinfo(host.c_str(), nullptr, &hints, &res);
  if (rc != 0 || res == nullptr) {
    error = "cannot resolve '" + host + "': " + gai_strerror(rc);
    return std::nullopt;
  }
  sockaddr_in a{};
  std::memcpy(&a, res->ai_addr, sizeof a);
  a.sin_port = htons(port);
  ::freeaddrinfo(res);
  return a;
}

struct Stats {
  std::atomic<uint64_t> bytes_sent{0}, bytes_received{0}, records_sent{0}, records_received{0};
  std::atomic<int64_t> rtt_ns{0}, offset_ns{0}, newest_remote_t{0};
  std::atomic<bool> have_offset{false};
};

// One connected, authenticated session.
class Session {
 public:
  // `reader`: the handshake's frame reader, with whatever the peer sent after its AUTH already in it (its
  // stream header, maybe more: they can arrive in the same recv() as the AUTH).
  Session(const DaemonConfig& cfg, int fd, SecureChannel channel, FrameReader reader,
          std::vector<std::unique_ptr<Outbound>>& out, std::map<uint16_t, std::unique_ptr<Inbound>>& in,
          Stats& stats, const std::atomic<bool>& stop)
      : cfg_(cfg), fd_(fd), ch_(std::move(channel)), reader_(std::move(reader)), out_(out), in_(in), stats_(stats),
        stop_(stop) {}

  // Runs until the session ends; returns why.
  std::string run() {
    last_rx_ = bus::monotonic_ns();
    if (!send_frame(ch_.header())) return "send failed (header)";
    for (auto& [id, inbound] : in_) {  // where we are: the sender resumes there
      encode_seq(msg_main_, MsgType::kResume, id, inbound->next_wanted());
      if (!send_message(msg_main_)) return "send failed (resume)";
    }
    std::thread rx([this] { receive_loop(); });
    std::vector<std::thread> tx;
    for (auto& o : out_) tx.emplace_back([this, ob = o.get()] { send_loop(*ob); });
    const int64_t hb = ns_of(cfg_.heartbeat_s);
    int64_t next_ping = bus::monotonic_ns();
    while (alive_.load() && !stop_.load()) {
      const int64_t now = bus::monotonic_ns();
      if (now >= next_ping) {
        encode_ping(msg_main_, now);
        if (!send_message(msg_main_)) end("send failed (ping)");
        next_ping = now + hb;
      }
      if (now - last_rx_.load() > ns_of(cfg_.link_timeout_s)) {
        end("no data from the peer for " + std::to_string(cfg_.link_timeout_s) + " s (link lost)");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    end(stop_.load() ? "stopping" : why_);
    ::shutdown(fd_, SHUT_RDWR);
    rx.join();
    for (auto& t : tx) t.join();
    std::lock_guard lock(why_mutex_);
    return why_;
  }

 private:
  void end(const std::string& why) {
    std::lock_guard lock(why_mutex_);
    if (alive_.exchange(false)) why_ = why;
  }

  bool send_frame(const std::vector<std::byte>& payload) {
    std::vector<std::byte> wire;
    append_frame(wire, payload);
    if (!send_all(fd_, wire.data(), wire.size())) return false;
    stats_.bytes_sent += wire.size();
    return true;
  }

  bool send_message(const std::vector<std::byte>& msg) {
    std::lock_guard lock(send_mutex_);
    if (!alive_.load()) return false;
    if (ch_.seal(msg, sealed_) != ChannelStatus::kOk) {
      end("seal failed: " + ch_.error());
      return false;
    }
    if (!send_frame(sealed_)) {
      end(std::string("send failed: ") + std::strerror(errno));
      return false;
    }
    return true;
  }

  // Bytes sent but not yet acknowledged by the peer's TCP (SIOCOUTQ): the link's backlog.
  int backlog() const {
    int n = 0;
    return ::ioctl(fd_, SIOCOUTQ, &n) == 0 ? n : 0;
  }

  void send_loop(Outbound& ob) {
    std::vector<std::byte> msg;
    while (alive_.load() && !stop_.load()) {
      // Nothing is sent on a channel before the peer has said where it is (its RESUME): records sent from where
      // the last session stopped would land beyond the peer's head, and the ones in between would become a
      // gap when they could still be sent.
      if (!resumed_[ob.id()].load()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        continue;
      }
      // Freshness over completeness: while the link is backed up, a latest channel waits (its newest value
      // replaces the ones that pile up meanwhile) instead of queueing stale values in the socket.
      if (ob.kind() == bus::Kind::kLatest &&
          (inflight_[ob.id()].load() >= kLatestInFlight || backlog() > kLatestBacklogBytes)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        continue;
      }
      bool sent = false;
      {
        std::lock_guard lock(out_mutex_);  // RESUME (receiver thread) repositions senders
        sent = ob.poll(msg, 256);
      }
      if (sent) {
        Msg parsed;
        parse(msg, parsed);
        stats_.records_sent += parsed.data.count;
        if (ob.kind() == bus::Kind::kLatest) ++inflight_[ob.id()];
        if (!send_message(msg)) return;
        continue;
      }
      ob.wait(bus::monotonic_ns() + 20'000'000);
    }
  }

  void receive_loop() {
    FrameReader& reader = reader_;
    std::vector<std::byte> buf(64 * 1024), plain;
    bool have_header = false;
    bool first = true;
    while (alive_.load()) {
      if (first && reader.ready() > 0) {  // frames that came with the handshake's last recv()
        first = false;
        if (!drain(reader, plain, have_header)) return;
        continue;
      }
      first = false;
      const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        end(n == 0 ? (reader.truncated_at_eof() ? "the peer closed mid-frame (truncated frame)" : "the peer closed the connection")
                   : std::string("receive failed: ") + std::strerror(errno));
        return;
      }
      stats_.bytes_received += static_cast<uint64_t>(n);
      if (reader.push({buf.data(), static_cast<size_t>(n)}) != FrameStatus::kOk) {
        end("refused: " + reader.error());
        return;
      }
      if (!drain(reader, plain, have_header)) return;
    }
  }

  bool drain(FrameReader& reader, std::vector<std::byte>& plain, bool& have_header) {
    while (auto frame = reader.pop()) {
      const ChannelStatus st = ch_.open(*frame, plain);
      if (st == ChannelStatus::kHeader) {
        have_header = true;
        continue;
      }
      if (!have_header || (st != ChannelStatus::kOk && st != ChannelStatus::kFinal)) {
        end("refused a frame: " + std::string(channel_status_name(st)) + (ch_.error().empty() ? "" : ": " + ch_.error()));
        return false;
      }
      last_rx_ = bus::monotonic_ns();
      if (!handle(plain)) return false;
    }
    return true;
  }

  bool handle(const std::vector<std::byte>& m) {
    Msg msg;
    const MsgStatus s = parse(m, msg);
    if (s != MsgStatus::kOk) {
      end(std::string("refused a message: ") + to_string(s));
      return false;
    }
    switch (msg.type) {
      case MsgType::kData: {
        auto it = in_.find(msg.data.channel);
        if (it == in_.end()) {
          end("data for channel id " + std::to_string(msg.data.channel) + ", which this side does not receive");
          return false;
        }
        // The sender's publish times, into our clock (the offset estimate; 0 until the first PONG).
        const int64_t off = stats_.offset_ns.load();
        if (off != 0) {
          for (uint32_t i = 0; i < msg.data.count; ++i) {
            int64_t t = msg.data.t_ns(i) - off;
            std::memcpy(const_cast<std::byte*>(msg.data.body) + size_t{i} * (8 + msg.data.record_size), &t, 8);
          }
        }
        try {
          const std::string err = it->second->apply(msg.data);
          if (!err.empty()) {
            end(err);
            return false;
          }
        } catch (const bus::Error& e) {
          end(std::string("bus: ") + e.what());
          return false;
        }
        stats_.records_received += msg.data.count;
        stats_.newest_remote_t = msg.data.t_ns(msg.data.count - 1);
        if (msg.data.kind == static_cast<uint8_t>(bus::Kind::kLatest)) {  // the sender's window (kLatestInFlight)
          std::vector<std::byte> ack;
          encode_seq(ack, MsgType::kAck, msg.data.channel, it->second->head());
          return send_message(ack);
        }
        return true;
      }
      case MsgType::kResume: {
        std::lock_guard lock(out_mutex_);
        for (auto& o : out_) {
          if (o->id() == msg.channel) {
            o->resume(msg.seq);
            resumed_[o->id()] = true;
            if (o->kind() == bus::Kind::kStream) {
              say(cfg_, "'%s' resumes at record %llu", o->name().c_str(), static_cast<unsigned long long>(msg.seq));
            }
          }
        }
        return true;
      }
      case MsgType::kPing: {
        std::vector<std::byte> pong;
        encode_pong(pong, msg.t_send, bus::monotonic_ns());
        return send_message(pong);
      }
      case MsgType::kPong: {
        const int64_t now = bus::monotonic_ns();
        const int64_t rtt = now - msg.t_send;
        if (rtt >= 0) {
          stats_.rtt_ns = rtt;
          stats_.offset_ns = msg.t_peer - (msg.t_send + now) / 2;  // peer − us
          stats_.have_offset = true;
        }
        return true;
      }
      case MsgType::kAck: {
        if (msg.channel < inflight_.size()) {
          int v = inflight_[msg.channel].load();
          while (v > 0 && !inflight_[msg.channel].compare_exchange_weak(v, v - 1)) {
          }
        }
        return true;
      }
    }
    return true;
  }

  const DaemonConfig& cfg_;
  int fd_;
  SecureChannel ch_;
  FrameReader reader_;
  std::vector<std::unique_ptr<Outbound>>& out_;
  std::map<uint16_t, std::unique_ptr<Inbound>>& in_;
  Stats& stats_;
  const std::atomic<bool>& stop_;
  std::atomic<bool> alive_{true};
  std::atomic<int64_t> last_rx_{0};
  std::array<std::atomic<int>, 256> inflight_{};  // per channel id: latest DATA not yet ACKed
  std::array<std::atomic<bool>, 256> resumed_{};  // per channel id: the peer's RESUME arrived
  std::mutex send_mutex_, out_mutex_, why_mutex_;
  std::string why_;
  std::vector<std::byte> sealed_, msg_main_;
};

// Handshake on a connected socket; the secure channel, or nullopt with `why`.
std::optional<SecureChannel> handshake(const DaemonConfig& cfg, int fd, const Psk& psk, const Hello& hello,
                                       std::string& why, Stats& stats, FrameReader& reader) {
  Handshake hs(cfg.server ? Role::kServer : Role::kClient, psk, hello);
  std::vector<std::byte> buf(64 * 1024);
  const int64_t deadline = bus::monotonic_ns() + ns_of(cfg.handshake_timeout_s);
  auto flush = [&] {
    for (const auto& f : hs.outgoing()) {
      std::vector<std::byte> wire;
      append_frame(wire, f);
      if (!send_all(fd, wire.data(), wire.size())) return false;
      stats.bytes_sent += wire.size();
    }
    return true;
  };
  if (!flush()) {
    why = "send failed during the handshake";
    return std::nullopt;
  }
  while (hs.status() == HandshakeStatus::kContinue) {
    if (!wait_readable(fd, deadline)) {
      why = "handshake timed out";
      return std::nullopt;
    }
    const ssize_t n = ::recv(fd, buf.data(), buf.size(), 0);
    if (n <= 0) {
      why = "the peer closed the connection during the handshake (it refused us?)";
      return std::nullopt;
    }
    stats.bytes_received += static_cast<uint64_t>(n);
    if (reader.push({buf.data(), static_cast<size_t>(n)}) != FrameStatus::kOk) {
      why = "handshake refused: " + reader.error();
      return std::nullopt;
    }
    while (auto f = reader.pop()) {
      if (hs.receive(*f) == HandshakeStatus::kFailed) break;
      if (!flush()) {
        why = "send failed during the handshake";
        return std::nullopt;
      }
      if (hs.status() != HandshakeStatus::kContinue) break;
    }
  }
  if (hs.status() != HandshakeStatus::kDone) {
    why = "handshake failed: " + hs.error();
    return std::nullopt;
  }
  return SecureChannel(hs.keys());
}

}  // namespace

int run_daemon(const DaemonConfig& cfg, const std::atomic<bool>& stop) {
  std::optional<bus::Bus> b;
  Psk psk;
  std::vector<std::unique_ptr<Outbound>> out;
  std::map<uint16_t, std::unique_ptr<Inbound>> in;
  std::optional<bus::Writer> hb_w, link_w;
  Hello hello;
  try {
    psk = load_psk(cfg.key_file);
    b.emplace(bus::Bus::attach(cfg.ns));
    // Channel ids: the index in the sorted list of every mirrored channel (the same on both sides).
    std::vector<std::string> all = cfg.send;
    all.insert(all.end(), cfg.recv.begin(), cfg.recv.end());
    std::sort(all.begin(), all.end());
    if (std::adjacent_find(all.begin(), all.end()) != all.end()) {
      throw bus::Error(bus::ErrorCode::kInvalidArgument, "a channel is both sent and received");
    }
    auto id_of = [&](const std::string& c) {
      return static_cast<uint16_t>(std::lower_bound(all.begin(), all.end(), c) - all.begin());
    };
    for (const auto& c : cfg.send) out.push_back(std::make_unique<Outbound>(*b, c, id_of(c)));
    for (const auto& c : cfg.recv) in.emplace(id_of(c), std::make_unique<Inbound>(*b, c, id_of(c)));
    hello.ns = cfg.ns;
    hello.channels = channel_schemas(b->table(), all);
    if (b->table().find("node_" + cfg.name)) hb_w.emplace(b->writer("node_" + cfg.name));
    if (!cfg.link_channel.empty() && b->table().find(cfg.link_channel)) link_w.emplace(b->writer(cfg.link_channel));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", cfg.name.c_str(), e.what());
    return 2;
  }
  Stats stats;
  std::atomic<bool> connected{false};
  std::atomic<uint64_t> reconnects{0};
  std::string last_error;
  std::mutex status_mutex;
  const int64_t started = bus::monotonic_ns();

  // Heartbeat and link record, from their own thread (the session loop may block in connect/handshake).
  std::atomic<bool> done{false};  // the reporter's stop (the daemon's own stop, or a setup error below)
  std::thread reporter([&] {
    std::vector<std::byte> hb_rec(hb_w ? hb_w->record_size() : 0), link_rec(link_w ? link_w->record_size() : 0);
    uint64_t loops = 0;
    while (!stop.load() && !done.load()) {
      const int64_t now = bus::monotonic_ns();
      try {
        if (hb_w) {
          const auto& c = hb_w->channel();
          using bus::DType;
          bus::put_one(hb_rec.data(), bus::field(c, "pid", DType::kInt64, 1), static_cast<int64_t>(::getpid()));
          bus::put_one(hb_rec.data(), bus::field(c, "state", DType::kInt64, 1), int64_t{1});
          bus::put_one(hb_rec.data(), bus::field(c, "loops", DType::kInt64, 1), static_cast<int64_t>(++loops));
          bus::put_one(hb_rec.data(), bus::field(c, "sim_time_ns", DType::kInt64, 1), int64_t{-1});
          bus::put_one(hb_rec.data(), bus::field(c, "target_rate_hz", DType::kFloat64, 1), 1.0 / cfg.heartbeat_s);
          bus::put_one(hb_rec.data(), bus::field(c, "rate_hz", DType::kFloat64, 1),
                       static_cast<double>(loops) / (static_cast<double>(now - started + 1) * 1e-9));
          hb_w->write(hb_rec.data(), hb_rec.size());
        }
        if (link_w) {
          const auto& c = link_w->channel();
          using bus::DType;
          auto f = [&](const char* n, DType t) { return bus::field(c, n, t, 1); };
          bus::put_one(link_rec.data(), f("t_ns", DType::kInt64), now);
          bus::put_one(link_rec.data(), f("connected", DType::kBool), connected.load());
          bus::put_one(link_rec.data(), f("reconnects", DType::kUInt64), reconnects.load());
          bus::put_one(link_rec.data(), f("rtt_ns", DType::kInt64), stats.rtt_ns.load());
          bus::put_one(link_rec.data(), f("clock_offset_ns", DType::kInt64), stats.offset_ns.load());
          bus::put_one(link_rec.data(), f("bytes_sent", DType::kUInt64), stats.bytes_sent.load());
          bus::put_one(link_rec.data(), f("bytes_received", DType::kUInt64), stats.bytes_received.load());
          bus::put_one(link_rec.data(), f("records_sent", DType::kUInt64), stats.records_sent.load());
          bus::put_one(link_rec.data(), f("records_received", DType::kUInt64), stats.records_received.load());
          const int64_t newest = stats.newest_remote_t.load();
          bus::put_one(link_rec.data(), f("newest_remote_age_ns", DType::kInt64),
                       newest == 0 ? int64_t{-1} : now - (newest - stats.offset_ns.load()));
          const auto text = bus::field(c, "last_error", DType::kUInt8, 96);
          char err[96] = {};
          {
            std::lock_guard lock(status_mutex);
            std::strncpy(err, last_error.c_str(), sizeof err - 1);
          }
          bus::put(link_rec.data(), text, reinterpret_cast<const uint8_t*>(err));
          link_w->write(link_rec.data(), link_rec.size());
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "%s: error: %s\n", cfg.name.c_str(), e.what());
      }
      std::this_thread::sleep_for(std::chrono::nanoseconds(ns_of(cfg.heartbeat_s)));
    }
  });

  std::string err;
  const auto addr = resolve(cfg.host, cfg.port, err);
  if (!addr) {
    std::fprintf(stderr, "%s: error: %s\n", cfg.name.c_str(), err.c_str());
    done.store(true);
    reporter.join();
    return 2;
  }
  int listen_fd = -1;
  if (cfg.server) {
    listen_fd = tcp_socket();
    const int one = 1;
    ::setsockopt(listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (::bind(listen_fd, reinterpret_cast<const sockaddr*>(&*addr), sizeof *addr) != 0 || ::listen(listen_fd, 4) != 0) {
      std::fprintf(stderr, "%s: error: cannot listen on %s:%u: %s\n", cfg.name.c_str(), cfg.host.c_str(), cfg.port,
                   std::strerror(errno));
      done.store(true);
      reporter.join();
      ::close(listen_fd);
      return 2;
    }
    say(cfg, "listening on %s:%u", cfg.host.c_str(), cfg.port);
  }
  double backoff = cfg.backoff_s;
  uint64_t sessions = 0;
  // The same refusal again and again (a wrong key, another schema) is said once, then every minute.
  std::string last_said;
  int64_t last_said_ns = 0;
  uint64_t repeats = 0;
  auto say_once = [&](const std::string& line) {
    const int64_t now = bus::monotonic_ns();
    if (line == last_said && now - last_said_ns < 60'000'000'000) {
      ++repeats;
      return;
    }
    if (line == last_said) {
      say(cfg, "%s (%llu times in the last minute)", line.c_str(), static_cast<unsigned long long>(repeats + 1));
    } else {
      say(cfg, "%s", line.c_str());
    }
    last_said = line;
    last_said_ns = now;
    repeats = 0;
  };
  while (!stop.load()) {
    int fd = -1;
    if (cfg.server) {
      if (!wait_readable(listen_fd, bus::monotonic_ns() + 200'000'000)) continue;
      fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_CLOEXEC);
      if (fd < 0) continue;
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    } else {
      fd = tcp_socket();
      if (::connect(fd, reinterpret_cast<const sockaddr*>(&*addr), sizeof *addr) != 0) {
        {
          std::lock_guard lock(status_mutex);
          last_error = std::string("connect: ") + std::strerror(errno);
        }
        ::close(fd);
        const int64_t until = bus::monotonic_ns() + ns_of(backoff);
        while (!stop.load() && bus::monotonic_ns() < until) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        backoff = std::min(backoff * 2, cfg.backoff_max_s);
        continue;
      }
    }
    std::string why;
    FrameReader reader;  // kMaxFrame: a HELLO (<= kMaxHelloBytes) fits, and so does every later frame
    auto channel = handshake(cfg, fd, psk, hello, why, stats, reader);
    if (!channel) {
      say_once("session refused: " + why);
      {
        std::lock_guard lock(status_mutex);
        last_error = why;
      }
      ::close(fd);
      if (!cfg.server) {
        const int64_t until = bus::monotonic_ns() + ns_of(backoff);
        while (!stop.load() && bus::monotonic_ns() < until) std::this_thread::sleep_for(std::chrono::milliseconds(10));
        backoff = std::min(backoff * 2, cfg.backoff_max_s);
      }
      continue;
    }
    if (sessions++ > 0) ++reconnects;
    backoff = cfg.backoff_s;
    connected = true;
    say(cfg, "connected (session %llu)", static_cast<unsigned long long>(sessions));
    last_said.clear();
    Session s(cfg, fd, std::move(*channel), std::move(reader), out, in, stats, stop);
    why = s.run();
    connected = false;
    ::close(fd);
    if (!stop.load()) {
      say(cfg, "session ended: %s", why.c_str());
      std::lock_guard lock(status_mutex);
      last_error = why;
    }
  }
  if (listen_fd >= 0) ::close(listen_fd);
  done.store(true);
  reporter.join();
  return 0;
}

}  // namespace ballu::sync

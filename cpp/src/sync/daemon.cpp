#include "ballu/sync/daemon.hpp"

#include <netinet/in.h>
#include <poll.h>
#include <linux/sockios.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/bus/error.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/sync/epoch_store.hpp"
#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/key.hpp"
#include "ballu/sync/messages.hpp"
#include "ballu/sync/mirror.hpp"
#include "ballu/sync/secure_channel.hpp"
#include "ballu/sync/socket_io.hpp"

namespace ballu::sync {

Route parse_route(const std::string& spec, bool receiving) {
  const size_t eq = spec.find('=');
  if (eq == std::string::npos) {
    if (spec.empty()) throw bus::Error(bus::ErrorCode::kInvalidArgument, "an empty channel name");
    return {spec, spec};
  }
  const std::string from = spec.substr(0, eq), to = spec.substr(eq + 1);
  if (from.empty() || to.empty() || to.find('=') != std::string::npos) {
    throw bus::Error(bus::ErrorCode::kInvalidArgument,
                     "'" + spec + "' is not a channel or FROM=TO (" +
                         (receiving ? "the peer's name=the local name" : "the local name=the name on the wire") + ")");
  }
  return receiving ? Route{to, from} : Route{from, to};
}

namespace {

// A log line, serialized (several session threads log).
std::mutex g_say_mutex;
void say(const DaemonConfig& cfg, const char* fmt, ...) {
  if (cfg.quiet) return;
  char buf[768];
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  std::lock_guard lock(g_say_mutex);
  std::fprintf(stderr, "%s: %s\n", cfg.name.c_str(), buf);
}

int64_t ns_of(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

// Latest channels are coalesced end to end: the receiver ACKs each latest DATA, and the sender keeps at most
// kLatestInFlight of them unacknowledged per channel. On a slow or congested link the values produced
// meanwhile are not queued behind each other — the next one sent is the newest (a window, as TCP's, but of
// values that replace each other). Also not sent while more than kLatestBacklogBytes wait in our socket.
constexpr int kLatestInFlight = 4;
constexpr int kLatestBacklogBytes = 8 * 1024;

struct Stats {
  std::atomic<uint64_t> bytes_sent{0}, bytes_received{0}, records_sent{0}, records_received{0};
  std::atomic<int64_t> rtt_ns{0}, offset_ns{0}, newest_remote_t{0};
  std::atomic<bool> have_offset{false};
  std::atomic<bool> connected{false};
  std::atomic<uint64_t> reconnects{0};
  std::mutex error_mutex;
  std::string last_error;
  void set_error(const std::string& e) {
    std::lock_guard lock(error_mutex);
    last_error = e;
  }
  std::string error() {
    std::lock_guard lock(error_mutex);
    return last_error;
  }
};

bool is_removed(const bus::Error& e) { return e.code() == bus::ErrorCode::kRemoved; }

// The mirrored channels on this host's bus, and the heartbeat and link record written beside them (a thread of
// their own: the session loop may block in connect/handshake). Made at start, and again when the bus was
// removed or replaced under the daemon (`removed`).
class Plane {
 public:
  Plane(const DaemonConfig& cfg, Stats& stats) : cfg_(cfg), stats_(stats), b_(bus::Bus::attach(cfg.ns)) {
    // Channel ids: the index in the sorted list of every mirrored channel's wire name (the same on both sides).
    std::vector<std::string> all;
    for (const auto& r : cfg.send) all.push_back(r.wire);
    for (const auto& r : cfg.recv) all.push_back(r.wire);
    std::sort(all.begin(), all.end());
    if (std::adjacent_find(all.begin(), all.end()) != all.end()) {
      throw bus::Error(bus::ErrorCode::kInvalidArgument, "a channel is both sent and received, or listed twice");
    }
    std::vector<std::string> locals;
    for (const auto& r : cfg.send) locals.push_back(r.local);
    for (const auto& r : cfg.recv) locals.push_back(r.local);
    std::sort(locals.begin(), locals.end());
    if (std::adjacent_find(locals.begin(), locals.end()) != locals.end()) {
      throw bus::Error(bus::ErrorCode::kInvalidArgument, "a local channel is mirrored twice");
    }
    auto id_of = [&](const std::string& wire) {
      return static_cast<uint16_t>(std::lower_bound(all.begin(), all.end(), wire) - all.begin());
    };
    std::map<std::string, ChannelSchema> by_wire;
    for (const auto& r : cfg.send) {
      out.push_back(std::make_unique<Outbound>(*b_, r.local, id_of(r.wire)));
      by_wire[r.wire] = channel_schema_as(b_->table(), r.local, r.wire);
    }
    for (const auto& r : cfg.recv) {
      in.emplace(id_of(r.wire), std::make_unique<Inbound>(*b_, r.local, id_of(r.wire)));
      wire_of[id_of(r.wire)] = r.wire;
      by_wire[r.wire] = channel_schema_as(b_->table(), r.local, r.wire);
    }
    for (auto& [wire, schema] : by_wire) schemas.push_back(std::move(schema));
    epoch = bus_epoch(*b_);
    if (!cfg.recv.empty()) {
      EpochStore::remove_orphans();
      epochs = EpochStore(cfg.epoch_file.empty() ? EpochStore::default_path(cfg.ns, cfg.name) : cfg.epoch_file, epoch);
    }
    if (b_->table().find("node_" + cfg.name)) hb_w_.emplace(b_->writer("node_" + cfg.name));
    if (!cfg.link_channel.empty() && b_->table().find(cfg.link_channel)) link_w_.emplace(b_->writer(cfg.link_channel));
    reporter_ = std::thread([this] { report(); });
  }
  Plane(const Plane&) = delete;
  Plane& operator=(const Plane&) = delete;
  ~Plane() {
    done_.store(true);
    reporter_.join();
  }

  // Whether the bus was removed or replaced under us (noticed by a session, the reporter, or checked here).
  bool gone() {
    if (!removed.load()) {
      try {
        if (b_->segment()->removed()) removed.store(true);
      } catch (const std::exception&) {
        removed.store(true);
      }
    }
    return removed.load();
  }

  // For a session's start: maps the peer's numbers after its bus epoch (epoch_store.hpp); logs a change.
  void apply_peer_epoch(uint64_t peer_epoch) {
    for (auto& [id, inbound] : in) {
      const std::string& wire = wire_of[id];
      const auto known = epochs.get(wire);
      std::string err;
      if (!known) {
        err = epochs.put(wire, {peer_epoch, inbound->base()});
      } else if (known->peer_epoch != peer_epoch) {
        inbound->set_base(inbound->head());
        err = epochs.put(wire, {peer_epoch, inbound->base()});
        say(cfg_, "the peer's bus was recreated: '%s' goes on at local record %llu (its numbers + %llu)",
            inbound->name().c_str(), static_cast<unsigned long long>(inbound->head() + 1),
            static_cast<unsigned long long>(inbound->base()));
      } else {
        inbound->set_base(known->base);
      }
      if (!err.empty()) say(cfg_, "warning: %s (a restart of this daemon may map the peer's numbers wrong)", err.c_str());
    }
  }

  std::vector<std::unique_ptr<Outbound>> out;
  std::map<uint16_t, std::unique_ptr<Inbound>> in;
  std::map<uint16_t, std::string> wire_of;  // received channel id -> wire name
  std::vector<ChannelSchema> schemas;       // sorted by wire name
  uint64_t epoch = 0;
  EpochStore epochs;
  std::atomic<bool> removed{false};

 private:
  void report() {
    const int64_t started = bus::monotonic_ns();
    std::vector<std::byte> hb_rec(hb_w_ ? hb_w_->record_size() : 0), link_rec(link_w_ ? link_w_->record_size() : 0);
    uint64_t loops = 0;
    while (!done_.load() && !removed.load()) {
      const int64_t now = bus::monotonic_ns();
      try {
        if (hb_w_) {
          const auto& c = hb_w_->channel();
          using bus::DType;
          bus::put_one(hb_rec.data(), bus::field(c, "pid", DType::kInt64, 1), static_cast<int64_t>(::getpid()));
          bus::put_one(hb_rec.data(), bus::field(c, "state", DType::kInt64, 1), int64_t{1});
          bus::put_one(hb_rec.data(), bus::field(c, "loops", DType::kInt64, 1), static_cast<int64_t>(++loops));
          bus::put_one(hb_rec.data(), bus::field(c, "sim_time_ns", DType::kInt64, 1), int64_t{-1});
          bus::put_one(hb_rec.data(), bus::field(c, "target_rate_hz", DType::kFloat64, 1), 1.0 / cfg_.heartbeat_s);
          bus::put_one(hb_rec.data(), bus::field(c, "rate_hz", DType::kFloat64, 1),
                       static_cast<double>(loops) / (static_cast<double>(now - started + 1) * 1e-9));
          hb_w_->write(hb_rec.data(), hb_rec.size());
        }
        if (link_w_) {
          const auto& c = link_w_->channel();
          using bus::DType;
          auto f = [&](const char* n, DType t) { return bus::field(c, n, t, 1); };
          bus::put_one(link_rec.data(), f("t_ns", DType::kInt64), now);
          bus::put_one(link_rec.data(), f("connected", DType::kBool), stats_.connected.load());
          bus::put_one(link_rec.data(), f("reconnects", DType::kUInt64), stats_.reconnects.load());
          bus::put_one(link_rec.data(), f("rtt_ns", DType::kInt64), stats_.rtt_ns.load());
          bus::put_one(link_rec.data(), f("clock_offset_ns", DType::kInt64), stats_.offset_ns.load());
          bus::put_one(link_rec.data(), f("bytes_sent", DType::kUInt64), stats_.bytes_sent.load());
          bus::put_one(link_rec.data(), f("bytes_received", DType::kUInt64), stats_.bytes_received.load());
          bus::put_one(link_rec.data(), f("records_sent", DType::kUInt64), stats_.records_sent.load());
          bus::put_one(link_rec.data(), f("records_received", DType::kUInt64), stats_.records_received.load());
          const int64_t newest = stats_.newest_remote_t.load();
          bus::put_one(link_rec.data(), f("newest_remote_age_ns", DType::kInt64),
                       newest == 0 ? int64_t{-1} : now - (newest - stats_.offset_ns.load()));
          const auto text = bus::field(c, "last_error", DType::kUInt8, 96);
          char err[96] = {};
          const std::string last = stats_.error();
          std::strncpy(err, last.c_str(), sizeof err - 1);
          bus::put(link_rec.data(), text, reinterpret_cast<const uint8_t*>(err));
          link_w_->write(link_rec.data(), link_rec.size());
        }
      } catch (const bus::Error& e) {
        if (is_removed(e)) {
          removed.store(true);
          break;
        }
        say(cfg_, "error: %s", e.what());
      } catch (const std::exception& e) {
        say(cfg_, "error: %s", e.what());
      }
      const int64_t until = bus::monotonic_ns() + ns_of(cfg_.heartbeat_s);
      while (!done_.load() && bus::monotonic_ns() < until) {
        std::this_thread::sleep_for(std::chrono::nanoseconds(std::min<int64_t>(until - bus::monotonic_ns(), 50'000'000)));
      }
    }
  }

  const DaemonConfig& cfg_;
  Stats& stats_;
  std::optional<bus::Bus> b_;
  std::optional<bus::Writer> hb_w_, link_w_;
  std::atomic<bool> done_{false};
  std::thread reporter_;
};

// One connected, authenticated session.
class Session {
 public:
  // `reader`: the handshake's frame reader, with whatever the peer sent after its AUTH already in it (its
  // stream header, maybe more: they can arrive in the same recv() as the AUTH).
  Session(const DaemonConfig& cfg, int fd, SecureChannel channel, FrameReader reader, Plane& plane, Stats& stats,
          const std::atomic<bool>& stop)
      : cfg_(cfg), fd_(fd), ch_(std::move(channel)), reader_(std::move(reader)), plane_(plane), out_(plane.out),
        in_(plane.in), stats_(stats), stop_(stop) {}

  // Ends the session from another thread (a newer session replaces it).
  void end(const std::string& why) {
    std::lock_guard lock(why_mutex_);
    if (alive_.exchange(false)) why_ = why;
  }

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
      if (plane_.removed.load()) end("this host's bus was removed or replaced (attaching to the new one)");
      if (now - last_rx_.load() > ns_of(cfg_.link_timeout_s)) {
        end("no data from the peer for " + std::to_string(cfg_.link_timeout_s) + " s (link lost)");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    if (stop_.load()) end("stopping");  // else why_ was set by whoever ended the session
    ::shutdown(fd_, SHUT_RDWR);
    rx.join();
    for (auto& t : tx) t.join();
    std::lock_guard lock(why_mutex_);
    return why_;
  }

 private:
  // A bus error in a session thread: a removed bus is noticed (the daemon re-attaches), anything else ends it.
  void bus_failed(const bus::Error& e) {
    if (is_removed(e)) plane_.removed.store(true);
    end(std::string("bus: ") + e.what());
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
      end("seal failed: " + ch_.seal_error());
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
    try {
      send_loop_body(ob);
    } catch (const bus::Error& e) {
      bus_failed(e);
    } catch (const std::exception& e) {
      end(std::string("sender of '") + ob.name() + "': " + e.what());
    }
  }

  void send_loop_body(Outbound& ob) {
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
      if (cfg_.spin_us > 0) {  // a short busy wait first (DaemonConfig::spin_us)
        const int64_t until = bus::monotonic_ns() + int64_t{cfg_.spin_us} * 1000;
        bool ready = false;
        while (!(ready = ob.ready()) && bus::monotonic_ns() < until && alive_.load()) {
#if defined(__x86_64__) || defined(__i386__)
          __builtin_ia32_pause();
#endif
        }
        if (ready) continue;
      }
      ob.wait(bus::monotonic_ns() + 20'000'000);
    }
  }

  void receive_loop() {
    try {
      receive_loop_body();
    } catch (const bus::Error& e) {
      bus_failed(e);
    } catch (const std::exception& e) {
      end(std::string("receiver: ") + e.what());
    }
  }

  void receive_loop_body() {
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
      ssize_t n = -1;
      if (cfg_.spin_us > 0) {  // a short busy wait on the socket first (DaemonConfig::spin_us)
        const int64_t until = bus::monotonic_ns() + int64_t{cfg_.spin_us} * 1000;
        do {
          n = ::recv(fd_, buf.data(), buf.size(), MSG_DONTWAIT);
        } while (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && bus::monotonic_ns() < until && alive_.load());
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) n = ::recv(fd_, buf.data(), buf.size(), 0);
      } else {
        n = ::recv(fd_, buf.data(), buf.size(), 0);
      }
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
        end("refused a frame: " + std::string(channel_status_name(st)) +
            (ch_.open_error().empty() ? "" : ": " + ch_.open_error()));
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
          bus_failed(e);
          return false;
        }
        stats_.records_received += msg.data.count;
        stats_.newest_remote_t = msg.data.t_ns(msg.data.count - 1);
        if (msg.data.kind == static_cast<uint8_t>(bus::Kind::kLatest)) {  // the sender's window (kLatestInFlight)
          std::vector<std::byte> ack;
          encode_seq(ack, MsgType::kAck, msg.data.channel, it->second->next_wanted() - 1);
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
      case MsgType::kControl:
      case MsgType::kControlError:
      case MsgType::kControlEnd:
        end("a control message on a mirror session");
        return false;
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
  Plane& plane_;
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

// A control session, server side: relays bytes between the client (CONTROL messages in the secure channel) and
// the agent's Unix stream socket, until either closes. Returns why it ended.
class ControlRelay {
 public:
  ControlRelay(const DaemonConfig& cfg, int fd, SecureChannel channel, FrameReader reader, const std::atomic<bool>& stop)
      : cfg_(cfg), fd_(fd), ch_(std::move(channel)), reader_(std::move(reader)), stop_(stop) {}
  ControlRelay(const ControlRelay&) = delete;
  ControlRelay& operator=(const ControlRelay&) = delete;
  ~ControlRelay() {
    if (agent_ >= 0) ::close(agent_);
  }

  // After run(): the client or the agent closed (not an error).
  bool ended_normally() const noexcept { return normal_; }

  std::string run() {
    set_keepalive(fd_, 5, 2, 5);
    send_timeout(fd_);
    if (!send_frame(ch_.header())) return "send failed (header): " + errno_text(errno);
    if (const std::string err = connect_agent(); !err.empty()) {
      std::vector<std::byte> msg;
      encode_control(msg, MsgType::kControlError,
                     std::span(reinterpret_cast<const std::byte*>(err.data()), err.size()));
      (void)send_message(msg, /*final=*/true);
      return err;
    }
    std::vector<std::byte> buf(64 * 1024), msg;
    if (reader_.ready() > 0) {  // frames that came with the handshake's last recv()
      if (std::string why; !drain(why)) return why;
    }
    while (!stop_.load()) {
      pollfd p[2] = {{fd_, POLLIN, 0}, {agent_, POLLIN, 0}};
      const int r = ::poll(p, 2, 100);
      if (r < 0 && errno != EINTR) return "poll failed: " + errno_text(errno);
      if (r <= 0) continue;
      if (p[0].revents != 0) {
        const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
        if (n < 0 && errno == EINTR) continue;
        if (n == 0) {
          normal_ = true;
          return "the client closed the connection";
        }
        if (n < 0) return "receive failed: " + errno_text(errno);
        if (reader_.push({buf.data(), static_cast<size_t>(n)}) != FrameStatus::kOk) return "refused: " + reader_.error();
        if (std::string why; !drain(why)) return why;
      }
      if (p[1].revents != 0) {
        const ssize_t n = ::recv(agent_, buf.data(), buf.size(), 0);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {  // the agent closed its end (or its socket broke): nothing more will come
          const std::string why = n == 0 ? "the agent closed its end" : "the agent's socket failed: " + errno_text(errno);
          if (n == 0) {
            normal_ = true;
            msg.assign(1, static_cast<std::byte>(MsgType::kControlEnd));
          } else {
            encode_control(msg, MsgType::kControlError, std::span(reinterpret_cast<const std::byte*>(why.data()), why.size()));
          }
          (void)send_message(msg, /*final=*/true);
          return why;
        }
        encode_control(msg, MsgType::kControl, std::span<const std::byte>(buf.data(), static_cast<size_t>(n)));
        if (!send_message(msg)) return "send failed: " + errno_text(errno);
      }
    }
    msg.assign(1, static_cast<std::byte>(MsgType::kControlEnd));
    const std::string why = "the daemon is stopping";
    std::vector<std::byte> err;
    encode_control(err, MsgType::kControlError, std::span(reinterpret_cast<const std::byte*>(why.data()), why.size()));
    (void)send_message(err, /*final=*/true);
    return "stopping";
  }

 private:
  std::string connect_agent() {
    const std::string& path = cfg_.control_socket;
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    if (path.size() >= sizeof a.sun_path) {
      return "the robot's agent socket path is too long (" + std::to_string(path.size()) + " bytes, limit " +
             std::to_string(sizeof a.sun_path - 1) + "): " + path;
    }
    std::memcpy(a.sun_path, path.c_str(), path.size() + 1);
    agent_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (agent_ < 0) return "cannot make a Unix socket: " + errno_text(errno);
    if (::connect(agent_, reinterpret_cast<const sockaddr*>(&a), sizeof a) != 0) {
      const int err = errno;
      ::close(agent_);
      agent_ = -1;
      return "the robot's agent is not running (" + path + ": " + errno_text(err) + ")";
    }
    send_timeout(agent_);
    return "";
  }

  // Blocking writes that still notice the daemon's stop: a peer that does not read (the agent, or a client
  // that stopped reading) must not hold up a SIGTERM. SO_SNDTIMEO makes send() return every 100 ms.
  static void send_timeout(int fd) {
    const timeval tv{0, 100'000};
    ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  }
  bool write_all(int fd, std::span<const std::byte> data) {
    while (!data.empty()) {
      const ssize_t k = ::send(fd, data.data(), data.size(), MSG_NOSIGNAL);
      if (k < 0 && (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK)) {
        if (stop_.load()) return false;
        continue;
      }
      if (k <= 0) return false;
      data = data.subspan(static_cast<size_t>(k));
    }
    return true;
  }

  bool send_frame(const std::vector<std::byte>& payload) {
    std::vector<std::byte> wire;
    append_frame(wire, payload);
    return write_all(fd_, wire);
  }

  bool send_message(const std::vector<std::byte>& msg, bool final = false) {
    if (ch_.seal(msg, sealed_, final) != ChannelStatus::kOk) return false;
    return send_frame(sealed_);
  }

  bool write_agent(std::span<const std::byte> data) { return write_all(agent_, data); }

  // Opens the buffered frames and relays them; false with `why` when the session ends.
  bool drain(std::string& why) {
    std::vector<std::byte> plain;
    while (auto frame = reader_.pop()) {
      const ChannelStatus st = ch_.open(*frame, plain);
      if (st == ChannelStatus::kHeader) {
        have_header_ = true;
        continue;
      }
      if (!have_header_ || (st != ChannelStatus::kOk && st != ChannelStatus::kFinal)) {
        why = "refused a frame: " + std::string(channel_status_name(st)) +
              (ch_.open_error().empty() ? "" : ": " + ch_.open_error());
        return false;
      }
      Msg m;
      if (const MsgStatus s = parse(plain, m); s != MsgStatus::kOk) {
        why = std::string("refused a message: ") + to_string(s);
        return false;
      }
      if (m.type == MsgType::kControlEnd) {
        why = "the client ended the session";
        normal_ = true;
        return false;
      }
      if (m.type != MsgType::kControl) {
        why = "a mirror message on a control session";
        return false;
      }
      if (!write_agent(m.payload)) {
        why = "the agent's socket failed: " + errno_text(errno);
        std::vector<std::byte> msg;
        encode_control(msg, MsgType::kControlError, std::span(reinterpret_cast<const std::byte*>(why.data()), why.size()));
        (void)send_message(msg, /*final=*/true);
        return false;
      }
      if (st == ChannelStatus::kFinal) {
        why = "the client ended the session";
        normal_ = true;
        return false;
      }
    }
    return true;
  }

  const DaemonConfig& cfg_;
  int fd_;
  SecureChannel ch_;
  FrameReader reader_;
  const std::atomic<bool>& stop_;
  int agent_ = -1;
  bool have_header_ = false;
  bool normal_ = false;
  std::vector<std::byte> sealed_;
};

// The same refusal again and again (a wrong key, another schema) is said once, then every minute.
class SayOnce {
 public:
  explicit SayOnce(const DaemonConfig& cfg) : cfg_(cfg) {}
  void operator()(const std::string& line) {
    std::lock_guard lock(mutex_);
    const int64_t now = bus::monotonic_ns();
    if (line == last_ && now - last_ns_ < 60'000'000'000) {
      ++repeats_;
      return;
    }
    if (line == last_) {
      say(cfg_, "%s (%llu times in the last minute)", line.c_str(), static_cast<unsigned long long>(repeats_ + 1));
    } else {
      say(cfg_, "%s", line.c_str());
    }
    last_ = line;
    last_ns_ = now;
    repeats_ = 0;
  }
  void reset() {
    std::lock_guard lock(mutex_);
    last_.clear();
  }

 private:
  const DaemonConfig& cfg_;
  std::mutex mutex_;
  std::string last_;
  int64_t last_ns_ = 0;
  uint64_t repeats_ = 0;
};

// The daemon's state across sessions.
class Daemon {
 public:
  Daemon(const DaemonConfig& cfg, const Psk& psk, const std::atomic<bool>& stop)
      : cfg_(cfg), psk_(psk), stop_(stop), say_once_(cfg),
        mirror_(!cfg.send.empty() || !cfg.recv.empty()) {}

  // The first plane (errors are configuration errors: exit 2).
  void setup() {
    if (mirror_) plane_ = std::make_unique<Plane>(cfg_, stats_);
  }

  int serve(int listen_fd) {
    std::list<std::pair<std::thread, std::shared_ptr<std::atomic<bool>>>> threads;
    while (!stop_.load()) {
      for (auto it = threads.begin(); it != threads.end();) {  // reap finished sessions
        if (it->second->load()) {
          it->first.join();
          it = threads.erase(it);
        } else {
          ++it;
        }
      }
      maintain_plane();
      if (!wait_readable(listen_fd, bus::monotonic_ns() + 200'000'000, &stop_)) continue;
      const int fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_CLOEXEC);
      if (fd < 0) continue;
      set_nodelay(fd);
      auto finished = std::make_shared<std::atomic<bool>>(false);
      threads.emplace_back(std::thread([this, fd, finished] {
        try {
          serve_connection(fd);
        } catch (const std::exception& e) {
          say(cfg_, "session error: %s", e.what());
        }
        ::close(fd);
        finished->store(true);
      }), finished);
    }
    for (auto& t : threads) t.first.join();
    return 0;
  }

  int connect_loop() {
    double backoff = cfg_.backoff_s;
    auto pause = [&] {
      const int64_t until = bus::monotonic_ns() + ns_of(backoff);
      while (!stop_.load() && bus::monotonic_ns() < until) std::this_thread::sleep_for(std::chrono::milliseconds(10));
      backoff = std::min(backoff * 2, cfg_.backoff_max_s);
    };
    while (!stop_.load()) {
      maintain_plane();
      if (!plane_ || plane_->gone()) {
        pause();
        continue;
      }
      std::string why;
      const int fd = connect_tcp(cfg_.host, cfg_.port, cfg_.handshake_timeout_s, why);
      if (fd < 0) {
        stats_.set_error(why);
        pause();
        continue;
      }
      Handshake hs(Role::kClient, psk_, hello());
      FrameReader reader;  // kMaxFrame: a HELLO (<= kMaxHelloBytes) fits, and so does every later frame
      auto channel = run_handshake(fd, hs, reader, bus::monotonic_ns() + ns_of(cfg_.handshake_timeout_s), &stop_, why,
                                   {&stats_.bytes_sent, &stats_.bytes_received});
      if (!channel) {
        if (!stop_.load()) say_once_("session refused: " + why);
        stats_.set_error(why);
        ::close(fd);
        pause();
        continue;
      }
      backoff = cfg_.backoff_s;
      run_mirror(fd, std::move(*channel), std::move(reader), hs.peer_hello().bus_epoch);
      ::close(fd);
    }
    return 0;
  }

 private:
  // The HELLO of this side (its channels, its bus epoch, the sessions it offers or asks for).
  Hello hello() {
    std::lock_guard lock(plane_mutex_);
    Hello h;
    h.ns = mirror_ ? cfg_.ns : "";
    h.sessions = 0;
    if (mirror_) h.sessions |= session_bit(SessionKind::kMirror);
    if (cfg_.server && !cfg_.control_socket.empty()) h.sessions |= session_bit(SessionKind::kControl);
    if (plane_) {
      h.channels = plane_->schemas;
      h.bus_epoch = plane_->epoch;
    }
    return h;
  }

  // After this host's bus was removed or replaced: attach to the new one when it is there. Only between mirror
  // sessions (a session uses the plane): skipped while one runs, which ends soon (it notices the removal).
  void maintain_plane() {
    if (!mirror_ || (plane_ && !plane_->gone())) return;
    std::unique_lock run(mirror_run_, std::try_to_lock);
    if (!run.owns_lock()) return;
    if (plane_ && !plane_->gone()) return;
    const int64_t now = bus::monotonic_ns();
    if (now < next_attach_ns_) return;
    next_attach_ns_ = now + 200'000'000;
    std::unique_ptr<Plane> fresh;  // the old plane stays until then: its HELLO (the same schemas) is served
    try {
      fresh = std::make_unique<Plane>(cfg_, stats_);
    } catch (const bus::Error& e) {
      if (e.code() != bus::ErrorCode::kSegmentNotFound) say_once_(std::string("cannot attach to the bus again: ") + e.what());
      return;
    }
    say(cfg_, "attached to the new bus '%s'", cfg_.ns.c_str());
    std::unique_ptr<Plane> old;
    {
      std::lock_guard lock(plane_mutex_);
      old = std::move(plane_);
      plane_ = std::move(fresh);
    }
    old.reset();  // its reporter thread is joined outside the lock
  }

  void serve_connection(int fd) {
    Handshake hs(Role::kServer, psk_, hello());
    FrameReader reader;
    std::string why;
    auto channel = run_handshake(fd, hs, reader, bus::monotonic_ns() + ns_of(cfg_.handshake_timeout_s), &stop_, why,
                                 {&stats_.bytes_sent, &stats_.bytes_received});
    if (!channel) {
      if (!stop_.load()) say_once_("session refused: " + why);
      if (mirror_) stats_.set_error(why);
      return;
    }
    if (hs.session() == SessionKind::kControl) {
      ControlRelay relay(cfg_, fd, std::move(*channel), std::move(reader), stop_);
      why = relay.run();
      // A CLI command is a session: only the unusual ends are worth a line.
      if (!stop_.load() && !relay.ended_normally()) say(cfg_, "control session ended: %s", why.c_str());
      return;
    }
    // A mirror session: the newest wins. Ask the running one to end, then wait for it.
    uint64_t ticket = 0;
    {
      std::lock_guard lock(current_mutex_);
      ticket = ++tickets_;
      if (current_ != nullptr) current_->end("replaced by a newer session from the peer");
    }
    std::lock_guard run(mirror_run_);
    {
      std::lock_guard lock(current_mutex_);
      if (ticket != tickets_) return;  // a newer one came meanwhile: it runs next
    }
    if (!plane_ || plane_->gone() || plane_->epoch != hs.local_hello().bus_epoch) {
      say(cfg_, "session refused: this host's bus is being recreated");
      return;
    }
    run_mirror(fd, std::move(*channel), std::move(reader), hs.peer_hello().bus_epoch, ticket);
  }

  // Runs one mirror session (the caller holds mirror_run_ on a server).
  void run_mirror(int fd, SecureChannel channel, FrameReader reader, uint64_t peer_epoch, uint64_t ticket = 0) {
    if (sessions_++ > 0) ++stats_.reconnects;
    stats_.connected = true;
    say(cfg_, "connected (session %llu)", static_cast<unsigned long long>(sessions_));
    say_once_.reset();
    plane_->apply_peer_epoch(peer_epoch);
    Session s(cfg_, fd, std::move(channel), std::move(reader), *plane_, stats_, stop_);
    {
      std::lock_guard lock(current_mutex_);
      if (cfg_.server && ticket != tickets_) s.end("replaced by a newer session from the peer");
      current_ = &s;
    }
    const std::string why = s.run();
    {
      std::lock_guard lock(current_mutex_);
      current_ = nullptr;
    }
    stats_.connected = false;
    if (!stop_.load()) {
      say(cfg_, "session ended: %s", why.c_str());
      stats_.set_error(why);
    }
  }

  const DaemonConfig& cfg_;
  const Psk& psk_;
  const std::atomic<bool>& stop_;
  SayOnce say_once_;
  const bool mirror_;
  Stats stats_;
  std::mutex plane_mutex_;  // plane_ (the pointer) against hello() in connection threads
  std::unique_ptr<Plane> plane_;
  int64_t next_attach_ns_ = 0;
  std::mutex mirror_run_;  // one mirror session at a time
  std::mutex current_mutex_;
  Session* current_ = nullptr;
  uint64_t tickets_ = 0;
  uint64_t sessions_ = 0;
};

}  // namespace

int run_daemon(const DaemonConfig& cfg, const std::atomic<bool>& stop) {
  const bool mirror = !cfg.send.empty() || !cfg.recv.empty();
  if (!mirror && cfg.control_socket.empty()) {
    std::fprintf(stderr, "%s: error: nothing to do: no channels to mirror and no control socket\n", cfg.name.c_str());
    return 2;
  }
  if (!cfg.server && !cfg.control_socket.empty()) {
    std::fprintf(stderr, "%s: error: a control socket is served by the listening side (the robot), not a connecting one\n",
                 cfg.name.c_str());
    return 2;
  }
  Psk psk;
  std::optional<Daemon> d;
  try {
    psk = load_psk(cfg.key_file);
    d.emplace(cfg, psk, stop);
    d->setup();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", cfg.name.c_str(), e.what());
    return 2;
  }
  if (!cfg.server) return d->connect_loop();

  std::string err;
  const auto addr = resolve(cfg.host, cfg.port, err);
  if (!addr) {
    std::fprintf(stderr, "%s: error: %s\n", cfg.name.c_str(), err.c_str());
    return 2;
  }
  const int listen_fd = tcp_socket();
  const int one = 1;
  ::setsockopt(listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (::bind(listen_fd, reinterpret_cast<const sockaddr*>(&*addr), sizeof *addr) != 0 || ::listen(listen_fd, 16) != 0) {
    std::fprintf(stderr, "%s: error: cannot listen on %s:%u: %s\n", cfg.name.c_str(), cfg.host.c_str(), cfg.port,
                 std::strerror(errno));
    ::close(listen_fd);
    return 2;
  }
  say(cfg, "listening on %s:%u%s%s", cfg.host.c_str(), cfg.port, cfg.control_socket.empty() ? "" : ", control: ",
      cfg.control_socket.c_str());
  const int rc = d->serve(listen_fd);
  ::close(listen_fd);
  return rc;
}

}  // namespace ballu::sync

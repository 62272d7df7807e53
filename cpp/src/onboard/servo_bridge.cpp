#include "ballu/onboard/servo_bridge.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cstring>

#include "ballu/bus/clock.hpp"
#include "ballu/bus/error.hpp"

namespace ballu::onboard {

namespace {
constexpr size_t kLatencyWindow = 4096;
}

ServoBridge::ServoBridge(drivers::ServoDriver& driver, const bus::Bus& shm, ServoBridgeConfig config)
    : driver_(driver),
      cfg_(std::move(config)),
      cmd_r_(shm.latest_reader(cfg_.knee_cmd_channel)),
      servo_w_(shm.writer(cfg_.servo_cmd_channel)) {
  using bus::DType;
  if (cfg_.knee_table_rad.size() < 2 || cfg_.knee_table_rad.size() != cfg_.servo_table_rad.size()) {
    throw bus::Error(bus::ErrorCode::kInvalidArgument, "servo bridge: the knee→servo table needs >= 2 matching points");
  }
  for (size_t i = 1; i < cfg_.knee_table_rad.size(); ++i) {
    if (!(cfg_.knee_table_rad[i] > cfg_.knee_table_rad[i - 1])) {
      throw bus::Error(bus::ErrorCode::kInvalidArgument, "servo bridge: knee angles of the table must increase");
    }
  }
  const auto& c = cmd_r_.channel();
  cmd_f_ = {bus::field(c, "knee_target_rad", DType::kFloat64, 2), bus::field(c, "enable", DType::kBool, 1)};
  const auto& s = servo_w_.channel();
  servo_f_ = {bus::field(s, "t_ns", DType::kInt64, 1), bus::field(s, "pulse_us", DType::kFloat64, 2),
              bus::field(s, "knee_cmd_seq", DType::kUInt64, 1), bus::field(s, "enabled", DType::kBool, 1),
              bus::field(s, "watchdog_tripped", DType::kBool, 1)};
  cmd_rec_.resize(c.record_size);
  servo_rec_.resize(s.record_size);
  latencies_.resize(kLatencyWindow);
}

ServoBridge::~ServoBridge() { stop(); }

double ServoBridge::servo_angle(double knee) const noexcept {
  const auto& k = cfg_.knee_table_rad;
  const auto& m = cfg_.servo_table_rad;
  if (knee <= k.front()) return m.front();
  if (knee >= k.back()) return m.back();
  const size_t i = static_cast<size_t>(std::upper_bound(k.begin(), k.end(), knee) - k.begin());
  const double f = (knee - k[i - 1]) / (k[i] - k[i - 1]);
  return m[i - 1] + f * (m[i] - m[i - 1]);
}

void ServoBridge::start() {
  if (thread_.joinable()) return;
  stop_.store(false);
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] { loop(); });
  pthread_setname_np(thread_.native_handle(), "ballu-servo-cmd");
  if (cfg_.rt_priority > 0) {
    sched_param sp{};
    sp.sched_priority = cfg_.rt_priority;
    const int rc = pthread_setschedparam(thread_.native_handle(), SCHED_FIFO, &sp);
    std::lock_guard lock(mutex_);
    realtime_ = rc == 0;
    if (rc != 0) realtime_note_ = std::string("SCHED_FIFO ") + std::to_string(cfg_.rt_priority) + " refused: " + std::strerror(rc);
  }
}

void ServoBridge::stop() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  running_.store(false, std::memory_order_release);
}

void ServoBridge::publish() {
  const drivers::ServoStatus st = driver_.status();
  bus::put_one(servo_rec_.data(), servo_f_.t, st.t_ns);
  bus::put(servo_rec_.data(), servo_f_.pulse, st.pulse_us);
  bus::put_one(servo_rec_.data(), servo_f_.seq, static_cast<uint64_t>(st.command_seq));
  bus::put_one(servo_rec_.data(), servo_f_.enabled, st.enabled);
  bus::put_one(servo_rec_.data(), servo_f_.tripped, st.watchdog_tripped);
  servo_w_.write(servo_rec_.data(), servo_rec_.size());
  published_.fetch_add(1, std::memory_order_relaxed);
  last_publish_ns_ = bus::monotonic_ns();
}

void ServoBridge::loop() {
  try {
    publish();
    while (!stop_.load(std::memory_order_relaxed)) {
      const int64_t deadline = std::min(last_publish_ns_ + cfg_.publish_every_ns, bus::monotonic_ns() + 20'000'000);
      const bus::ReadResult r = cmd_r_.wait(cmd_rec_.data(), cmd_rec_.size(), deadline);
      if (r.seq != 0 && !r.corrupt) {
        double knee[2];
        bus::get(cmd_rec_.data(), cmd_f_.target, knee);
        const bool enable = bus::get_one<bool>(cmd_rec_.data(), cmd_f_.enable);
        const double servo[2] = {servo_angle(knee[0]), servo_angle(knee[1])};
        driver_.command(servo, enable, r.t_ns, r.seq);
        driver_.step(bus::monotonic_ns());  // apply now, not at the driver's next tick
        commands_.fetch_add(1, std::memory_order_relaxed);
        last_command_ns_.store(r.t_ns, std::memory_order_relaxed);
        publish();
        std::lock_guard lock(mutex_);
        latencies_[latency_count_++ % kLatencyWindow] = last_publish_ns_ - r.t_ns;
      } else if (bus::monotonic_ns() >= last_publish_ns_ + cfg_.publish_every_ns) {
        publish();
      }
    }
  } catch (const std::exception& e) {
    std::lock_guard lock(mutex_);
    error_ = e.what();
  }
  running_.store(false, std::memory_order_release);
}

ServoBridgeReport ServoBridge::report() const {
  ServoBridgeReport rep;
  rep.running = running();
  rep.commands = commands_.load(std::memory_order_relaxed);
  rep.published = published_.load(std::memory_order_relaxed);
  rep.last_command_ns = last_command_ns_.load(std::memory_order_relaxed);
  std::vector<int64_t> v;
  {
    std::lock_guard lock(mutex_);
    rep.error = error_;
    rep.realtime = realtime_;
    rep.realtime_note = realtime_note_;
    v.assign(latencies_.begin(), latencies_.begin() + static_cast<std::ptrdiff_t>(std::min(latency_count_, kLatencyWindow)));
    rep.command_to_publish.count = latency_count_;
  }
  if (!v.empty()) {
    std::sort(v.begin(), v.end());
    rep.command_to_publish.p50_ns = v[v.size() / 2];
    rep.command_to_publish.p99_ns = v[std::min(v.size() - 1, v.size() * 99 / 100)];
    rep.command_to_publish.max_ns = v.back();
  }
  return rep;
}

}  // namespace ballu::onboard

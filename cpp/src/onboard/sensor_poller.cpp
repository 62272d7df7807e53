#include "ballu/onboard/sensor_poller.hpp"

#include <pthread.h>
#include <sched.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>
#include <numbers>

#include "ballu/bus/clock.hpp"

namespace ballu::onboard {

namespace {

constexpr const char* kEncoderNames[4] = {"enc_left_hip", "enc_right_hip", "enc_left_knee", "enc_right_knee"};

void sleep_until(int64_t t_ns) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(t_ns / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(t_ns % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

double wrap_pi(double a) {
  a = std::fmod(a + std::numbers::pi, 2 * std::numbers::pi);
  if (a < 0) a += 2 * std::numbers::pi;
  return a - std::numbers::pi;
}

}  // namespace

struct SensorPoller::Task {
  enum Kind { kImu, kTof, kEncoders } kind;
  size_t index = 0;        // ToF sensor index
  int64_t period_ns = 0;
  int64_t due_ns = 0;      // next grid point
  int64_t retry_ns = 0;    // a not-ready retry before the next grid point (0: none)
  bool retried = false;    // this period's sample needed a retry (its time re-locks the grid)
  std::string name;
};

SensorPoller::SensorPoller(hw::I2cBus& i2c, const bus::Bus& shm, PollerConfig config)
    : i2c_(i2c), cfg_(std::move(config)) {
  using bus::DType;
  if (cfg_.imu && !cfg_.imu_channel.empty()) {
    imu_w_.emplace(shm.writer(cfg_.imu_channel));
    const auto& ch = imu_w_->channel();
    imu_f_ = {bus::field(ch, "t_ns", DType::kInt64, 1), bus::field(ch, "accel_m_per_s2", DType::kFloat32, 3),
              bus::field(ch, "gyro_rad_per_s", DType::kFloat32, 3), bus::field(ch, "temp_c", DType::kFloat32, 1),
              bus::field(ch, "status", DType::kUInt8, 1)};
    imu_rec_.resize(imu_w_->record_size());
  }
  if (!cfg_.tof.empty() && !cfg_.tof_channel.empty()) {
    tof_w_.emplace(shm.writer(cfg_.tof_channel));
    const auto& ch = tof_w_->channel();
    tof_f_ = {bus::field(ch, "t_ns", DType::kInt64, 1), bus::field(ch, "sensor", DType::kUInt8, 1),
              bus::field(ch, "range_status", DType::kUInt8, 1), bus::field(ch, "range_m", DType::kFloat32, 1)};
    tof_rec_.resize(tof_w_->record_size());
  }
  if (cfg_.encoders && !cfg_.joint_enc_channel.empty()) {
    enc_w_.emplace(shm.writer(cfg_.joint_enc_channel));
    const auto& ch = enc_w_->channel();
    enc_f_ = {bus::field(ch, "t_ns", DType::kInt64, 1), bus::field(ch, "angle_rad", DType::kFloat64, 4),
              bus::field(ch, "valid", DType::kBool, 4)};
    enc_rec_.resize(enc_w_->record_size());
  }
  if (imu_w_) {
    imu_ = std::make_unique<drivers::Ism330dhcx>(i2c_, cfg_.imu_config);
    const double rate = cfg_.imu_config.odr_hz / std::max(1u, cfg_.imu_divisor);
    tasks_.push_back({Task::kImu, 0, static_cast<int64_t>(std::llround(1e9 / rate)), 0, 0, false, "imu"});
  }
  if (tof_w_) {
    for (size_t i = 0; i < cfg_.tof.size(); ++i) {
      tof_.push_back(std::make_unique<drivers::Vl53l0x>(i2c_, cfg_.tof[i]));
      tasks_.push_back({Task::kTof, i, static_cast<int64_t>(cfg_.tof[i].timing_budget_us) * 1000, 0, 0, false,
                        cfg_.tof.size() == 2 ? (i == 0 ? "tof_left" : "tof_right") : "tof_" + std::to_string(i)});
    }
  }
  if (enc_w_) {
    for (size_t i = 0; i < 4; ++i) enc_[i] = std::make_unique<drivers::Am4096>(i2c_, cfg_.encoder_config[i]);
    tasks_.push_back({Task::kEncoders, 0, static_cast<int64_t>(std::llround(1e9 / cfg_.encoder_rate_hz)), 0, 0,
                      false, "joint_enc"});
  }
  stats_ = std::vector<IntervalStats>(tasks_.size());
  samples_ = std::vector<std::atomic<uint64_t>>(tasks_.size());
  not_ready_ = std::vector<std::atomic<uint64_t>>(tasks_.size());
  health_copy_.resize((imu_ ? 1 : 0) + tof_.size() + (enc_w_ ? 4 : 0));
}

SensorPoller::~SensorPoller() { stop(); }

size_t SensorPoller::init() {
  const int64_t now = bus::monotonic_ns();
  size_t ok = 0;
  if (imu_) ok += imu_->init(now) ? 1u : 0u;
  for (auto& t : tof_) ok += t->init(now) ? 1u : 0u;
  if (enc_w_) {
    for (auto& e : enc_) ok += e->init(now) ? 1u : 0u;
  }
  std::lock_guard lock(health_mutex_);
  size_t k = 0;
  if (imu_) health_copy_[k++] = imu_->health();
  for (auto& t : tof_) health_copy_[k++] = t->health();
  if (enc_w_) {
    for (auto& e : enc_) health_copy_[k++] = e->health();
  }
  return ok;
}

void SensorPoller::start() {
  if (thread_.joinable()) return;
  stop_.store(false, std::memory_order_relaxed);
  const int64_t t0 = bus::monotonic_ns() + 1'000'000;
  for (size_t i = 0; i < tasks_.size(); ++i) {
    // Stagger the first polls so the tasks do not all fall on the same instant.
    tasks_[i].due_ns = t0 + static_cast<int64_t>(i) * 250'000;
    tasks_[i].retry_ns = 0;
    tasks_[i].retried = false;
  }
  running_.store(true, std::memory_order_release);
  thread_ = std::thread([this] { loop(); });
  pthread_setname_np(thread_.native_handle(), "ballu-poller");  // `top -H`, /proc/PID/task/TID/comm
  if (cfg_.rt_priority > 0) {
    sched_param sp{};
    sp.sched_priority = cfg_.rt_priority;
    const int rc = pthread_setschedparam(thread_.native_handle(), SCHED_FIFO, &sp);
    realtime_ = rc == 0;
    if (rc != 0) realtime_note_ = std::string("SCHED_FIFO ") + std::to_string(cfg_.rt_priority) + " refused: " + std::strerror(rc);
  }
}

void SensorPoller::stop() {
  stop_.store(true, std::memory_order_relaxed);
  if (thread_.joinable()) thread_.join();
  running_.store(false, std::memory_order_release);
}

void SensorPoller::loop() {
  try {
    while (!stop_.load(std::memory_order_relaxed)) {
      // The earliest task (a handful of tasks: a linear scan).
      Task* next = nullptr;
      int64_t when = std::numeric_limits<int64_t>::max();
      for (Task& t : tasks_) {
        const int64_t w = t.retry_ns ? t.retry_ns : t.due_ns;
        if (w < when) {
          when = w;
          next = &t;
        }
      }
      if (next == nullptr) {
        sleep_until(bus::monotonic_ns() + 10'000'000);
        continue;
      }
      // Sleep in slices of at most 20 ms so stop() is prompt.
      const int64_t now0 = bus::monotonic_ns();
      if (when > now0) {
        if (when - now0 > 20'000'000) {
          sleep_until(now0 + 20'000'000);
          continue;
        }
        sleep_until(when);
      }
      run_task(*next, bus::monotonic_ns());
      loops_.fetch_add(1, std::memory_order_relaxed);
    }
  } catch (const std::exception& e) {
    std::lock_guard lock(error_mutex_);
    error_ = e.what();
  }
  running_.store(false, std::memory_order_release);
}

void SensorPoller::run_task(Task& t, int64_t now) {
  const size_t ti = static_cast<size_t>(&t - tasks_.data());
  // Chips with a data-ready flag (IMU, ToF) set the pace. Their grid runs 1 % faster than the nominal period,
  // so it drifts early against the chip; a poll that finds no new data is retried after `not_ready_retry_ns`,
  // and the sample a retry finds re-locks the grid: the next poll is due one period after it, minus a guard
  // (a twentieth of the period, at most 1 ms). So the poller follows the chip's own oscillator (faster or
  // slower than ours) with a retry every few periods, and a late poll (the bus busy with another chip) does
  // not shift the grid: no sample is skipped. Encoders have no data-ready flag: a fixed grid.
  auto reschedule = [&](drivers::ReadResult r) {
    // (an IMU read at a divisor of its ODR always finds data: it is read on a fixed grid too)
    const bool paced = t.kind == Task::kTof || (t.kind == Task::kImu && cfg_.imu_divisor <= 1);
    if (r == drivers::ReadResult::kNotReady && now + cfg_.not_ready_retry_ns < t.due_ns + t.period_ns) {
      not_ready_[ti].fetch_add(1, std::memory_order_relaxed);
      t.retry_ns = now + cfg_.not_ready_retry_ns;
      t.retried = true;
      return;
    }
    t.retry_ns = 0;
    if (paced && r == drivers::ReadResult::kNew) {
      const int64_t fast = t.period_ns - t.period_ns / 100;
      const int64_t guard = std::min<int64_t>(t.period_ns / 20, 1'000'000);
      if (t.retried || t.due_ns + fast <= now) {
        t.due_ns = now + t.period_ns - guard;  // locked onto the sample just found
      } else {
        t.due_ns += fast;
      }
      t.retried = false;
      return;
    }
    t.retried = false;
    if (t.due_ns <= now) {
      t.due_ns += t.period_ns;
      if (t.due_ns <= now) t.due_ns += ((now - t.due_ns) / t.period_ns + 1) * t.period_ns;  // skipped: stay on grid
    }
  };
  size_t hk = 0;  // index into health_copy_
  switch (t.kind) {
    case Task::kImu: {
      drivers::ImuSample s{};
      const auto r = imu_->read(now, s);
      if (r == drivers::ReadResult::kNew) {
        bus::put_one(imu_rec_.data(), imu_f_.t, s.t_ns);
        bus::put(imu_rec_.data(), imu_f_.accel, s.accel_m_per_s2);
        bus::put(imu_rec_.data(), imu_f_.gyro, s.gyro_rad_per_s);
        bus::put_one(imu_rec_.data(), imu_f_.temp, s.temp_c);
        bus::put_one(imu_rec_.data(), imu_f_.status, s.status);
        imu_w_->write(imu_rec_.data(), imu_rec_.size());
        stats_[ti].event(s.t_ns);
        samples_[ti].fetch_add(1, std::memory_order_relaxed);
      }
      {
        std::lock_guard lock(health_mutex_);
        health_copy_[0] = imu_->health();
      }
      reschedule(r);
      break;
    }
    case Task::kTof: {
      drivers::TofSample s{};
      auto& drv = *tof_[t.index];
      const auto r = drv.read(now, s);
      if (r == drivers::ReadResult::kNew) {
        bus::put_one(tof_rec_.data(), tof_f_.t, s.t_ns);
        bus::put_one(tof_rec_.data(), tof_f_.sensor, static_cast<uint8_t>(t.index));
        bus::put_one(tof_rec_.data(), tof_f_.status, s.range_status);
        bus::put_one(tof_rec_.data(), tof_f_.range, s.range_m);
        tof_w_->write(tof_rec_.data(), tof_rec_.size());
        stats_[ti].event(s.t_ns);
        samples_[ti].fetch_add(1, std::memory_order_relaxed);
      }
      hk = (imu_ ? 1 : 0) + t.index;
      {
        std::lock_guard lock(health_mutex_);
        health_copy_[hk] = drv.health();
      }
      reschedule(r);
      break;
    }
    case Task::kEncoders: {
      double angle[4];
      bool valid[4];
      int64_t t_ns = now;
      for (size_t i = 0; i < 4; ++i) {
        drivers::EncoderSample s{};
        const auto r = enc_[i]->read(now, s);
        const bool ok = r == drivers::ReadResult::kNew && s.valid;
        valid[i] = ok;
        angle[i] = ok ? wrap_pi(s.angle_rad - cfg_.encoder_zero_rad[i]) : std::numeric_limits<double>::quiet_NaN();
        if (i == 0) t_ns = r == drivers::ReadResult::kNew ? s.t_ns : now;
      }
      bus::put_one(enc_rec_.data(), enc_f_.t, t_ns);
      bus::put(enc_rec_.data(), enc_f_.angle, angle);
      bus::put(enc_rec_.data(), enc_f_.valid, valid);
      enc_w_->write(enc_rec_.data(), enc_rec_.size());
      stats_[ti].event(t_ns);
      samples_[ti].fetch_add(1, std::memory_order_relaxed);
      hk = (imu_ ? 1 : 0) + tof_.size();
      {
        std::lock_guard lock(health_mutex_);
        for (size_t i = 0; i < 4; ++i) health_copy_[hk + i] = enc_[i]->health();
      }
      reschedule(drivers::ReadResult::kNew);
      break;
    }
  }
}

PollerReport SensorPoller::report() const {
  PollerReport rep;
  rep.running = running();
  {
    std::lock_guard lock(error_mutex_);
    rep.error = error_;
  }
  rep.realtime = realtime_;
  rep.realtime_note = realtime_note_;
  rep.loops = loops_.load(std::memory_order_relaxed);
  std::vector<drivers::Health> h;
  {
    std::lock_guard lock(health_mutex_);
    h = health_copy_;
  }
  size_t hk = 0;
  for (size_t ti = 0; ti < tasks_.size(); ++ti) {
    const Task& t = tasks_[ti];
    const size_t n = t.kind == Task::kEncoders ? 4 : 1;
    for (size_t i = 0; i < n; ++i, ++hk) {
      SensorReport s;
      s.name = t.kind == Task::kEncoders ? kEncoderNames[i] : t.name;
      const drivers::Health& d = h[hk];
      s.state = d.state;
      s.reads = d.reads;
      s.errors = d.errors;
      s.retries = d.retries;
      s.reinits = d.reinits;
      s.last_good_ns = d.last_good_ns;
      s.last_error = d.last_error ? d.last_error : "";
      s.samples = samples_[ti].load(std::memory_order_relaxed);
      s.not_ready = not_ready_[ti].load(std::memory_order_relaxed);
      s.rate_hz = 1e9 / static_cast<double>(t.period_ns);
      s.period = stats_[ti].summary();
      rep.sensors.push_back(std::move(s));
    }
  }
  return rep;
}

}  // namespace ballu::onboard

#include "ballu/drivers/servo.hpp"

#include <pthread.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <sstream>

#include "ballu/bus/clock.hpp"

namespace ballu::drivers {

// ---- calibration ----

double ServoCalibration::pulse_us(double angle) const {
  return pulse_a_us + (angle - angle_a_rad) * ((pulse_b_us - pulse_a_us) / (angle_b_rad - angle_a_rad));
}

double ServoCalibration::angle_rad(double pulse) const {
  return angle_a_rad + (pulse - pulse_a_us) * ((angle_b_rad - angle_a_rad) / (pulse_b_us - pulse_a_us));
}

std::string ServoCalibration::check() const {
  for (double v : {angle_a_rad, pulse_a_us, angle_b_rad, pulse_b_us, min_pulse_us, max_pulse_us})
    if (!std::isfinite(v)) return "a calibration value is not finite";
  if (angle_a_rad == angle_b_rad) return "the two calibration points have the same angle";
  if (pulse_a_us == pulse_b_us) return "the two calibration points have the same pulse";
  if (min_pulse_us < 0) return "min_pulse_us is negative";
  if (!(min_pulse_us < max_pulse_us)) return "the pulse limits are reversed (min_pulse_us >= max_pulse_us)";
  if (pulse_a_us < min_pulse_us || pulse_a_us > max_pulse_us || pulse_b_us < min_pulse_us ||
      pulse_b_us > max_pulse_us)
    return "a calibration pulse is outside [min_pulse_us, max_pulse_us]";
  return "";
}

std::string ServoConfig::check() const {
  if (!std::isfinite(period_us) || period_us <= 0) return "period_us must be > 0";
  if (tick_ns <= 0) return "tick_ns must be > 0";
  if (watchdog_timeout_ns <= tick_ns) return "watchdog_timeout_ns must be longer than a tick";
  if (!std::isfinite(safe.angle_rad)) return "the safe angle is not finite";
  for (int i = 0; i < 2; ++i) {
    const std::string who = "servo " + std::to_string(i) + ": ";
    const ServoCalibration& c = calibration[i];
    const ServoLimits& l = limits[i];
    if (std::string e = c.check(); !e.empty()) return who + e;
    if (c.max_pulse_us > period_us) return who + "max_pulse_us is longer than the period";
    if (!std::isfinite(l.min_angle_rad) || !std::isfinite(l.max_angle_rad) || !(l.min_angle_rad < l.max_angle_rad))
      return who + "the angle limits are reversed or not finite";
    if (!std::isfinite(l.max_rate_rad_per_s) || l.max_rate_rad_per_s <= 0) return who + "max_rate_rad_per_s must be > 0";
    constexpr double kEps = 1e-9;
    for (double a : {l.min_angle_rad, l.max_angle_rad}) {
      const double p = c.pulse_us(a);
      if (p < c.min_pulse_us - kEps || p > c.max_pulse_us + kEps) {
        std::ostringstream os;
        os << who << "angle " << a << " rad maps to " << p << " us, outside [" << c.min_pulse_us << ", "
           << c.max_pulse_us << "]";
        return os.str();
      }
    }
  }
  return "";
}

// ---- the driver ----

ServoDriver::ServoDriver(std::array<hw::PwmOutput*, 2> outputs, const ServoConfig& cfg, Clock clock)
    : outputs_(outputs), cfg_(cfg), clock_(clock ? std::move(clock) : Clock([] { return bus::monotonic_ns(); })) {
  for (int i = 0; i < 2; ++i) {
    const ServoLimits& l = cfg_.limits[i];
    const double a = std::clamp(cfg_.safe.angle_rad, std::min(l.min_angle_rad, l.max_angle_rad),
                                std::max(l.min_angle_rad, l.max_angle_rad));
    status_.angle_rad[i] = a;
    status_.pulse_us[i] = cfg_.calibration[i].pulse_us(a);
  }
}

ServoDriver::~ServoDriver() { stop(); }

uint64_t ServoDriver::to_ns(double pulse_us) const noexcept {
  const double ns = std::clamp(pulse_us * 1000.0, 0.0, cfg_.period_us * 1000.0);
  return static_cast<uint64_t>(std::llround(ns));
}

hw::PwmStatus ServoDriver::open() {
  if (std::string e = cfg_.check(); !e.empty()) return {EINVAL, "servo config: " + e};
  for (hw::PwmOutput* o : outputs_)
    if (o == nullptr) return {EINVAL, "servo: an output is missing"};
  const uint64_t period_ns = static_cast<uint64_t>(std::llround(cfg_.period_us * 1000.0));
  for (hw::PwmOutput* o : outputs_) {
    hw::PwmStatus st = o->open(period_ns);
    if (!st) return st;
  }
  {
    std::lock_guard lock(step_mutex_);
    for (Output& o : out_) o = Output{};  // open() set a zero pulse; the enable state is not known
  }
  step(clock_());  // no command yet: the safe state
  std::lock_guard lock(mutex_);
  if (status_.pwm_error != 0) return {status_.pwm_error, status_.pwm_error_what};
  return {};
}

void ServoDriver::command(const double target_rad[2], bool enable, int64_t command_t_ns, uint64_t seq) {
  if (!std::isfinite(target_rad[0]) || !std::isfinite(target_rad[1])) {
    std::lock_guard lock(mutex_);
    ++status_.rejected;
    return;
  }
  const int64_t now = clock_();
  const int64_t t = std::min(command_t_ns, now);  // a future time must not postpone the watchdog
  bool changed;
  {
    std::lock_guard lock(mutex_);
    if (have_command_ && t < command_t_ns_) return;  // older than the one held: out of order
    changed = !have_command_ || target_[0] != target_rad[0] || target_[1] != target_rad[1] ||
              command_enable_ != enable || status_.watchdog_tripped;
    have_command_ = true;
    target_[0] = target_rad[0];
    target_[1] = target_rad[1];
    command_enable_ = enable;
    command_t_ns_ = t;
    status_.command_seq = seq;
  }
  if (changed) {  // a refresh of the same target only moves the watchdog's deadline: no need to wake
    {
      std::lock_guard lock(thread_mutex_);
      kick_ = true;
    }
    wake_.notify_one();
  }
}

void ServoDriver::step(int64_t now_ns) {
  std::lock_guard step_lock(step_mutex_);
  bool enable;
  double pulse[2];
  {
    std::lock_guard lock(mutex_);
    const bool tripped = !have_command_ || now_ns - command_t_ns_ > cfg_.watchdog_timeout_ns;
    if (tripped && !status_.watchdog_tripped) ++status_.trips;
    status_.watchdog_tripped = tripped;

    double target[2] = {status_.angle_rad[0], status_.angle_rad[1]};
    if (!tripped) {
      enable = command_enable_;
      if (enable) {
        target[0] = target_[0];
        target[1] = target_[1];
      }
    } else {
      switch (cfg_.safe.kind) {
        case SafeState::kHold:
          enable = status_.enabled && have_output_;
          break;
        case SafeState::kAngle:
          enable = true;
          target[0] = target[1] = cfg_.safe.angle_rad;
          break;
        case SafeState::kLimp:
        default:
          enable = false;
          break;
      }
    }
    const int64_t max_dt = static_cast<int64_t>(kMaxStepTicks) * cfg_.tick_ns;
    const int64_t dt_ns = stepped_ ? std::clamp<int64_t>(now_ns - last_step_ns_, 0, max_dt) : 0;
    const double dt = static_cast<double>(dt_ns) * 1e-9;
    for (int i = 0; i < 2; ++i) {
      const ServoLimits& l = cfg_.limits[i];
      const ServoCalibration& c = cfg_.calibration[i];
      double& angle = status_.angle_rad[i];
      if (enable) {
        const double goal = std::clamp(target[i], l.min_angle_rad, l.max_angle_rad);
        const double max_move = l.max_rate_rad_per_s * dt;
        angle += std::clamp(goal - angle, -max_move, max_move);
        angle = std::clamp(angle, l.min_angle_rad, l.max_angle_rad);
      }
      status_.pulse_us[i] = std::clamp(c.pulse_us(angle), c.min_pulse_us, c.max_pulse_us);
      pulse[i] = status_.pulse_us[i];
    }
    status_.enabled = enable;
    status_.t_ns = now_ns;
    ++status_.steps;
    if (enable) have_output_ = true;
    // Settled (every output at its goal, or off): nothing changes until the watchdog's deadline or a new
    // command, so the thread may sleep until then instead of ticking.
    bool settled = true;
    for (int i = 0; i < 2 && enable; ++i) {
      const ServoLimits& l = cfg_.limits[i];
      settled &= status_.angle_rad[i] == std::clamp(target[i], l.min_angle_rad, l.max_angle_rad);
    }
    idle_until_ns_ = !settled ? 0 : tripped ? kIdleForever : command_t_ns_ + cfg_.watchdog_timeout_ns + 1;
  }
  last_step_ns_ = now_ns;
  stepped_ = true;

  // The writes, outside the status lock (a sysfs write is a syscall: command() and status() do not wait).
  int err = 0;
  std::string what;
  uint64_t failed = 0;
  const auto fail = [&](hw::PwmStatus&& st) {
    err = st.error;
    what = std::move(st.what);
    ++failed;
  };
  for (int i = 0; i < 2; ++i) {
    Output& o = out_[i];
    hw::PwmOutput* pwm = outputs_[static_cast<size_t>(i)];
    if (pwm == nullptr) continue;
    if (enable) {
      const uint64_t ns = to_ns(pulse[i]);
      if (!o.pulse_known || o.pulse_ns != ns) {
        hw::PwmStatus st = pwm->set_pulse(ns);
        if (st) {
          o.pulse_known = true;
          o.pulse_ns = ns;
        } else {
          o.pulse_known = false;
          fail(std::move(st));
          continue;  // never enable on a stale pulse
        }
      }
      if (!o.enable_known || !o.enabled) {
        hw::PwmStatus st = pwm->enable(true);
        o.enable_known = static_cast<bool>(st);
        o.enabled = static_cast<bool>(st);
        if (!st) fail(std::move(st));
      }
    } else if (!o.enable_known || o.enabled) {
      hw::PwmStatus st = pwm->enable(false);
      o.enable_known = static_cast<bool>(st);
      o.enabled = false;
      if (!st) fail(std::move(st));
    }
  }
  std::lock_guard lock(mutex_);
  status_.pwm_error = err;
  if (failed != 0) {
    status_.pwm_error_what = std::move(what);
    idle_until_ns_ = 0;  // a failed write is retried at the next tick
  }
  status_.pwm_errors += failed;
}

ServoStatus ServoDriver::status() const {
  std::lock_guard lock(mutex_);
  return status_;
}

void ServoDriver::start() {
  std::lock_guard lock(thread_mutex_);
  if (thread_.joinable()) return;
  stop_ = false;
  thread_ = std::thread([this] { run(); });
  pthread_setname_np(thread_.native_handle(), "ballu-servo");
}

void ServoDriver::stop() {
  {
    std::lock_guard lock(thread_mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void ServoDriver::run() {
  using std::chrono::steady_clock;  // CLOCK_MONOTONIC on Linux; wait_until uses pthread_cond_clockwait
  const auto tick = std::chrono::nanoseconds(cfg_.tick_ns);
  auto next = steady_clock::now();
  std::unique_lock lock(thread_mutex_);
  while (!stop_) {
    lock.unlock();
    const int64_t now_c = clock_();
    step(now_c);
    int64_t idle_until;
    {
      std::lock_guard status_lock(mutex_);
      idle_until = idle_until_ns_;
    }
    lock.lock();
    next += tick;
    const auto now = steady_clock::now();
    if (next + tick < now) next = now;  // fell behind by more than a tick (a stall): no burst of steps
    if (idle_until != 0 && !kick_) {
      // Settled: sleep until the watchdog's deadline (or forever, tripped), or until a command changes
      // something (command() kicks), at least until the next tick.
      if (idle_until == kIdleForever) {
        wake_.wait(lock, [this] { return stop_ || kick_; });
      } else {
        const auto wake = std::max(next, now + std::chrono::nanoseconds(idle_until - now_c));
        wake_.wait_until(lock, wake, [this] { return stop_ || kick_; });
      }
      next = steady_clock::now();  // the tick grid resumes from the wake-up
    } else {
      wake_.wait_until(lock, next, [this] { return stop_; });
    }
    kick_ = false;
  }
}

}  // namespace ballu::drivers

// The servo core: calibration (exact inverses, a reversed servo), config checks, the range clamp and the rate
// limit, the watchdog (trip within timeout + tick, each safe state, recovery, stale and future timestamps),
// limp without a trip, PWM errors reported and retried, and the real thread on the monotonic clock against
// SysfsPwm on the fake sysfs tree (the trip measured, the safe pulse in the tree's history).
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "ballu/bus/clock.hpp"
#include "ballu/drivers/servo.hpp"
#include "ballu/hw/fake_pwm_sysfs.hpp"
#include "ballu/hw/sysfs_pwm.hpp"
#include "check.hpp"

using namespace ballu;
using namespace ballu::drivers;

namespace {

constexpr int64_t kMs = 1'000'000;

// A PwmOutput that records what it is told and fails on demand (thread-safe: the driver's thread writes).
struct FakePwm : hw::PwmOutput {
  mutable std::mutex m;
  bool opened = false;
  uint64_t period = 0, pulse = 0;
  bool enabled = false;
  unsigned pulse_writes = 0, enable_writes = 0;
  unsigned fail_pulse = 0, fail_enable = 0;
  int fail_err = EIO;
  hw::PwmStatus open(uint64_t period_ns) override {
    std::lock_guard l(m);
    opened = true;
    period = period_ns;
    pulse = 0;
    return {};
  }
  hw::PwmStatus set_pulse(uint64_t ns) override {
    std::lock_guard l(m);
    if (fail_pulse > 0) {
      --fail_pulse;
      return {fail_err, "write fake/duty_cycle"};
    }
    if (ns > period) return {EINVAL, "write fake/duty_cycle"};
    pulse = ns;
    ++pulse_writes;
    return {};
  }
  hw::PwmStatus enable(bool on) override {
    std::lock_guard l(m);
    if (fail_enable > 0) {
      --fail_enable;
      return {fail_err, "write fake/enable"};
    }
    enabled = on;
    ++enable_writes;
    return {};
  }
  std::string name() const override { return "fake"; }
  uint64_t get_pulse() const {
    std::lock_guard l(m);
    return pulse;
  }
  bool get_enabled() const {
    std::lock_guard l(m);
    return enabled;
  }
  unsigned get_pulse_writes() const {
    std::lock_guard l(m);
    return pulse_writes;
  }
  void fail_pulses(unsigned n, int err) {
    std::lock_guard l(m);
    fail_pulse = n;
    fail_err = err;
  }
};

ServoConfig config(SafeState::Kind kind = SafeState::kAngle, double safe_angle = 0.0) {
  ServoConfig c;
  // Servo 0: 0 rad -> 1500 us, 1 rad -> 2000 us. Servo 1 is mounted mirrored: its pulse decreases.
  c.calibration[0] = {0.0, 1500.0, 1.0, 2000.0, 500.0, 2500.0};
  c.calibration[1] = {0.0, 1500.0, 1.0, 1000.0, 500.0, 2500.0};
  c.limits[0] = {-1.0, 1.0, 5.0};
  c.limits[1] = {-1.0, 1.0, 5.0};
  c.safe.kind = kind;
  c.safe.angle_rad = safe_angle;
  return c;
}

struct Rig {
  int64_t t = 10'000 * kMs;
  FakePwm pwm[2];
  ServoDriver drv;
  explicit Rig(const ServoConfig& c) : drv({&pwm[0], &pwm[1]}, c, [this] { return t; }) {}
  void tick(int n = 1) {
    for (int i = 0; i < n; ++i) {
      t += drv.config().tick_ns;
      drv.step(t);
    }
  }
  void cmd(double a0, double a1, bool enable = true, uint64_t seq = 1) {
    const double a[2] = {a0, a1};
    drv.command(a, enable, t, seq);
  }
};

bool near(double a, double b, double eps = 1e-9) { return std::fabs(a - b) <= eps; }

}  // namespace

TEST(calibration_round_trip_both_servos) {
  const ServoConfig c = config();
  for (int s = 0; s < 2; ++s) {
    const ServoCalibration& cal = c.calibration[s];
    CHECK_EQ(cal.check(), std::string(""));
    double worst = 0;
    for (int k = -3000; k <= 3000; ++k) {
      const double a = k * 0.0005;  // -1.5 .. 1.5 rad
      worst = std::max(worst, std::fabs(cal.angle_rad(cal.pulse_us(a)) - a));
      const double p = 500.0 + (k + 3000) * (2000.0 / 6000.0);  // 500 .. 2500 us
      worst = std::max(worst, std::fabs(cal.pulse_us(cal.angle_rad(p)) - p) * 1e-3);
    }
    CHECK(worst < 1e-9);
  }
  // The points themselves, and direction.
  CHECK(near(c.calibration[0].pulse_us(0.5), 1750.0));
  CHECK(near(c.calibration[1].pulse_us(0.5), 1250.0));  // reversed: decreasing with the angle
  CHECK(near(c.calibration[1].pulse_us(-1.0), 2000.0));
  CHECK(near(c.calibration[1].angle_rad(1000.0), 1.0));
  CHECK(c.calibration[1].pulse_us(0.1) < c.calibration[1].pulse_us(0.0));
}

TEST(calibration_and_config_checks) {
  ServoCalibration k{0.3, 1500, 0.3, 2000};
  CHECK(k.check().find("same angle") != std::string::npos);
  k = {0.0, 1500, 1.0, 1500};
  CHECK(k.check().find("same pulse") != std::string::npos);
  k = {0.0, 1500, 1.0, 2000, 2500, 500};
  CHECK(k.check().find("reversed") != std::string::npos);
  k = {0.0, 1500, 1.0, 3000};
  CHECK(k.check().find("outside") != std::string::npos);
  k = {0.0, NAN, 1.0, 2000};
  CHECK(!k.check().empty());
  CHECK_EQ(config().check(), std::string(""));
  ServoConfig c = config();
  c.limits[1] = {1.0, -1.0, 5.0};
  CHECK(c.check().find("servo 1") != std::string::npos);
  c = config();
  c.limits[0] = {-3.0, 1.0, 5.0};  // -3 rad -> 0 us: outside [500, 2500]
  CHECK(c.check().find("outside") != std::string::npos);
  c = config();
  c.limits[0].max_rate_rad_per_s = 0;
  CHECK(!c.check().empty());
  c = config();
  c.period_us = 2000;  // shorter than max_pulse_us
  CHECK(!c.check().empty());
  c = config();
  c.watchdog_timeout_ns = c.tick_ns;
  CHECK(!c.check().empty());
  // open() refuses a bad config and touches nothing.
  Rig r(c);
  const hw::PwmStatus st = r.drv.open();
  CHECK_EQ(st.error, EINVAL);
  CHECK(st.what.find("servo config") != std::string::npos);
  CHECK(!r.pwm[0].opened);
}

TEST(open_starts_at_the_safe_state_tripped) {
  {
    Rig r(config(SafeState::kAngle, 0.4));
    CHECK(bool(r.drv.open()));
    CHECK(r.pwm[0].opened);
    CHECK_EQ(r.pwm[0].period, 20'000'000u);
    const ServoStatus s = r.drv.status();
    CHECK(s.watchdog_tripped);  // never commanded
    CHECK_EQ(s.trips, 0u);
    CHECK(s.enabled);
    CHECK_EQ(r.pwm[0].get_pulse(), 1'700'000u);  // 1500 + 0.4 * 500 us
    CHECK_EQ(r.pwm[1].get_pulse(), 1'300'000u);  // 1500 - 0.4 * 500 us
    CHECK(r.pwm[0].get_enabled() && r.pwm[1].get_enabled());
  }
  {
    Rig r(config(SafeState::kLimp));
    CHECK(bool(r.drv.open()));
    CHECK(!r.drv.status().enabled);
    CHECK(!r.pwm[0].get_enabled());
    CHECK_EQ(r.pwm[0].enable_writes, 1u);  // disabled explicitly
    CHECK_EQ(r.pwm[0].get_pulse_writes(), 0u);
  }
  {
    Rig r(config(SafeState::kHold));  // nothing to hold yet: limp
    CHECK(bool(r.drv.open()));
    CHECK(!r.drv.status().enabled);
    CHECK(!r.pwm[1].get_enabled());
  }
}

TEST(range_clamp) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  for (int i = 0; i < 10; ++i) {  // 0.3 s, fed every 30 ms
    r.cmd(5.0, -7.0, true, static_cast<uint64_t>(i + 1));
    r.tick(15);
  }
  ServoStatus s = r.drv.status();
  CHECK(!s.watchdog_tripped);
  CHECK_EQ(s.angle_rad[0], 1.0);
  CHECK_EQ(s.angle_rad[1], -1.0);
  CHECK(near(s.pulse_us[0], 2000.0));
  CHECK(near(s.pulse_us[1], 2000.0));  // reversed servo at -1 rad
  CHECK_EQ(r.pwm[0].get_pulse(), 2'000'000u);
  CHECK_EQ(r.pwm[1].get_pulse(), 2'000'000u);
}

TEST(rate_limit_one_rad_at_five_rad_per_s_takes_0_2_s) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  const int64_t t0 = r.t;
  r.cmd(1.0, 1.0);
  double prev = r.drv.status().angle_rad[0];
  int ticks = 0;
  bool ok = true;
  while (r.drv.status().angle_rad[0] < 1.0 && ticks < 1000) {
    r.tick();
    ++ticks;
    if (ticks % 20 == 0) r.cmd(1.0, 1.0, true, static_cast<uint64_t>(ticks));  // keep the watchdog fed
    const double a = r.drv.status().angle_rad[0];
    if (a - prev > 5.0 * 0.002 + 1e-12) ok = false;
    if (ticks == 50) CHECK(near(a, 0.5, 1e-9));
    prev = a;
  }
  CHECK(ok);
  CHECK(ticks >= 100 && ticks <= 101);  // 0.2 s of 2 ms ticks (rounding may need one more)
  CHECK(near(static_cast<double>(r.t - t0) * 1e-9, 0.2, 0.0021));
  const ServoStatus s = r.drv.status();
  CHECK_EQ(s.angle_rad[0], 1.0);
  CHECK(near(s.angle_rad[1], 1.0));
  CHECK_EQ(r.pwm[1].get_pulse(), 1'000'000u);
}

TEST(a_stalled_step_does_not_jump) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  r.cmd(1.0, 1.0);
  r.t += 50 * kMs;  // 25 ticks late
  r.drv.step(r.t);
  CHECK(near(r.drv.status().angle_rad[0], 5.0 * 0.002 * ServoDriver::kMaxStepTicks));
}

namespace {
// Command once at t0, keep stepping; return the time of the first step that reports the trip.
int64_t run_until_trip(Rig& r, int64_t& t0) {
  r.cmd(0.8, -0.8);
  t0 = r.t;
  for (int i = 0; i < 1000; ++i) {
    r.tick();
    if (r.drv.status().watchdog_tripped) return r.t;
  }
  return -1;
}
}  // namespace

TEST(watchdog_trips_within_timeout_plus_tick_safe_angle) {
  Rig r(config(SafeState::kAngle, 0.2));
  CHECK(bool(r.drv.open()));
  int64_t t0 = 0;
  r.tick();  // the first command's step
  const int64_t t_trip = run_until_trip(r, t0);
  CHECK(t_trip > 0);
  CHECK(t_trip - t0 > 100 * kMs);
  CHECK(t_trip - t0 <= 100 * kMs + 2 * kMs);
  ServoStatus s = r.drv.status();
  CHECK_EQ(s.trips, 1u);
  CHECK(s.enabled);
  CHECK(near(s.angle_rad[0], 0.69));  // 50 ticks up from 0.2 (0.7), then the trip step's first tick back
  r.tick(100);
  s = r.drv.status();
  CHECK(s.watchdog_tripped);
  CHECK_EQ(s.trips, 1u);  // stays tripped: counted once
  CHECK(near(s.angle_rad[0], 0.2));
  CHECK(near(s.angle_rad[1], 0.2));
  CHECK_EQ(r.pwm[0].get_pulse(), 1'600'000u);
  CHECK_EQ(r.pwm[1].get_pulse(), 1'400'000u);
}

TEST(watchdog_safe_hold) {
  Rig r(config(SafeState::kHold));
  CHECK(bool(r.drv.open()));
  int64_t t0 = 0;
  const int64_t t_trip = run_until_trip(r, t0);
  CHECK(t_trip - t0 <= 102 * kMs);
  const ServoStatus at = r.drv.status();
  CHECK(near(at.angle_rad[0], 0.5));  // 50 ticks of 0.01 rad (0.8 would take 0.16 s)
  const unsigned writes = r.pwm[0].get_pulse_writes();
  r.tick(100);
  const ServoStatus s = r.drv.status();
  CHECK(s.watchdog_tripped);
  CHECK(s.enabled);
  CHECK_EQ(s.angle_rad[0], at.angle_rad[0]);
  CHECK_EQ(r.pwm[0].get_pulse_writes(), writes);  // nothing rewritten
  CHECK(r.pwm[0].get_enabled());
  CHECK_EQ(r.pwm[0].get_pulse(), 1'750'000u);
}

TEST(watchdog_safe_limp) {
  Rig r(config(SafeState::kLimp));
  CHECK(bool(r.drv.open()));
  int64_t t0 = 0;
  const int64_t t_trip = run_until_trip(r, t0);
  CHECK(t_trip - t0 <= 102 * kMs);
  const ServoStatus s = r.drv.status();
  CHECK(!s.enabled);
  CHECK(!r.pwm[0].get_enabled());
  CHECK(!r.pwm[1].get_enabled());
  CHECK_EQ(s.trips, 1u);
}

TEST(watchdog_recovery_on_a_fresh_command) {
  Rig r(config(SafeState::kAngle, 0.0));
  CHECK(bool(r.drv.open()));
  int64_t t0 = 0;
  run_until_trip(r, t0);
  r.tick(100);
  CHECK(near(r.drv.status().angle_rad[0], 0.0));
  // A stale command (published long ago) does not clear the trip.
  r.drv.command(std::array<double, 2>{0.5, 0.5}.data(), true, r.t - 500 * kMs, 7);
  r.tick();
  CHECK(r.drv.status().watchdog_tripped);
  // A fresh one does, at the next step; the knees move from the safe angle, rate limited.
  r.cmd(0.5, 0.5, true, 8);
  r.tick();
  ServoStatus s = r.drv.status();
  CHECK(!s.watchdog_tripped);
  CHECK_EQ(s.command_seq, 8u);
  CHECK(near(s.angle_rad[0], 0.01));
  CHECK_EQ(s.trips, 1u);
  for (int i = 0; i < 10; ++i) {
    r.cmd(0.5, 0.5, true, 9 + static_cast<uint64_t>(i));
    r.tick(10);
  }
  s = r.drv.status();
  CHECK(near(s.angle_rad[0], 0.5));
  CHECK(!s.watchdog_tripped);
  // Stop again: a second trip.
  r.tick(60);
  CHECK(r.drv.status().watchdog_tripped);
  CHECK_EQ(r.drv.status().trips, 2u);
}

TEST(future_timestamp_does_not_postpone_the_trip) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  r.drv.command(std::array<double, 2>{0.1, 0.1}.data(), true, r.t + 10'000 * kMs, 1);  // a bogus time
  const int64_t t0 = r.t;
  int64_t t_trip = -1;
  for (int i = 0; i < 200 && t_trip < 0; ++i) {
    r.tick();
    if (r.drv.status().watchdog_tripped) t_trip = r.t;
  }
  CHECK(t_trip > 0);
  CHECK(t_trip - t0 <= 102 * kMs);
}

TEST(out_of_order_and_non_finite_commands) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  r.cmd(0.3, 0.3, true, 5);
  r.drv.command(std::array<double, 2>{-0.3, -0.3}.data(), true, r.t - 1 * kMs, 4);  // older: ignored
  const double bad[2] = {NAN, 0.0};
  r.drv.command(bad, true, r.t, 6);
  const double inf[2] = {0.0, INFINITY};
  r.drv.command(inf, true, r.t, 7);
  r.tick(50);
  const ServoStatus s = r.drv.status();
  CHECK_EQ(s.command_seq, 5u);
  CHECK_EQ(s.rejected, 2u);
  CHECK(near(s.angle_rad[0], 0.3));
  CHECK(std::isfinite(s.pulse_us[1]));
}

TEST(enable_false_is_limp_without_a_trip) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  r.cmd(0.4, 0.4);
  r.tick(50);
  CHECK(r.pwm[0].get_enabled());
  r.cmd(0.9, 0.9, false, 2);
  r.tick();
  ServoStatus s = r.drv.status();
  CHECK(!s.enabled);
  CHECK(!s.watchdog_tripped);
  CHECK_EQ(s.trips, 0u);
  CHECK(!r.pwm[0].get_enabled());
  CHECK(!r.pwm[1].get_enabled());
  CHECK(near(s.angle_rad[0], 0.4));  // the target is not followed while limp
  r.cmd(0.9, 0.9, true, 3);
  r.tick();
  s = r.drv.status();
  CHECK(s.enabled);
  CHECK(near(s.angle_rad[0], 0.41));  // from where it was, rate limited
  CHECK(r.pwm[0].get_enabled());
}

TEST(pwm_errors_are_reported_and_retried) {
  Rig r(config());
  CHECK(bool(r.drv.open()));
  r.cmd(0.5, 0.5);
  r.pwm[0].fail_pulses(3, EIO);
  r.tick();
  ServoStatus s = r.drv.status();
  CHECK_EQ(s.pwm_error, EIO);
  CHECK_EQ(s.pwm_error_what, std::string("write fake/duty_cycle"));
  CHECK_EQ(s.pwm_errors, 1u);
  CHECK_EQ(r.pwm[1].get_pulse(), 1'495'000u);  // the other servo is not held back
  r.tick(2);
  CHECK_EQ(r.drv.status().pwm_errors, 3u);
  r.tick();
  s = r.drv.status();
  CHECK_EQ(s.pwm_error, 0);
  CHECK_EQ(s.pwm_errors, 3u);
  CHECK_EQ(s.pwm_error_what, std::string("write fake/duty_cycle"));  // kept for the logs
  CHECK_EQ(r.pwm[0].get_pulse(), 1'520'000u);  // caught up: 4 ticks of 0.01 rad
}

TEST(thread_keeps_running_through_pwm_errors) {
  FakePwm pwm[2];
  ServoDriver drv({&pwm[0], &pwm[1]}, config());
  CHECK(bool(drv.open()));
  pwm[0].fail_pulses(1'000'000, EIO);  // "forever"
  drv.start();
  const double a[2] = {0.5, 0.5};
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(60);
  uint64_t seq = 0;
  while (std::chrono::steady_clock::now() < until) {
    drv.command(a, true, bus::monotonic_ns(), ++seq);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ServoStatus s = drv.status();
  CHECK_EQ(s.pwm_error, EIO);
  CHECK(s.pwm_errors >= 5);
  const uint64_t steps = s.steps;
  CHECK(steps >= 5);
  pwm[0].fail_pulses(0, EIO);
  const auto until2 = std::chrono::steady_clock::now() + std::chrono::milliseconds(200);
  while (std::chrono::steady_clock::now() < until2) {
    drv.command(a, true, bus::monotonic_ns(), ++seq);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  s = drv.status();
  drv.stop();
  CHECK(s.steps > steps);
  CHECK_EQ(s.pwm_error, 0);
  CHECK(!s.watchdog_tripped);
  CHECK_EQ(pwm[0].get_pulse(), 1'750'000u);
}

TEST(real_thread_trip_on_the_monotonic_clock_via_fake_sysfs) {
  hw::FakePwmOptions o;
  o.permission_delay_ns = 20 * kMs;  // the udev race, on the real clock
  hw::FakePwmSysfs fs(o);
  hw::SysfsPwm p0(fs, "/sys/class/pwm", 0, 0), p1(fs, "/sys/class/pwm", 0, 1);
  ServoConfig c = config(SafeState::kAngle, 0.0);
  c.limits[0].max_rate_rad_per_s = c.limits[1].max_rate_rad_per_s = 200.0;  // 0.4 rad per tick
  ServoDriver drv({&p0, &p1}, c);
  const hw::PwmStatus st = drv.open();
  CHECK(bool(st));
  if (!st) {
    std::fprintf(stderr, "open: %s\n", st.what.c_str());
    return;
  }
  drv.start();
  const double a[2] = {0.5, 0.5};
  const int64_t t_cmd = bus::monotonic_ns();
  drv.command(a, true, t_cmd, 1);
  // Wait for the knees to get there (a few ticks), then stop commanding.
  const int64_t give_up = t_cmd + 2'000 * kMs;
  while (bus::monotonic_ns() < give_up && (drv.status().watchdog_tripped || drv.status().pulse_us[0] < 1749.0))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  CHECK(!drv.status().watchdog_tripped);
  int64_t t_trip = -1;
  while (bus::monotonic_ns() < give_up) {
    if (drv.status().watchdog_tripped) {
      t_trip = bus::monotonic_ns();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  // And back at the safe pulse.
  while (bus::monotonic_ns() < give_up && drv.status().pulse_us[0] > 1500.0 + 1e-6)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  drv.stop();
  const ServoStatus s = drv.status();
  CHECK(t_trip > 0);
  const double latency_ms = static_cast<double>(t_trip - t_cmd) * 1e-6;
  std::printf("watchdog trip observed %.1f ms after the last command (timeout 100 ms, tick 2 ms)\n", latency_ms);
  CHECK(latency_ms >= 100.0);
  CHECK(latency_ms < 300.0);
  CHECK_EQ(s.trips, 1u);
  CHECK_EQ(s.pwm_errors, 0u);
  // The tree's record: the commanded pulse, then the safe pulse after the timeout.
  for (int ch = 0; ch < 2; ++ch) {
    const auto duty = fs.history(0, ch, hw::FakePwmEvent::kDuty);
    const uint64_t commanded = ch == 0 ? 1'750'000u : 1'250'000u;
    int64_t t_commanded = -1, t_safe = -1;
    for (const auto& e : duty) {
      if (e.value == commanded && t_commanded < 0) t_commanded = e.t_ns;
      if (e.value == 1'500'000u && t_commanded >= 0 && e.t_ns > t_commanded) t_safe = e.t_ns;
    }
    CHECK(t_commanded >= t_cmd);
    CHECK(t_safe > 0);
    if (t_safe > 0) {
      const double safe_ms = static_cast<double>(t_safe - t_cmd) * 1e-6;
      if (ch == 0) std::printf("safe pulse written %.1f ms after the last command\n", safe_ms);
      CHECK(safe_ms > 100.0);
      CHECK(safe_ms < 300.0);
    }
    const hw::FakePwmChannel state = fs.channel_state(0, ch);
    CHECK(state.enabled);
    CHECK_EQ(state.duty_ns, 1'500'000u);
    CHECK_EQ(state.period_ns, 20'000'000u);
  }
}

// The knee servos' driver core: from a commanded knee angle to a pulse width on each of the two PWM outputs,
// with the range and rate limits, and a watchdog that puts the knees in a safe state when commands stop.
//
// Hobby servos (hardware.md): a pulse every 20 ms (50 Hz), whose width (~500–2500 µs, calibrated per servo)
// sets the horn's angle. BALLU's knee is driven by the ankle servo through a tendon and a four-bar linkage
// (dissertation 2.2.5, A.1); over the knee's range the map from knee angle to pulse is taken as linear,
// fixed by two calibration points measured on the robot (a servo mounted mirrored has its pulse decreasing
// with the angle: pulse_b < pulse_a with angle_b > angle_a is fine). Linearity through the linkage is an
// approximation (unverified over the full range); two points per servo is what the calibration gives.
//
// Every tick (tick_ns, 2 ms) the driver thread calls step(now):
//   1. the target: the last command's angles clamped to [min_angle, max_angle]; or the safe state when the
//      watchdog has tripped; or limp (outputs disabled) when the command says enable = false;
//   2. each knee moves toward its target by at most max_rate * dt (dt = time since the last step, at most
//      kMaxStepTicks ticks, so that a stalled thread does not make the knees jump);
//   3. the pulse = calibration(angle), clamped to the servo's [min_pulse, max_pulse], is written when it
//      changed; enable written when it changed. A write that fails is recorded in the status (errno and
//      what) and retried on the next tick: the thread never stops because of the hardware.
//
// The watchdog: the command's time is when it was published (the bus's CLOCK_MONOTONIC ns; a time in the
// future is taken as now, so a bad timestamp cannot postpone the trip). If now − command_t > watchdog_timeout
// (or no command ever came) the watchdog is tripped: within the timeout plus one tick the outputs go to the
// safe state. It stays tripped until a fresh command (one no older than the timeout) arrives; the knees then
// move from wherever the safe state left them toward the new target, rate limited. `trips` counts the
// transitions into the tripped state (the initial "never commanded" state is not counted).
// Safe states: kHold keeps the last output (limp if nothing was ever output); kAngle goes to angle_rad
// (clamped, rate limited), outputs enabled; kLimp disables the outputs (the knee is free; BALLU's buoyancy
// keeps it upright).
// Commands with a non-finite angle are refused (counted in `rejected`) and do not feed the watchdog;
// commands older than the one held (out of order) are ignored.
//
// The clock is injectable (tests step time and call step() themselves); the thread sleeps to absolute
// deadlines on CLOCK_MONOTONIC (condition_variable::wait_until on steady_clock) and calls step(clock()).
// Settled (every knee at its target, no failed write), there is nothing to do until the watchdog's deadline
// or a command that changes the target: the thread sleeps until the earlier of the two (command() wakes it)
// instead of ticking — a controller refreshing the same target at 100 Hz costs no wake-ups. The trip then
// happens at the deadline itself (+ the wake-up latency), not at the next tick.
// Thread safety: command() and status() may be called from any thread at any time; step() is serialised.
// command() reads the clock too (to bound a future timestamp), so an injected clock must be thread-safe
// when the thread runs.
// No allocation on the tick path except the text of a PWM error when a write fails.
#pragma once

#include <array>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "ballu/hw/pwm.hpp"

namespace ballu::drivers {

struct ServoCalibration {  // linear map between knee angle and pulse width, from two calibration points
  double angle_a_rad = 0, pulse_a_us = 1000, angle_b_rad = 1, pulse_b_us = 2000;
  double min_pulse_us = 500, max_pulse_us = 2500;  // the servo's mechanical/electrical limits
  double pulse_us(double angle_rad) const;         // not clamped
  double angle_rad(double pulse_us) const;         // the exact inverse (to rounding)
  std::string check() const;                       // "" or what is wrong
};

struct ServoLimits {
  double min_angle_rad = -1, max_angle_rad = 1, max_rate_rad_per_s = 5;
};

struct SafeState {
  enum Kind { kHold, kAngle, kLimp } kind = kAngle;
  double angle_rad = 0;
};

struct ServoConfig {
  double period_us = 20000;
  ServoCalibration calibration[2];
  ServoLimits limits[2];
  SafeState safe;
  int64_t watchdog_timeout_ns = 100'000'000;
  int64_t tick_ns = 2'000'000;
  std::string check() const;  // "" or what is wrong (calibrations, limits, the range inside the pulse limits...)
};

struct ServoStatus {
  int64_t t_ns = 0;           // of the last step
  double angle_rad[2] = {0, 0};  // the output angle (after the limits)
  double pulse_us[2] = {0, 0};   // the pulse written (or being retried)
  bool enabled = false;          // the outputs are meant to be on
  bool watchdog_tripped = true;
  uint64_t trips = 0;
  uint64_t command_seq = 0;      // of the last command accepted
  int pwm_error = 0;             // errno of the last failed write of the last step; 0 when the step was clean
  std::string pwm_error_what;    // of the last failure (kept after recovery, for the logs)
  uint64_t pwm_errors = 0;       // failed writes so far
  uint64_t steps = 0;
  uint64_t rejected = 0;         // commands refused (non-finite angles)
};

class ServoDriver {
 public:
  using Clock = std::function<int64_t()>;
  static constexpr int kMaxStepTicks = 4;  // a step moves at most this many ticks' worth of rate

  ServoDriver(std::array<hw::PwmOutput*, 2> outputs, const ServoConfig& cfg, Clock clock = {});  // {}: monotonic
  ~ServoDriver();  // stop()
  ServoDriver(const ServoDriver&) = delete;
  ServoDriver& operator=(const ServoDriver&) = delete;

  // Check the config (EINVAL with the reason), open both outputs with the period, and apply the safe state.
  hw::PwmStatus open();
  // A command from the bus: target knee angles, enable (false: limp, not a trip), when it was published.
  void command(const double target_rad[2], bool enable, int64_t command_t_ns, uint64_t seq);
  void start();  // the driver's thread: step(clock()) every tick_ns
  void stop();   // joins the thread; the outputs are left as they are
  ServoStatus status() const;
  void step(int64_t now_ns);  // one tick (the thread calls it; tests call it with their own time)

  const ServoConfig& config() const noexcept { return cfg_; }

 private:
  struct Output {  // what was last written successfully to one PWM output
    bool pulse_known = false;
    uint64_t pulse_ns = 0;
    bool enable_known = false;
    bool enabled = false;
  };
  uint64_t to_ns(double pulse_us) const noexcept;
  void run();

  std::array<hw::PwmOutput*, 2> outputs_;
  ServoConfig cfg_;
  Clock clock_;

  mutable std::mutex mutex_;  // the command and the status
  bool have_command_ = false;
  double target_[2] = {0, 0};
  bool command_enable_ = false;
  int64_t command_t_ns_ = 0;
  ServoStatus status_;
  bool have_output_ = false;  // something was output (kHold has a last output to keep)

  std::mutex step_mutex_;  // one step at a time; the outputs' state
  Output out_[2];
  int64_t last_step_ns_ = 0;
  bool stepped_ = false;

  static constexpr int64_t kIdleForever = INT64_MAX;
  int64_t idle_until_ns_ = 0;  // (under mutex_) settled until then: 0 = moving, tick; kIdleForever = until a command

  std::mutex thread_mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  bool kick_ = false;  // a command changed something: step now
  std::thread thread_;
};

}  // namespace ballu::drivers

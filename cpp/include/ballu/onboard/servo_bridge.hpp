// The servo driver on the bus: a thread that waits for `knee_cmd`, turns each knee target into a servo angle
// (the tendon four-bar's map, given as a table by the node: ballu_rt.model.four_bar is its one home) and hands
// it to drivers::ServoDriver, which owns the PWM outputs, the calibration, the range and rate limits and the
// watchdog (servo.hpp). The bridge publishes what the servos are really sent on `servo_cmd`: after every
// command and at least every `publish_every_ns`, so a tripped watchdog shows on the bus within that time.
//
// The command's age is measured from the bus's publish stamp of the knee_cmd record (CLOCK_MONOTONIC in every
// process), not from its t_ns field (the controller's clock, simulated time in a simulation): a controller
// killed with -9 stops publishing, the stamp ages, the watchdog trips.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/drivers/servo.hpp"
#include "ballu/onboard/interval_stats.hpp"

namespace ballu::onboard {

struct ServoBridgeConfig {
  std::string knee_cmd_channel = "knee_cmd";
  std::string servo_cmd_channel = "servo_cmd";
  std::vector<double> knee_table_rad;   // increasing knee angles ...
  std::vector<double> servo_table_rad;  // ... and the servo angles that give them (monotone)
  int64_t publish_every_ns = 10'000'000;
  int rt_priority = 0;
};

struct ServoBridgeReport {
  bool running = false;
  std::string error;
  bool realtime = false;
  std::string realtime_note;
  uint64_t commands = 0;      // knee_cmd records taken
  uint64_t published = 0;     // servo_cmd records written
  int64_t last_command_ns = 0;
  IntervalSummary command_to_publish;  // (not intervals) distribution of knee_cmd stamp → servo_cmd written, ns
};

class ServoBridge {
 public:
  ServoBridge(drivers::ServoDriver& driver, const bus::Bus& bus, ServoBridgeConfig config);
  ~ServoBridge();
  ServoBridge(const ServoBridge&) = delete;
  ServoBridge& operator=(const ServoBridge&) = delete;

  void start();
  void stop();
  bool running() const noexcept { return running_.load(std::memory_order_acquire); }
  ServoBridgeReport report() const;
  double servo_angle(double knee_rad) const noexcept;  // the table's map (clamped to its ends)

 private:
  void loop();
  void publish();

  drivers::ServoDriver& driver_;
  ServoBridgeConfig cfg_;
  bus::LatestReader cmd_r_;
  bus::Writer servo_w_;
  struct { bus::FieldRef target, enable; } cmd_f_{};
  struct { bus::FieldRef t, pulse, seq, enabled, tripped; } servo_f_{};
  std::vector<std::byte> cmd_rec_, servo_rec_;
  std::thread thread_;
  std::atomic<bool> stop_{false}, running_{false};
  std::atomic<uint64_t> commands_{0}, published_{0};
  std::atomic<int64_t> last_command_ns_{0};
  int64_t last_publish_ns_ = 0;
  mutable std::mutex mutex_;
  std::string error_;
  bool realtime_ = false;
  std::string realtime_note_;
  std::vector<int64_t> latencies_;  // ring of command→publish latencies (guarded by mutex_)
  size_t latency_count_ = 0;
};

}  // namespace ballu::onboard

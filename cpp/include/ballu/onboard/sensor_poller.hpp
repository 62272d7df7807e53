// The sensor poller: one thread that owns the robot's I²C bus, reads every sensor at its configured rate and
// publishes timestamped samples to the bus's stream channels (imu, tof, joint_enc).
//
// Why a C++ thread started from a Python node (ballu_rt.nodes.sensor_poller) and not a C++ process: the node
// gives it, unchanged, everything a process on the bus needs — the launch file's ports and remapping, the
// heartbeat the supervisor watches, the robot file with its located errors, --set overrides, signals and the
// events channel — while the thread does the timing-critical part with the GIL released: absolute-deadline
// sleeps on CLOCK_MONOTONIC, SCHED_FIFO where permitted (rt_priority), transfers and publishing without
// touching Python. The node reads the poller's report a few times a second (health, rates, jitter) and
// publishes it.
//
// Scheduling (one bus: transfers are serial anyway): each sensor is a task with a next-due time; the thread
// sleeps until the earliest, runs it, and reschedules it. Chips with a data-ready flag (IMU, ToF) set the
// pace: the next poll is due a period after the last new sample minus a small guard, so the poller follows
// the chip's own oscillator; a poll that finds no new data (kNotReady) is retried after
// `not_ready_retry_ns`. The encoders (no data-ready flag) are read on a fixed grid, where a late poll does not
// shift the following ones. Rates: the IMU at its ODR divided by `imu_divisor`; each ToF at its timing budget;
// the four encoders together at `encoder_rate_hz`.
//
// Failure: a sensor's problems never stop the others. Its driver's health goes degraded/failed (health.hpp),
// a failed chip is re-probed by its driver (driver.hpp); joint_enc records mark a failed or invalid encoder
// `valid = false` (angle NaN); a failed IMU or ToF publishes nothing until it recovers, and the report says so.
// A bus error while publishing (the segment removed, damaged) stops the thread with the error kept for the node
// to raise.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/drivers/am4096.hpp"
#include "ballu/drivers/health.hpp"
#include "ballu/drivers/ism330dhcx.hpp"
#include "ballu/drivers/vl53l0x.hpp"
#include "ballu/hw/i2c.hpp"
#include "ballu/onboard/interval_stats.hpp"

namespace ballu::onboard {

struct PollerConfig {
  bool imu = true;
  drivers::ImuConfig imu_config{};
  unsigned imu_divisor = 1;                 // publish every Nth ODR sample period (poll at ODR / N)
  std::vector<drivers::TofConfig> tof{};    // sensor index = position (0 left, 1 right)
  bool encoders = true;
  std::array<drivers::EncoderConfig, 4> encoder_config{};  // left hip, right hip, left knee, right knee
  double encoder_rate_hz = 200.0;
  std::array<double, 4> encoder_zero_rad{};  // subtracted from each angle (calibration)
  int rt_priority = 0;                       // SCHED_FIFO priority; 0: normal scheduling
  int64_t not_ready_retry_ns = 500'000;      // re-poll a chip that had no new data after this long
  // Channels (after the launch file's remapping); empty: that sensor group is not published.
  std::string imu_channel = "imu", tof_channel = "tof", joint_enc_channel = "joint_enc";
};

struct SensorReport {
  std::string name;               // "imu", "tof_left", "tof_right", "enc_left_hip", ...
  drivers::HealthState state = drivers::HealthState::kFailed;
  uint64_t reads = 0, errors = 0, retries = 0, reinits = 0, samples = 0, not_ready = 0;
  int64_t last_good_ns = 0;
  std::string last_error;
  double rate_hz = 0;             // configured
  IntervalSummary period;         // measured between published samples
};

struct PollerReport {
  bool running = false;
  std::string error;              // why the thread stopped (empty: it did not, or was stopped)
  bool realtime = false;          // SCHED_FIFO granted
  std::string realtime_note;      // why not, when asked for
  uint64_t loops = 0;
  std::vector<SensorReport> sensors;
};

class SensorPoller {
 public:
  // `i2c` must outlive the poller. Opens the bus writers (throws bus::Error as Bus::writer does, and for a
  // channel whose fields differ from what the poller writes: record_view.hpp).
  SensorPoller(hw::I2cBus& i2c, const bus::Bus& bus, PollerConfig config);
  ~SensorPoller();
  SensorPoller(const SensorPoller&) = delete;
  SensorPoller& operator=(const SensorPoller&) = delete;

  // Initialise every driver once (a chip that fails init starts as failed and is re-probed by its driver).
  // Returns the number of sensors whose init passed.
  size_t init();
  void start();
  void stop();   // joins the thread; idempotent
  bool running() const noexcept { return running_.load(std::memory_order_acquire); }
  PollerReport report() const;

 private:
  struct Task;
  void loop();
  void run_task(Task& t, int64_t now);
  void publish_encoders(int64_t t_ns);

  hw::I2cBus& i2c_;
  PollerConfig cfg_;
  std::unique_ptr<drivers::Ism330dhcx> imu_;
  std::vector<std::unique_ptr<drivers::Vl53l0x>> tof_;
  std::array<std::unique_ptr<drivers::Am4096>, 4> enc_;
  std::optional<bus::Writer> imu_w_, tof_w_, enc_w_;
  struct ImuFields { bus::FieldRef t, accel, gyro, temp, status; } imu_f_{};
  struct TofFields { bus::FieldRef t, sensor, status, range; } tof_f_{};
  struct EncFields { bus::FieldRef t, angle, valid; } enc_f_{};
  std::vector<std::byte> imu_rec_, tof_rec_, enc_rec_;
  std::vector<Task> tasks_;
  std::vector<IntervalStats> stats_;   // per task
  std::vector<std::atomic<uint64_t>> samples_, not_ready_;
  mutable std::mutex health_mutex_;    // drivers' Health copies for report()
  std::vector<drivers::Health> health_copy_;

  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  std::atomic<uint64_t> loops_{0};
  mutable std::mutex error_mutex_;
  std::string error_;
  bool realtime_ = false;
  std::string realtime_note_;
};

}  // namespace ballu::onboard

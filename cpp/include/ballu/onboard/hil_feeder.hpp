// Hardware in the loop, the chips' side: a thread that waits for the simulator's `hil_sensors` records
// (what the robot's sensors sense, as physical quantities: ballu_rt.sim.sensors) and writes each into the
// emulated chip that senses it — specific force, angular rate and die temperature into the ISM330DHCX, each
// range and device status into its VL53L0X, each joint angle and magnet flag into its AM4096 — under the
// emulated bus's lock, between two of the poller's transactions. The chips then do what chips do: latch at
// their output rate, raise their data-ready bits, quantise to their full scale; the real drivers and poller
// read them unchanged.
//
// A chip that is not on the bus (detached to inject a fault) is skipped, not an error.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/hw/emulated_i2c.hpp"

namespace ballu::onboard {

struct HilFeederConfig {
  uint8_t imu_address = 0x6A;
  std::vector<uint8_t> tof_addresses{0x29, 0x30};
  std::array<uint8_t, 4> encoder_addresses{0x10, 0x11, 0x12, 0x13};
};

struct HilFeederReport {
  bool running = false;
  std::string error;
  uint64_t updates = 0;
  int64_t last_sim_time_ns = 0;
};

class HilFeeder {
 public:
  HilFeeder(hw::EmulatedI2c& i2c, const bus::Bus& bus, const std::string& channel, HilFeederConfig config);
  ~HilFeeder();
  HilFeeder(const HilFeeder&) = delete;
  HilFeeder& operator=(const HilFeeder&) = delete;

  void start();
  void stop();
  // One record into the chips (the thread's body; public for tests).
  void feed(const std::byte* record);
  HilFeederReport report() const;

 private:
  void loop();

  hw::EmulatedI2c& i2c_;
  HilFeederConfig cfg_;
  bus::LatestReader reader_;
  struct {
    bus::FieldRef t, force, rate, temp, range, status, angle, far, close;
  } f_{};
  std::vector<std::byte> rec_;
  std::thread thread_;
  std::atomic<bool> stop_{false}, running_{false};
  std::atomic<uint64_t> updates_{0};
  std::atomic<int64_t> last_t_{0};
  mutable std::mutex mutex_;
  std::string error_;
};

}  // namespace ballu::onboard

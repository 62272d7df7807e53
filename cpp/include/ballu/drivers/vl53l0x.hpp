// Driver of the VL53L0X time-of-flight ranger on I²C: a minimal start-up (model ID, stop variable, continuous
// back-to-back ranging), then one ready check and one result burst per sample, metres out, health by the rule
// of driver.hpp.
//
// Register facts relied on (hardware.md; Pololu vl53l0x-arduino and ST's API as remembered):
// IDENTIFICATION_MODEL_ID 0xC0 = 0xEE; 0xFF selects a register bank, 0x80 and bank-1 0x00 gate the "stop
// variable" at 0x91; SYSRANGE_START 0x00 (0x02 back-to-back); RESULT_INTERRUPT_STATUS 0x13 (& 0x07 ≠ 0: a
// result is ready); RESULT_RANGE_STATUS 0x14, device status = (0x14 & 0x78) >> 3 (11 = valid, 0..14 defined:
// a 15 is implausible); the range in mm big-endian at 0x1E–0x1F (0x14 + 10); SYSTEM_INTERRUPT_CLEAR 0x0B ← 0x01.
//
// init(now): model ID check; 0x88 = 0x00 (I²C standard mode, as Pololu); read the stop variable
// (0x80=1, 0xFF=1, 0x00=0, read 0x91, 0x00=1, 0xFF=0, 0x80=0); clear a pending interrupt; start continuous
// ranging as Pololu's startContinuous (0x80=1, 0xFF=1, 0x00=0, 0x91=stop, 0x00=1, 0xFF=0, 0x80=0,
// SYSRANGE_START = 0x02). If the ID reads wrong, 0xFF = 0x00 is written once and the ID read again: a chip
// of ours left in bank 1 by a sequence cut off half-way reads bank 1 at 0xC0. (That one write also reaches a
// foreign chip at the address.)
//
// SKIPPED from the full ST/Pololu init (VL53L0X_DataInit/StaticInit/PerformRefCalibration), because the
// emulator does not model it and it is ~150 register writes of undocumented tuning: the 2V8 I/O mode bit
// (0x89), the signal-rate limit (0x44) and the MSRC/pre-range limit checks (0x60), SPAD info from NVM and the
// reference SPAD map (0xB0–0xB5, 0x4E, 0x4F, 0xB6), the tuning table (DefaultTuningSettings), GPIO interrupt
// configuration (0x0A, 0x84), the sequence steps (0x01), the timing budget programming
// (setMeasurementTimingBudget: 0x51/0x52, 0x71/0x72 macro-period timeouts) and the VHV and phase reference
// calibrations. KNOWN GAP: on the robot the chip ranges after this minimal start (its defaults) but with
// default SPADs and uncalibrated reference, so range accuracy and the 33 ms budget are the chip defaults;
// the Pololu-style full init may be needed there. `timing_budget_us` is therefore NOT programmed: it must
// match the chip's actual budget (33 ms default) and only sets the result timeout.
//
// read(now): RESULT_INTERRUPT_STATUS; not ready → kNotReady, but no result for timeout_factor × budget is an
// error ("timeout") and the driver re-inits (model ID, start ranging again: a chip that was reset or stopped
// behind our back ranges again). Ready → one 12-byte burst 0x14–0x1F, the interrupt cleared, mm → m. A
// result that is all 0xFF (SDA stuck) or has an undefined device status is an error. range_m is NaN unless
// the device status is 11 and the range below 8190 mm (the out-of-range reading).
//
// Health: as Ism330dhcx (failed after Health::kFailAfter consecutive errors, re-probe before the next read,
// then every Health::kReprobeEvery-th read; no I/O in between). Statuses, no exceptions; no allocation in
// read().
#pragma once

#include <cstdint>
#include <string>

#include "ballu/drivers/driver.hpp"
#include "ballu/drivers/health.hpp"
#include "ballu/hw/i2c.hpp"

namespace ballu::drivers {

struct TofConfig {
  uint8_t address = 0x29;
  uint32_t timing_budget_us = 33000;  // the chip's budget (not programmed, see above): sets the timeout
  double timeout_factor = 3.0;        // no result for this × budget: a timeout
  hw::RetryPolicy retry{};
};

struct TofSample {
  int64_t t_ns = 0;
  uint8_t range_status = 0;  // device status, 11 = valid
  float range_m = 0;         // NaN when not valid (out of range, signal fail, ...)
};

class Vl53l0x {
 public:
  static constexpr uint8_t kModelIdValue = 0xEE;
  static constexpr uint8_t kValidStatus = 11;
  static constexpr uint16_t kOutOfRangeMm = 8190;
  static constexpr int kResultBurst = 12;  // 0x14 .. 0x1F

  // "" when `cfg` is usable, else what is wrong.
  static std::string check(const TofConfig& cfg);

  Vl53l0x(hw::I2cBus& bus, const TofConfig& cfg);

  bool init(int64_t now_ns);
  ReadResult read(int64_t now_ns, TofSample& out);

  const Health& health() const noexcept { return health_; }
  const TofConfig& config() const noexcept { return cfg_; }
  const std::string& config_error() const noexcept { return config_error_; }
  uint8_t stop_variable() const noexcept { return stop_variable_; }
  int64_t timeout_ns() const noexcept { return timeout_ns_; }
  hw::I2cStatus last_io_status() const noexcept { return last_io_; }

 private:
  const char* probe(unsigned& extra_attempts);  // ID, stop variable, start ranging: nullptr when it passed
  bool io(const hw::TransferResult& r, unsigned& extra_attempts) noexcept;
  bool write_seq(const uint8_t (*pairs)[2], size_t n, unsigned& extra_attempts) noexcept;
  ReadResult failed_read(int64_t now_ns);
  void fail(const char* why, unsigned extra_attempts) noexcept;

  hw::I2cBus& bus_;
  TofConfig cfg_;
  std::string config_error_;
  Health health_;
  uint8_t stop_variable_ = 0;
  int64_t timeout_ns_ = 0;
  int64_t last_result_ns_ = 0;
  Reprobe reprobe_;  // the failed-chip rule (health.hpp)
  hw::I2cStatus last_io_ = hw::I2cStatus::kOk;
};

}  // namespace ballu::drivers

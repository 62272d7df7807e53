// VL53L0X, ST's time-of-flight ranger (BALLU's ground-distance sensor, I²C 0x29), modelled at the register
// level as far as the BALLU driver and the Pololu/ST start-up sequence touch it.
//
// Datasheet / ST API facts the model relies on (hardware.md; unverified where marked):
//   * IDENTIFICATION_MODEL_ID 0xC0 = 0xEE; 0xC1 = 0xAA (model type) and 0xC2 = 0x10 (revision): unverified.
//     I2C_SLAVE_DEVICE_ADDRESS 0x8A = 0x29 at reset. Other registers reset to 0x00 in the model.
//   * The first byte written sets the register index; reads and writes always auto-increment. Multi-byte
//     registers are big-endian.
//   * Register 0xFF selects a bank: while 0xFF = 0x01, every access (0x00 included) goes to a second register
//     file, so a write to 0x00 there is not SYSRANGE_START. The "stop variable" the Pololu/ST code reads during
//     init is readable (and writable) at 0x91 only in the state 0x80 = 0x01, 0xFF = 0x01, bank register
//     0x00 = 0x00; its value is a model (0x3C by default, unverified; `set_stop_variable`).
//   * SYSRANGE_START 0x00 (bank 0): 0x01 starts a single shot (bit 0 reads 1 until the measurement has
//     completed: the real chip clears it when the measurement starts; either satisfies the Pololu poll), 0x02
//     back-to-back continuous (the next measurement starts as one completes), 0x04 timed: not modelled, run as
//     back-to-back (inter-measurement period ignored). 0x00 stops; 0x01 while continuous stops too (ST's
//     VL53L0X_StopMeasurement writes 0x01).
//   * A measurement takes the timing budget: 33 ms by default; set with the hook `set_timing_budget_us` (the
//     register sequence that really programs it, FINAL_RANGE_CONFIG_TIMEOUT_MACROP etc., is not modelled).
//     When it completes: RESULT_INTERRUPT_STATUS 0x13 low 3 bits = 0x04 (new sample ready);
//     RESULT_RANGE_STATUS 0x14 = device_status << 3 (the low 3 bits read 0: unverified); the range in mm,
//     big-endian, at 0x1E–0x1F (0x14 + 10). Other result bytes (SPAD count, signal and ambient rates) read 0.
//     The interrupt stays set until 0x01 is written to SYSTEM_INTERRUPT_CLEAR 0x0B; later results overwrite
//     the result registers meanwhile.
//   * Device status 11 = range valid; any other status (4 no target / out of range, 5 signal fail, 6 phase
//     fail, ...) reads 8190 mm (hardware.md: "~8190 mm, unverified"). Valid ranges saturate at 8190 mm.
//   * I2C_SLAVE_DEVICE_ADDRESS 0x8A: a write stores the new 7-bit address and calls `on_address_change` at the
//     end of the transaction. The emulated bus maps addresses to devices, so the owner moves the model
//     (detach + attach) itself; the callback runs under the bus lock and must not call into the bus.
//   * Not modelled: SPAD management, reference/VHV/phase calibration, the tuning table, GPIO interrupt
//     configuration, signal/sigma limit checks, crosstalk. Writes to those registers are stored and ignored.
//
// Time: from the bus clock at every START; completions are computed lazily (a jump of the clock completes
// the measurements that fit, the newest result shows). The range measured is the one set before the
// completion; `set_range(..., now_ns)` first completes what finished before `now_ns` with the previous value.
#pragma once

#include <cstdint>
#include <functional>

#include "ballu/hw/emulated_i2c.hpp"

namespace ballu::emulated {

class Vl53l0x : public hw::I2cDevice {
 public:
  static constexpr uint8_t kSysrangeStart = 0x00;
  static constexpr uint8_t kSystemInterruptClear = 0x0B;
  static constexpr uint8_t kResultInterruptStatus = 0x13;
  static constexpr uint8_t kResultRangeStatus = 0x14;
  static constexpr uint8_t kResultRangeMm = 0x1E;
  static constexpr uint8_t kSlaveDeviceAddress = 0x8A;
  static constexpr uint8_t kModelId = 0xC0;
  static constexpr uint8_t kModelIdValue = 0xEE;
  static constexpr uint8_t kBankSelect = 0xFF;
  static constexpr uint8_t kValidStatus = 11;
  static constexpr uint16_t kOutOfRangeMm = 8190;
  static constexpr uint32_t kDefaultBudgetUs = 33'000;

  Vl53l0x();

  void start(bool read, int64_t now_ns) noexcept override;
  bool write_byte(uint8_t byte) noexcept override;
  uint8_t read_byte() noexcept override;
  void stop() noexcept override;

  // Physics in: the distance to the target and the device status the chip would report (11: valid).
  void set_range(double range_m, uint8_t device_status) noexcept;
  void set_range(double range_m, uint8_t device_status, int64_t now_ns) noexcept;

  // Hooks (tests, HIL; never the driver).
  void set_timing_budget_us(uint32_t us) noexcept { budget_ns_ = static_cast<int64_t>(us) * 1000; }
  void set_stop_variable(uint8_t v) noexcept { stop_variable_ = v; }
  uint8_t stop_variable() const noexcept { return stop_variable_; }
  const uint8_t* registers() const noexcept { return main_; }   // bank 0, 256 registers
  const uint8_t* bank1() const noexcept { return bank1_; }      // the 0xFF = 0x01 bank
  uint64_t measurements() const noexcept { return measurements_; }
  bool ranging() const noexcept { return mode_ != Mode::kIdle; }
  bool continuous() const noexcept { return mode_ == Mode::kContinuous; }
  uint8_t address() const noexcept { return main_[kSlaveDeviceAddress]; }
  std::function<void(uint8_t new_address)> on_address_change;

 private:
  enum class Mode : uint8_t { kIdle, kSingle, kContinuous };
  void advance(int64_t now_ns) noexcept;
  void complete() noexcept;
  bool stop_variable_window() const noexcept;
  void write_register(uint8_t reg, uint8_t value) noexcept;
  uint8_t read_register(uint8_t reg) const noexcept;

  uint8_t main_[256] = {};
  uint8_t bank1_[256] = {};
  uint8_t bank_select_ = 0;
  uint8_t ptr_ = 0;
  bool want_ptr_ = false;
  bool address_changed_ = false;
  int64_t now_ = 0;
  Mode mode_ = Mode::kIdle;
  int64_t meas_start_ = 0;
  int64_t budget_ns_ = static_cast<int64_t>(kDefaultBudgetUs) * 1000;
  double range_m_ = 0.5;
  uint8_t device_status_ = kValidStatus;
  uint8_t stop_variable_ = 0x3C;
  uint64_t measurements_ = 0;
};

}  // namespace ballu::emulated

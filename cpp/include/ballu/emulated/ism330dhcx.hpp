// ISM330DHCX, ST's 6-axis IMU (accelerometer + gyroscope + temperature), modelled at the register level so
// that its driver cannot tell it from the chip on BALLU's pelvis (I²C 0x6A/0x6B).
//
// Datasheet facts the model relies on (hardware.md; the ISM330DHCX datasheet as remembered, "unverified"
// where marked):
//   * 128 registers. WHO_AM_I 0x0F = 0x6B. Reset values: CTRL3_C 0x12 = 0x04 (IF_INC); PIN_CTRL 0x02 = 0x3F
//     and CTRL9_XL 0x18 = 0xE0 (unverified); every other register 0x00. Writes to read-only registers
//     (WHO_AM_I, STATUS_REG, outputs, ...) are ACKed and ignored; the writable set is listed in the source
//     (unverified in detail).
//   * The first byte written in a transaction sets the register pointer; reads and further writes advance it
//     only while CTRL3_C.IF_INC (bit 2) is set, else the pointer stays on one register.
//   * CTRL3_C: BOOT 7, BDU 6, IF_INC 2, SW_RESET 0. SW_RESET = 1 restores the reset values; the bit reads 1
//     until the reset is over, then clears itself. The reset time is a model (50 µs on the bus clock by
//     default, `set_reset_duration_ns`); writes during the reset are ignored. BOOT (memory reboot) is accepted
//     and clears at once (not modelled).
//   * CTRL1_XL 0x10: ODR_XL [7:4], FS_XL [3:2] (0 = ±2 g, 1 = ±16 g, 2 = ±4 g, 3 = ±8 g; CTRL8_XL.XL_FS_MODE
//     not modelled). CTRL2_G 0x11: ODR_G [7:4], FS [3:0] (125 dps 0x2, 250 0x0, 500 0x4, 1000 0x8, 2000 0xC,
//     4000 0x1). ODR codes 1..10 = 12.5, 26, 52, 104, 208, 416, 833, 1666, 3332, 6667 Hz; 0 = power-down;
//     codes 11..15 (1.6 Hz low-power accel, reserved) are treated as power-down (not modelled).
//   * Sensitivity: accel 0.061/0.122/0.244/0.488 mg/LSB (±2/4/8/16 g), gyro 4.375/8.75/17.5/35/70/140
//     mdps/LSB (125…4000 dps), temperature LSB = (T − 25 °C)·256. Outputs are int16, rounded and saturated,
//     little-endian: OUT_TEMP 0x20–21, gyro X/Y/Z 0x22–27, accel X/Y/Z 0x28–2D.
//   * Sampling: a new sample is latched at each ODR period boundary, counted on the bus clock from the moment
//     the ODR was written (so the first sample comes one period after power-up; the real chip's turn-on time
//     and its ODR trim are not modelled). The sample takes the physical values set before the boundary.
//     Temperature is sampled with the accelerometer (with the gyroscope when the accelerometer is off); the
//     real chip's temperature ODR (52 Hz at most) is not modelled.
//   * STATUS_REG 0x1E: XLDA bit 0, GDA bit 1, TDA bit 2, set when a sample was latched since the output was
//     last read, cleared when the high byte of any register of that output is read (the model's reading of
//     the datasheet; unverified). Power-down: no samples and the DA bit is cleared.
//   * BDU (CTRL3_C bit 6): once an output's low byte has been read, that output's pair is not updated until
//     its high byte has been read, so a pair always comes from one sample; the newest sample appears then.
//
// Time: the bus gives the model its clock at every START; samples and the reset's end are computed lazily
// from it. `set_physical(..., now_ns)` first latches the boundaries before `now_ns` with the previous values,
// for a feeder that knows the time (HIL); without the time the values apply from the next latch.
//
// Axes: the chip's own (x, y, z); specific force as an accelerometer measures it (+9.80665 m/s² on z lying
// flat at rest; g = 9.80665 m/s²).
#pragma once

#include <cstdint>

#include "ballu/hw/emulated_i2c.hpp"

namespace ballu::emulated {

class Ism330dhcx : public hw::I2cDevice {
 public:
  static constexpr uint8_t kPinCtrl = 0x02;
  static constexpr uint8_t kWhoAmI = 0x0F;
  static constexpr uint8_t kWhoAmIValue = 0x6B;
  static constexpr uint8_t kCtrl1Xl = 0x10;
  static constexpr uint8_t kCtrl2G = 0x11;
  static constexpr uint8_t kCtrl3C = 0x12;
  static constexpr uint8_t kCtrl9Xl = 0x18;
  static constexpr uint8_t kStatusReg = 0x1E;
  static constexpr uint8_t kOutTempL = 0x20;
  static constexpr uint8_t kOutxLG = 0x22;
  static constexpr uint8_t kOutxLA = 0x28;
  static constexpr uint8_t kBoot = 0x80, kBdu = 0x40, kIfInc = 0x04, kSwReset = 0x01;  // CTRL3_C bits
  static constexpr uint8_t kXlda = 0x01, kGda = 0x02, kTda = 0x04;                   // STATUS_REG bits
  static constexpr double kG = 9.80665;
  static constexpr int64_t kDefaultResetNs = 50'000;

  Ism330dhcx();

  void start(bool read, int64_t now_ns) noexcept override;
  bool write_byte(uint8_t byte) noexcept override;
  uint8_t read_byte() noexcept override;
  void stop() noexcept override;

  // Physics in: specific force (m/s²), angular rate (rad/s), die temperature (°C), chip axes.
  void set_physical(const double accel_m_per_s2[3], const double gyro_rad_per_s[3], double temp_c) noexcept;
  void set_physical(const double accel_m_per_s2[3], const double gyro_rad_per_s[3], double temp_c,
                    int64_t now_ns) noexcept;

  // Test hooks (the emulator's tests, never the driver).
  const uint8_t* registers() const noexcept { return regs_; }  // the 128 registers as last updated
  double odr_hz() const noexcept;                               // accelerometer ODR (0: power-down)
  double gyro_odr_hz() const noexcept;
  unsigned resets() const noexcept { return resets_; }          // SW_RESETs done
  uint64_t samples() const noexcept { return samples_; }        // samples latched (accel or gyro)
  void set_reset_duration_ns(int64_t ns) noexcept { reset_ns_ = ns; }

  // Datasheet tables (also used by the tests to compute expected bytes independently of the registers).
  static double odr_from_code(unsigned code) noexcept;              // 0 for power-down / unmodelled
  static double accel_mg_per_lsb(unsigned fs_xl_bits) noexcept;     // FS_XL [3:2] as 0..3
  static double gyro_mdps_per_lsb(unsigned fs_g_bits) noexcept;     // CTRL2_G [3:0]

 private:
  struct Stream {                // one ODR-paced output (accelerometer or gyroscope)
    int64_t epoch_ns = 0;        // when its ODR was last written
    int64_t last_index = 0;      // the last period boundary latched (counted from epoch)
  };
  void reset_registers() noexcept;
  void advance(int64_t now_ns) noexcept;
  void latch_accel() noexcept;
  void latch_gyro() noexcept;
  void latch_temp() noexcept;
  void publish() noexcept;       // latched_ → registers, for the pairs BDU does not hold
  void write_register(uint8_t reg, uint8_t value) noexcept;
  static bool writable(uint8_t reg) noexcept;

  uint8_t regs_[128] = {};
  uint8_t latched_[14] = {};     // the newest sample, OUT_TEMP_L .. OUTZ_H_A
  bool held_[7] = {};            // BDU: pair i's low byte was read, its high byte not yet
  uint8_t ptr_ = 0;
  bool want_ptr_ = false;        // the next written byte is the register pointer
  int64_t now_ = 0;
  int64_t reset_until_ = -1;     // SW_RESET in progress until this time; -1: none
  int64_t reset_ns_ = kDefaultResetNs;
  Stream xl_, g_;
  double accel_[3] = {0, 0, 0};
  double gyro_[3] = {0, 0, 0};
  double temp_c_ = 25.0;
  unsigned resets_ = 0;
  uint64_t samples_ = 0;
};

}  // namespace ballu::emulated

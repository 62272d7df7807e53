// Driver of the ISM330DHCX IMU (accelerometer, gyroscope, temperature) on I²C: init, one data-ready check and
// one burst per sample, SI units out, health kept by the rule of driver.hpp.
//
// Datasheet facts relied on (hardware.md): WHO_AM_I 0x0F = 0x6B; CTRL3_C 0x12 BDU bit 6, IF_INC bit 2,
// SW_RESET bit 0 (self-clearing, polled); CTRL1_XL 0x10 ODR [7:4] FS [3:2] (±2 g 0, ±16 g 1, ±4 g 2, ±8 g 3);
// CTRL2_G 0x11 ODR [7:4] FS [3:0] (125 dps 0x2, 250 0x0, 500 0x4, 1000 0x8, 2000 0xC, 4000 0x1); ODR codes
// 1..10 = 12.5 … 6667 Hz; STATUS_REG 0x1E XLDA 0 GDA 1 TDA 2 (bits 7:3 read 0; unverified, used as a
// plausibility check); outputs from 0x20: temperature, gyro X/Y/Z, accel X/Y/Z, int16 little-endian, 14 bytes;
// sensitivity accel 0.061/0.122/0.244/0.488 mg/LSB, gyro 4.375 … 140 mdps/LSB, temperature LSB/256 + 25 °C.
//
// init(now): WHO_AM_I check; SW_RESET and poll its self-clear (at most 10 ms of wall time, 20 µs apart);
// CTRL3_C = BDU | IF_INC (a sample's bytes come from one sample; bursts auto-increment); CTRL1_XL and CTRL2_G
// with the ODR and FS codes, read back and compared (a write that did not stick is a failed init).
//
// read(now): STATUS_REG (one byte). No XLDA/GDA → kNotReady, unless nothing new arrived for
// kStaleAfterPeriods ODR periods (at least kStaleMinNs): then the chip has stopped sampling (it was reset or
// lost power behind our back, its CTRL registers are back to power-down), which is an error ("no new data"),
// and the driver re-inits at once. Ready → ONE 14-byte burst from 0x20, converted with the configured full
// scales; t_ns = now_ns. Implausible data is an error, not a sample: STATUS_REG with bits 7:3 set, or all 14
// bytes 0xFF (SDA stuck high; a real sample of 0xFFFF on all seven words is not credible).
//
// Health (driver.hpp): good/bad per read; after Health::kFailAfter consecutive errors the chip is failed and
// the next read re-probes it (WHO_AM_I, then init); while failed, reads do no I/O and return kError except
// every Health::kReprobeEvery-th, which re-probes. A chip with the wrong WHO_AM_I (another device at the
// address, a bus stuck at 0xFF) fails the probe and stays failed. Statuses, no exceptions; no allocation in
// read().
#pragma once

#include <cstdint>
#include <string>

#include "ballu/drivers/driver.hpp"
#include "ballu/drivers/health.hpp"
#include "ballu/hw/i2c.hpp"

namespace ballu::drivers {

struct ImuConfig {
  uint8_t address = 0x6A;          // SDO/SA0 low; 0x6B when high
  double odr_hz = 104.0;           // one of 12.5, 26, 52, 104, 208, 416, 833, 1666, 3332, 6667
  int accel_full_scale_g = 4;      // 2, 4, 8, 16
  int gyro_full_scale_dps = 250;   // 125, 250, 500, 1000, 2000, 4000
  hw::RetryPolicy retry{};
};

struct ImuSample {
  int64_t t_ns = 0;
  float accel_m_per_s2[3] = {0, 0, 0};  // specific force, chip axes
  float gyro_rad_per_s[3] = {0, 0, 0};
  float temp_c = 0;
  uint8_t status = 0;                   // STATUS_REG as read
};

class Ism330dhcx {
 public:
  static constexpr int kAccelRegsBurst = 14;
  static constexpr uint8_t kWhoAmIValue = 0x6B;
  static constexpr int kStaleAfterPeriods = 10;
  static constexpr int64_t kStaleMinNs = 50'000'000;   // 50 ms: below that, a late poller is not a dead chip
  static constexpr int64_t kResetPollNs = 10'000'000;  // SW_RESET must clear within 10 ms (wall time)

  // "" when `cfg` is usable, else what is wrong ("odr_hz 100 is not an ISM330DHCX rate (12.5, 26, ...)").
  static std::string check(const ImuConfig& cfg);

  Ism330dhcx(hw::I2cBus& bus, const ImuConfig& cfg);  // an invalid cfg: init() fails with config_error()

  bool init(int64_t now_ns);
  ReadResult read(int64_t now_ns, ImuSample& out);

  const Health& health() const noexcept { return health_; }
  double odr_hz() const noexcept { return cfg_.odr_hz; }
  int64_t stale_after_ns() const noexcept { return stale_ns_; }  // max(kStaleMinNs, kStaleAfterPeriods / ODR)
  const ImuConfig& config() const noexcept { return cfg_; }
  const std::string& config_error() const noexcept { return config_error_; }
  uint8_t ctrl1_xl() const noexcept { return ctrl1_xl_; }  // the register values init writes
  uint8_t ctrl2_g() const noexcept { return ctrl2_g_; }
  hw::I2cStatus last_io_status() const noexcept { return last_io_; }  // of the last failed transfer

 private:
  // WHO_AM_I + init sequence: nullptr when it passed, else why not (static text).
  const char* probe(unsigned& extra_attempts);
  bool io(const hw::TransferResult& r, unsigned& extra_attempts) noexcept;
  ReadResult failed_read(int64_t now_ns);
  void fail(const char* why, unsigned extra_attempts) noexcept;

  hw::I2cBus& bus_;
  ImuConfig cfg_;
  std::string config_error_;
  Health health_;
  uint8_t ctrl1_xl_ = 0, ctrl2_g_ = 0;
  double accel_scale_ = 0;  // m/s² per LSB
  double gyro_scale_ = 0;   // rad/s per LSB
  int64_t stale_ns_ = kStaleMinNs;
  int64_t last_data_ns_ = 0;
  Reprobe reprobe_;  // the failed-chip rule (health.hpp)
  hw::I2cStatus last_io_ = hw::I2cStatus::kOk;
};

}  // namespace ballu::drivers

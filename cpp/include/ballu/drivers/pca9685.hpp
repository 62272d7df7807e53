// The driver of the NXP PCA9685 16-channel PWM controller on I²C, and a PwmOutput per channel: the
// alternative to the Pi's two hardware PWM channels for BALLU's knee servos (shared/notes/hardware.md).
//
// Datasheet facts it relies on (emulated/pca9685.hpp models them; unverified ones are marked there):
//   - MODE1 0x00: RESTART bit 7, AI bit 5 (register auto-increment), SLEEP bit 4, ALLCALL bit 0; reset 0x11.
//     MODE2 0x01: OUTDRV bit 2 (totem-pole outputs, what a servo's signal input wants).
//   - PRE_SCALE 0xFE is writable only while SLEEP = 1; f = osc / (4096·(prescale + 1)), prescale 3..255
//     (≈ 24..1526 Hz at the internal 25 MHz); prescale = round(osc/(4096·f)) − 1 (121 for 50 Hz).
//   - after clearing SLEEP the oscillator needs 500 µs before RESTART is written.
//   - LEDn at 0x06 + 4n: ON_L, ON_H, OFF_L, OFF_H, little-endian 12-bit counts; bit 4 of ON_H full on, of
//     OFF_H full off (full off wins).
//
// init(f): read MODE1 (the chip answers), MODE1 = SLEEP|AI|ALLCALL, MODE2 = OUTDRV, PRE_SCALE, read
// PRE_SCALE back (the identity check: a register that takes a value only while asleep and reads it back is
// a PCA9685, or something that behaves exactly like one), MODE1 = AI|ALLCALL (wake), wait 600 µs of real
// time (≥ 500 µs), MODE1 = RESTART|AI|ALLCALL. The wait is a real sleep: a bus with a stepped clock sees
// the RESTART "early" (emulated::Pca9685::early_restarts) unless the test uses the monotonic clock.
//
// set_pulse_ns(n, p): ONE 4-byte write at 0x06 + 4n: ON = 0, OFF = round(p·4096/period) counts of the
// chip's actual period (from the prescale, e.g. 19.988 ms for "50 Hz"), so the pulse is within half a count
// (period/4096 ≈ 4.9 µs at 50 Hz) of `p`; a pulse of the whole period is full on, 0 is full off.
//
// Failures are statuses (hw::PwmStatus): the I²C status as an errno (kNack → EREMOTEIO as Linux i2c-dev on
// the Pi, kTimeout → ETIMEDOUT, kBusError → EIO, kInvalid → EINVAL) and `what` naming the chip, its address
// and the register ("pca9685@0x40: write LED3 (0x12): nack after 3 attempts"). Bad arguments are EINVAL.
// Health follows drivers/health.hpp and the failed-chip rule of drivers/driver.hpp: after any failed write
// the next call first verifies MODE1 (awake, AI) and PRE_SCALE — a chip that browned out comes back asleep
// with reset registers and would silently ignore its pulses — and re-runs init if they are wrong; after
// Health::kFailAfter failures in a row the chip is failed and re-probed (init) on the next call and then on
// every Health::kReprobeEvery-th call, the others returning EIO at once without bus traffic.
//
// The success path allocates nothing (PwmStatus's string stays empty); error paths build `what`.
// Not thread-safe: one servo thread owns the chip and its channels.
#pragma once

#include <cstdint>
#include <string>

#include "ballu/drivers/health.hpp"
#include "ballu/hw/i2c.hpp"
#include "ballu/hw/pwm.hpp"

namespace ballu::drivers {

struct Pca9685Config {
  uint8_t address = 0x40;
  double oscillator_hz = 25e6;
  hw::RetryPolicy retry{};
};

class Pca9685 {
 public:
  static constexpr int kChannels = 16;
  static constexpr uint8_t kMode1 = 0x00, kMode2 = 0x01, kLed0 = 0x06, kPreScale = 0xFE;
  static constexpr uint8_t kRestart = 0x80, kAi = 0x20, kSleep = 0x10, kAllCall = 0x01, kOutDrv = 0x04;
  static constexpr uint8_t kFullBit = 0x10;
  static constexpr int64_t kOscillatorWaitNs = 600'000;  // ≥ 500 µs

  Pca9685(hw::I2cBus& bus, const Pca9685Config& cfg);

  hw::PwmStatus init(double frequency_hz);                      // sleep, PRE_SCALE, wake, wait, RESTART, AI
  hw::PwmStatus set_pulse_ns(int channel, uint64_t pulse_ns);   // one 4-byte write at 0x06 + 4n
  hw::PwmStatus set_off(int channel);                           // full off (bit 4 of OFF_H)

  double frequency_hz() const;              // the chip's actual frequency (from the prescale); 0 before init
  double period_ns() const;                 // 1e9 / frequency_hz(); 0 before init
  uint8_t prescale() const noexcept { return prescale_; }
  bool initialized() const noexcept { return initialized_; }
  uint8_t address() const noexcept { return cfg_.address; }
  double oscillator_hz() const noexcept { return cfg_.oscillator_hz; }
  const Health& health() const noexcept { return health_; }

  // round(osc/(4096·f)) − 1, or -1 if f is outside what 3..255 can make.
  static int prescale_for(double oscillator_hz, double frequency_hz) noexcept;
  // OFF count of a pulse at the given period: round(pulse·4096/period), 4096 = full on.
  static unsigned counts_for(uint64_t pulse_ns, double period_ns) noexcept;

 private:
  hw::PwmStatus write_led(int channel, const uint8_t bytes[4], const char* op);
  hw::PwmStatus before_write();  // the failed-chip rule and the verification after a failure
  hw::PwmStatus run_init();
  hw::PwmStatus fail(const hw::TransferResult& r, const char* op, uint8_t reg, int channel = -1);
  void note_bad(const char* why, unsigned extra) noexcept;
  hw::PwmStatus error(int errnum, const std::string& what) const;

  hw::I2cBus& bus_;
  Pca9685Config cfg_;
  Health health_;
  double requested_hz_ = 0.0;   // of the last init call (re-probes use it)
  uint8_t prescale_ = 0;
  bool initialized_ = false;    // an init passed once
  bool verify_ = false;         // a write failed: verify MODE1 / PRE_SCALE before the next one
  unsigned failed_calls_ = 0;   // calls since the chip failed (re-probe cadence)
};

// One channel of a (shared) PCA9685 as a servo's PwmOutput. open(period) initialises the chip at 1e9/period
// Hz the first time any of its channels opens; another channel opening with a period that gives another
// prescale gets EINVAL (one frequency per chip). The pulse is remembered and written when enabled: a
// disabled channel is full off.
class Pca9685Channel : public hw::PwmOutput {
 public:
  Pca9685Channel(Pca9685& chip, int channel);

  hw::PwmStatus open(uint64_t period_ns) override;
  hw::PwmStatus set_pulse(uint64_t pulse_ns) override;  // 0 <= pulse_ns <= period
  hw::PwmStatus enable(bool on) override;
  std::string name() const override;  // "pca9685@0x40/ch3"

  int channel() const noexcept { return channel_; }
  uint64_t pulse_ns() const noexcept { return pulse_ns_; }
  bool enabled() const noexcept { return enabled_; }

 private:
  Pca9685& chip_;
  int channel_;
  uint64_t period_ns_ = 0;  // 0: not open
  uint64_t pulse_ns_ = 0;
  bool enabled_ = false;
};

}  // namespace ballu::drivers

// A register-level model of the NXP PCA9685 16-channel 12-bit PWM controller: the usual way to drive hobby
// servos from I²C when the Raspberry Pi's two hardware PWM channels are not enough or not free
// (shared/notes/hardware.md). Facts from the NXP datasheet as known here (those marked unverified: check):
//
//   I²C address 0x40 by default (A5..A0 pins low). A write is [register][data...]; a read is [register],
//   repeated start, data. The register pointer auto-increments after each byte only while MODE1.AI = 1.
//   With AI the pointer simply goes on to the next register (0xFF → 0x00); the datasheet's exact roll-over
//   (LED registers wrap 0x45 → 0x00?) is unverified.
//   0x00 MODE1: bit 7 RESTART, 6 EXTCLK, 5 AI, 4 SLEEP, 3..1 SUB1..3, 0 ALLCALL. Reset 0x11 (SLEEP, ALLCALL;
//        unverified but as in the datasheet's table). RESTART reads 1 when the chip was put to sleep with PWM
//        running; writing 1 to it clears it and restarts the channels; writing 0 has no effect.
//   0x01 MODE2 (reset 0x04: OUTDRV totem-pole) — stored, not interpreted.
//   0x02–0x05 SUBADR1..3, ALLCALLADR (reset 0xE2, 0xE4, 0xE8, 0xE0) — stored, sub-addressing not modelled.
//   0x06 + 4n LEDn_ON_L, ON_H, OFF_L, OFF_H (n = 0..15): 12-bit counts little-endian; bit 4 of ON_H is
//        full on, bit 4 of OFF_H full off (full off wins when both are set). Reset: full off (OFF_H = 0x10).
//   0xFA–0xFD ALL_LED_ON_L..OFF_H: a write goes to every channel's register; reads return 0 (unverified).
//   0xFE PRE_SCALE: writable only while SLEEP = 1 (writes while awake are ACKed and ignored); reset 0x1E;
//        the hardware forces a minimum of 3. Output frequency f = osc / (4096·(prescale + 1)), internal
//        oscillator 25 MHz (121 → 50.03 Hz, 0x1E → 200 Hz).
//   The oscillator needs 500 µs after SLEEP is cleared before the outputs are valid. Modelled on the bus
//   clock: a RESTART written earlier than that is counted (`early_restarts()`), and `outputs_valid(now)`
//   says whether the oscillator has settled.
//
// Output model (pulse_ns): high time per period = ((OFF − ON) mod 4096) counts of period/4096; full on =
// the whole period; 0 when asleep, full off, ON == OFF, or stopped. "Stopped": the chip was put to sleep
// with PWM running (RESTART = 1) and woken without writing RESTART = 1 yet — the channels stay off until
// then (the datasheet's restart procedure; holding them off is this model's reading of it, unverified).
// Not modelled: EXTCLK, OCH (outputs change on STOP vs ACK), INVRT/OUTNE, sub-addresses, software reset.
#pragma once

#include <array>
#include <cstdint>

#include "ballu/hw/emulated_i2c.hpp"

namespace ballu::emulated {

class Pca9685 : public hw::I2cDevice {
 public:
  static constexpr uint8_t kMode1 = 0x00, kMode2 = 0x01, kLed0 = 0x06, kAllLed = 0xFA, kPreScale = 0xFE;
  static constexpr uint8_t kRestart = 0x80, kExtClk = 0x40, kAi = 0x20, kSleep = 0x10, kAllCall = 0x01;
  static constexpr uint8_t kFullBit = 0x10;  // bit 4 of ON_H / OFF_H
  static constexpr int kChannels = 16;
  static constexpr int64_t kOscillatorSettleNs = 500'000;

  explicit Pca9685(double oscillator_hz = 25e6);

  // Observations.
  uint8_t reg(uint8_t r) const noexcept { return regs_[r]; }
  bool sleeping() const noexcept { return (regs_[kMode1] & kSleep) != 0; }
  bool stopped() const noexcept { return stopped_; }
  bool outputs_valid(int64_t now_ns) const noexcept { return !sleeping() && now_ns >= awake_at_ns_; }
  uint8_t prescale() const noexcept { return regs_[kPreScale]; }
  double frequency_hz() const noexcept;
  double period_ns() const noexcept { return 1e9 / frequency_hz(); }
  // High time of channel 0..15 per period (see the output model above); 0 for a bad channel.
  double pulse_ns(int channel) const noexcept;
  uint64_t early_restarts() const noexcept { return early_restarts_; }
  uint64_t writes() const noexcept { return writes_; }  // register bytes written

  // Power-on reset (registers to their reset values).
  void reset() noexcept;

  // I2cDevice
  void start(bool read, int64_t now_ns) noexcept override;
  bool write_byte(uint8_t byte) noexcept override;
  uint8_t read_byte() noexcept override;

 private:
  void store(uint8_t r, uint8_t v) noexcept;
  void advance() noexcept {
    if (regs_[kMode1] & kAi) ptr_ = static_cast<uint8_t>(ptr_ + 1);
  }
  bool any_running() const noexcept;

  double osc_hz_;
  std::array<uint8_t, 256> regs_{};
  bool restart_pending_ = false;  // MODE1.RESTART as read
  bool stopped_ = false;
  int64_t awake_at_ns_ = 0;
  int64_t now_ns_ = 0;
  uint8_t ptr_ = 0;
  bool have_ptr_ = false;
  uint64_t early_restarts_ = 0;
  uint64_t writes_ = 0;
};

}  // namespace ballu::emulated

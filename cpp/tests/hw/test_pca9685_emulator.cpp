// The PCA9685 model, talked to with raw register writes and reads (not through its driver); the expected
// bytes are computed here from the datasheet: 25 MHz oscillator, prescale = round(25e6/(4096·f)) − 1,
// LEDn at 0x06 + 4n little-endian 12-bit counts, bit 4 of ON_H/OFF_H full on/off, PRE_SCALE writable only
// while asleep, auto-increment only with MODE1.AI.
#include <cmath>

#include "ballu/emulated/pca9685.hpp"
#include "check.hpp"

using namespace ballu;
using ballu::hw::I2cStatus;
using ballu::hw::read_regs;
using ballu::hw::write_reg;
using ballu::hw::write_reg8;

namespace {
constexpr uint8_t kAddr = 0x40;
struct Rig {
  int64_t t = 1'000'000;
  hw::EmulatedI2c bus{[this] { return t; }};
  emulated::Pca9685& chip = bus.attach_as(kAddr, std::make_unique<emulated::Pca9685>());
  uint8_t get(uint8_t reg) {
    uint8_t v = 0;
    CHECK(read_regs(bus, kAddr, reg, {&v, 1}).status == I2cStatus::kOk);
    return v;
  }
  void set(uint8_t reg, uint8_t v) { CHECK(write_reg8(bus, kAddr, reg, v).status == I2cStatus::kOk); }
};
}  // namespace

TEST(reset_values) {
  Rig r;
  CHECK_EQ(r.get(0x00), 0x11);  // MODE1: SLEEP | ALLCALL
  CHECK_EQ(r.get(0x01), 0x04);  // MODE2: OUTDRV
  CHECK_EQ(r.get(0xFE), 0x1E);  // PRE_SCALE: 200 Hz
  CHECK_EQ(r.get(0x06 + 3), 0x10);  // LED0_OFF_H: full off
  CHECK(r.chip.sleeping());
  CHECK(std::fabs(r.chip.frequency_hz() - 25e6 / (4096.0 * 31)) < 1e-9);
  CHECK_EQ(r.chip.pulse_ns(0), 0.0);
}

TEST(prescale_121_for_50_hz_only_while_asleep) {
  Rig r;
  const int prescale = static_cast<int>(std::lround(25e6 / (4096.0 * 50))) - 1;
  CHECK_EQ(prescale, 121);
  CHECK_EQ(prescale, 0x79);
  r.set(0xFE, 0x79);  // asleep after reset: taken
  CHECK_EQ(r.get(0xFE), 0x79);
  CHECK(std::fabs(r.chip.frequency_hz() - 25e6 / (4096.0 * 122)) < 1e-9);  // 50.03 Hz
  r.set(0x00, 0x01);  // wake (SLEEP cleared)
  CHECK(!r.chip.sleeping());
  r.set(0xFE, 0x1E);  // ignored while awake
  CHECK_EQ(r.get(0xFE), 0x79);
  r.set(0x00, 0x11);  // asleep again
  r.set(0xFE, 0x01);  // below the minimum: forced to 3
  CHECK_EQ(r.get(0xFE), 0x03);
}

TEST(pulse_1500_us_at_50_hz_is_off_count_307) {
  Rig r;
  r.set(0xFE, 0x79);
  r.set(0x00, 0x21);  // wake, AI
  const long off = std::lround(1500e-6 * 50 * 4096);
  CHECK_EQ(off, 307);
  const uint8_t led[4] = {0x00, 0x00, 0x33, 0x01};  // ON = 0, OFF = 307 little-endian
  CHECK(write_reg(r.bus, kAddr, 0x06 + 4 * 3, led).status == I2cStatus::kOk);  // channel 3
  uint8_t back[4] = {};
  CHECK(read_regs(r.bus, kAddr, 0x06 + 4 * 3, back).status == I2cStatus::kOk);
  CHECK_EQ(back[2], 0x33);
  CHECK_EQ(back[3], 0x01);
  const double period = 4096.0 * 122 / 25e6 * 1e9;
  CHECK(std::fabs(r.chip.pulse_ns(3) - 307 * period / 4096) < 1e-6);
  CHECK(std::fabs(r.chip.pulse_ns(3) - 1500e3) < period / 4096);  // within one count of 1500 µs
  CHECK_EQ(r.chip.pulse_ns(2), 0.0);  // untouched channels stay full off
  // ON/OFF phase shifted: ON = 4000, OFF = 211 → (211 − 4000) mod 4096 = 307 counts
  const uint8_t wrapped[4] = {0xA0, 0x0F, 0xD3, 0x00};
  CHECK(write_reg(r.bus, kAddr, 0x06 + 4 * 5, wrapped).status == I2cStatus::kOk);
  CHECK(std::fabs(r.chip.pulse_ns(5) - 307 * period / 4096) < 1e-6);
  // full on (bit 4 of ON_H), then full off wins over full on
  const uint8_t full_on[4] = {0x00, 0x10, 0x00, 0x00};
  CHECK(write_reg(r.bus, kAddr, 0x06 + 4 * 7, full_on).status == I2cStatus::kOk);
  CHECK(std::fabs(r.chip.pulse_ns(7) - period) < 1e-6);
  r.set(0x06 + 4 * 7 + 3, 0x10);
  CHECK_EQ(r.chip.pulse_ns(7), 0.0);
  // asleep: no output
  r.set(0x00, 0x31);
  CHECK(r.chip.sleeping());
  CHECK_EQ(r.chip.pulse_ns(3), 0.0);
}

TEST(auto_increment_only_with_ai) {
  Rig r;
  r.set(0x00, 0x01);  // awake, AI off
  const uint8_t led[4] = {0x11, 0x02, 0x33, 0x04};
  CHECK(write_reg(r.bus, kAddr, 0x06, led).status == I2cStatus::kOk);
  // without AI every byte went to LED0_ON_L: the last one stays
  CHECK_EQ(r.chip.reg(0x06), 0x04);
  CHECK_EQ(r.chip.reg(0x07), 0x00);
  CHECK_EQ(r.chip.reg(0x09), 0x10);  // OFF_H untouched (full off)
  uint8_t two[2] = {};
  CHECK(read_regs(r.bus, kAddr, 0x06, two).status == I2cStatus::kOk);
  CHECK_EQ(two[0], 0x04);
  CHECK_EQ(two[1], 0x04);  // the same register twice
  r.set(0x00, 0x21);  // AI on
  CHECK(write_reg(r.bus, kAddr, 0x06, led).status == I2cStatus::kOk);
  CHECK_EQ(r.chip.reg(0x06), 0x11);
  CHECK_EQ(r.chip.reg(0x07), 0x02);
  CHECK_EQ(r.chip.reg(0x08), 0x33);
  CHECK_EQ(r.chip.reg(0x09), 0x04);
  uint8_t four[4] = {};
  CHECK(read_regs(r.bus, kAddr, 0x06, four).status == I2cStatus::kOk);
  CHECK_EQ(four[1], 0x02);
  CHECK_EQ(four[3], 0x04);
}

TEST(all_led_writes_every_channel) {
  Rig r;
  r.set(0x00, 0x21);
  const uint8_t all[4] = {0x00, 0x00, 0x33, 0x01};
  CHECK(write_reg(r.bus, kAddr, 0xFA, all).status == I2cStatus::kOk);
  for (int n = 0; n < 16; ++n) {
    CHECK_EQ(r.chip.reg(static_cast<uint8_t>(0x06 + 4 * n + 2)), 0x33);
    CHECK_EQ(r.chip.reg(static_cast<uint8_t>(0x06 + 4 * n + 3)), 0x01);
  }
  CHECK_EQ(r.get(0xFC), 0x00);  // ALL_LED reads 0
}

TEST(restart_after_sleep_and_the_500_us_oscillator) {
  Rig r;
  r.set(0xFE, 0x79);
  r.set(0x00, 0x21);  // wake
  CHECK(!r.chip.outputs_valid(r.t));
  CHECK(r.chip.outputs_valid(r.t + 500'000));
  const uint8_t led[4] = {0x00, 0x00, 0x33, 0x01};
  CHECK(write_reg(r.bus, kAddr, 0x06, led).status == I2cStatus::kOk);
  CHECK(r.chip.pulse_ns(0) > 0);
  r.set(0x00, 0x31);  // sleep with PWM running: RESTART reads 1
  CHECK_EQ(r.get(0x00), 0x80 | 0x31);
  r.t += 1'000'000;
  r.set(0x00, 0x21);  // wake: RESTART still set, channels held
  CHECK_EQ(r.get(0x00), 0x80 | 0x21);
  CHECK(r.chip.stopped());
  CHECK_EQ(r.chip.pulse_ns(0), 0.0);
  r.t += 499'999;
  r.set(0x00, 0xA1);  // RESTART too early
  CHECK_EQ(r.chip.early_restarts(), 1u);
  CHECK_EQ(r.get(0x00), 0x21);  // writing 1 cleared it
  CHECK(r.chip.pulse_ns(0) > 0);
  // the proper sequence: sleep, wake, wait 500 µs, RESTART
  r.set(0x00, 0x31);
  r.set(0x00, 0x21);
  r.t += 500'000;
  r.set(0x00, 0xA1);
  CHECK_EQ(r.chip.early_restarts(), 1u);
  CHECK(!r.chip.stopped());
  r.set(0x00, 0x21);  // writing 0 to RESTART: no effect
  CHECK_EQ(r.get(0x00), 0x21);
}

// The AM4096 model, talked to with raw transfers (not through its driver): the expected bytes are computed
// here from the datasheet facts in shared/notes/hardware.md (4096 counts = 360°, words MSB first, word 33
// absolute position [11:0] with SRCH in bit 15, word 34 magnet bits 14/13, EEPROM words 0–31 with the
// address in word 0 bits [6:0], 20 ms NACK after an EEPROM write).
#include <cmath>
#include <numbers>

#include "ballu/emulated/am4096.hpp"
#include "check.hpp"

using namespace ballu;
using ballu::hw::I2cMsg;
using ballu::hw::I2cStatus;

namespace {

constexpr uint8_t kAddr = 0x10;
constexpr double kPi = std::numbers::pi;

// Read `n` words from word address `word`: write [word], repeated start, read 2n bytes.
I2cStatus read_words(hw::EmulatedI2c& bus, uint8_t addr, uint8_t word, uint8_t* out, size_t n) {
  const I2cMsg msgs[2] = {I2cMsg::write({&word, 1}), I2cMsg::read_into({out, 2 * n})};
  return bus.transfer(addr, msgs);
}

I2cStatus write_word(hw::EmulatedI2c& bus, uint8_t addr, uint8_t word, uint16_t value) {
  const uint8_t b[3] = {word, static_cast<uint8_t>(value >> 8), static_cast<uint8_t>(value & 0xFF)};
  const I2cMsg m = I2cMsg::write(b);
  return bus.transfer(addr, {&m, 1});
}

struct Rig {
  int64_t t = 1'000'000;
  hw::EmulatedI2c bus{[this] { return t; }};
  emulated::Am4096& chip = bus.attach_as(kAddr, std::make_unique<emulated::Am4096>(kAddr));
  void angle(double a) {
    bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_angle(a); });
  }
};

}  // namespace

TEST(ninety_degrees_reads_1024_msb_first) {
  Rig r;
  r.angle(kPi / 2);
  uint8_t b[2] = {};
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  const unsigned expected = 4096 / 4;  // 90° of 360°
  CHECK_EQ(expected, 1024u);
  CHECK_EQ(b[0], 0x04);  // MSB of 0x0400
  CHECK_EQ(b[1], 0x00);
}

TEST(minus_ninety_degrees_reads_3072) {
  Rig r;
  r.angle(-kPi / 2);
  uint8_t b[2] = {};
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  const unsigned expected = 4096 - 1024;  // 270°
  CHECK_EQ(unsigned(b[0] << 8 | b[1]), expected);
  CHECK_EQ(b[0], 0x0C);
  CHECK_EQ(b[1], 0x00);
}

TEST(angles_wrap_and_floor) {
  Rig r;
  // 1.5 counts past a full turn plus 1: floor → 1 count; bytes 0x00 0x01
  r.angle(2 * kPi + 1.5 * 2 * kPi / 4096);
  uint8_t b[2] = {};
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x00);
  CHECK_EQ(b[1], 0x01);
  // 100° → floor(100/360·4096) = floor(1137.78) = 1137 = 0x0471
  r.angle(100.0 * kPi / 180.0);
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x04);
  CHECK_EQ(b[1], 0x71);
  // -3 turns - 0.5 count → 4095.5 → 4095 = 0x0FFF
  r.angle(-6 * kPi - 0.5 * 2 * kPi / 4096);
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x0F);
  CHECK_EQ(b[1], 0xFF);
}

TEST(words_32_to_35_in_one_read_auto_increment) {
  Rig r;
  r.angle(kPi);  // 2048 = 0x0800
  uint8_t b[8] = {};
  CHECK(read_words(r.bus, kAddr, 32, b, 4) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x08);  // word 32, relative = absolute in the model
  CHECK_EQ(b[1], 0x00);
  CHECK_EQ(b[2], 0x08);  // word 33
  CHECK_EQ(b[3], 0x00);
  CHECK_EQ(b[4], 0x00);  // word 34: magnet fine
  CHECK_EQ(b[5], 0x00);
  CHECK_EQ(b[6], 0x00);  // word 35: tacho not modelled
  CHECK_EQ(b[7], 0x00);
}

TEST(srch_bit_15) {
  Rig r;
  r.angle(kPi / 2);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_searching(true); });
  uint8_t b[2] = {};
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x80 | 0x04);  // bit 15 | 1024
  CHECK_EQ(b[1], 0x00);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_searching(false); });
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x04);
}

TEST(srch_for_a_while_after_power_up) {
  Rig r;
  r.bus.with_device(kAddr, [&](hw::I2cDevice& d) {
    static_cast<emulated::Am4096&>(d).power_up(r.t, 5'000'000);  // searching for 5 ms
  });
  uint8_t b[2] = {};
  r.t += 4'999'999;
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0] & 0x80, 0x80);
  r.t += 1;
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0] & 0x80, 0x00);
}

TEST(magnet_flags_word_34) {
  Rig r;
  auto magnet = [&](bool far, bool close) {
    r.bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_magnet(far, close); });
  };
  uint8_t b[2] = {};
  magnet(true, false);
  CHECK(read_words(r.bus, kAddr, 34, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x40);  // bit 14
  CHECK_EQ(b[1], 0x00);
  magnet(false, true);
  CHECK(read_words(r.bus, kAddr, 34, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x20);  // bit 13
  magnet(false, false);
  CHECK(read_words(r.bus, kAddr, 34, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x00);
}

TEST(address_from_eeprom_word_0) {
  int64_t t = 0;
  hw::EmulatedI2c bus([&] { return t; });
  auto chip = std::make_unique<emulated::Am4096>(0x23);
  CHECK_EQ(chip->address(), 0x23);
  const uint8_t at = chip->address();
  bus.attach(at, std::move(chip));
  uint8_t b[2] = {};
  CHECK(read_words(bus, 0x23, 0, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x00);
  CHECK_EQ(b[1], 0x23);  // bits [6:0] of word 0
  CHECK(read_words(bus, 0x23, 48, b, 1) == I2cStatus::kOk);  // RAM copy
  CHECK_EQ(b[1], 0x23);
  CHECK(read_words(bus, 0x10, 33, b, 1) == I2cStatus::kNack);  // nobody at the default
}

TEST(eeprom_write_nacks_for_20_ms_then_new_address_at_power_up) {
  int64_t t = 1'000'000;
  hw::EmulatedI2c bus([&] { return t; });
  auto& chip = bus.attach_as(kAddr, std::make_unique<emulated::Am4096>(kAddr));
  CHECK(write_word(bus, kAddr, 0, 0x0011) == I2cStatus::kOk);  // new address 0x11 into EEPROM word 0
  CHECK_EQ(chip.eeprom_writes(), 1u);
  uint8_t b[2] = {};
  t += 1;
  CHECK(read_words(bus, kAddr, 33, b, 1) == I2cStatus::kNack);
  t += 19'999'998;  // 20 ms after the write, less 1 ns
  CHECK(read_words(bus, kAddr, 33, b, 1) == I2cStatus::kNack);
  CHECK(write_word(bus, kAddr, 48, 0x0011) == I2cStatus::kNack);
  t += 1;  // 20 ms
  CHECK(read_words(bus, kAddr, 33, b, 1) == I2cStatus::kOk);
  CHECK_EQ(chip.eeprom_writes(), 1u);
  CHECK_EQ(chip.address(), kAddr);  // EEPROM takes effect at power-up
  chip.power_up(t);
  CHECK_EQ(chip.address(), 0x11);
  // RAM writes and data-word writes do not touch EEPROM and do not NACK
  CHECK(write_word(bus, kAddr, 49, 0x1234) == I2cStatus::kOk);
  CHECK(write_word(bus, kAddr, 33, 0x0123) == I2cStatus::kOk);
  CHECK(read_words(bus, kAddr, 49, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0x12);
  CHECK_EQ(b[1], 0x34);
  CHECK_EQ(chip.eeprom_writes(), 1u);
  // a half word (MSB only) is not a write
  const uint8_t half[2] = {5, 0xAB};
  const I2cMsg m = I2cMsg::write(half);
  CHECK(bus.transfer(kAddr, {&m, 1}) == I2cStatus::kOk);
  CHECK_EQ(chip.eeprom_writes(), 1u);
}

TEST(pi_clock_stretch_bug_corrupts_eeprom_reads_only) {
  Rig r;
  r.angle(kPi / 2);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) {
    static_cast<emulated::Am4096&>(d).set_pi_clock_stretch_bug(true);
  });
  uint8_t b[2] = {};
  CHECK(read_words(r.bus, kAddr, 0, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[0], 0xFF);
  CHECK_EQ(b[1], 0xFF);
  CHECK(read_words(r.bus, kAddr, 33, b, 1) == I2cStatus::kOk);  // data words are fine
  CHECK_EQ(b[0], 0x04);
  CHECK_EQ(b[1], 0x00);
  CHECK_EQ(r.chip.eeprom_reads(), 1u);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) {
    static_cast<emulated::Am4096&>(d).set_pi_clock_stretch_bug(false);
  });
  CHECK(read_words(r.bus, kAddr, 0, b, 1) == I2cStatus::kOk);
  CHECK_EQ(b[1], kAddr);
  CHECK_EQ(r.chip.eeprom_reads(), 2u);
}

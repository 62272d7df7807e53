// The VL53L0X model against register facts (hardware.md, Pololu/ST), over the raw bus, never its driver.
#include <cstdint>
#include <vector>

#include "ballu/emulated/vl53l0x.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "check.hpp"

using namespace ballu;
using hw::I2cStatus;

namespace {

constexpr uint8_t kAddr = 0x29;
constexpr int64_t kMs = 1'000'000;
constexpr hw::RetryPolicy kOnce{.attempts = 1};

struct Rig {
  int64_t t = 1'000'000'000;
  hw::EmulatedI2c bus{[this] { return t; }};
  emulated::Vl53l0x& tof = bus.attach_as(kAddr, std::make_unique<emulated::Vl53l0x>());

  uint8_t rd(uint8_t reg) {
    uint8_t b = 0xA5;
    CHECK(hw::read_regs(bus, kAddr, reg, {&b, 1}, kOnce).status == I2cStatus::kOk);
    return b;
  }
  std::vector<uint8_t> rd(uint8_t reg, size_t n) {
    std::vector<uint8_t> v(n, 0xA5);
    CHECK(hw::read_regs(bus, kAddr, reg, v, kOnce).status == I2cStatus::kOk);
    return v;
  }
  void wr(uint8_t reg, uint8_t value) { CHECK(hw::write_reg8(bus, kAddr, reg, value, kOnce).status == I2cStatus::kOk); }
  void range(double m, uint8_t status) {
    bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Vl53l0x&>(d).set_range(m, status); });
  }
  uint16_t range_mm() {
    const auto v = rd(0x1E, 2);
    return static_cast<uint16_t>((v[0] << 8) | v[1]);  // big-endian
  }
};

}  // namespace

TEST(identification) {
  Rig r;
  CHECK_EQ(r.rd(0xC0), 0xEE);
  const auto v = r.rd(0xC0, 3);  // auto-increment
  CHECK_EQ(v[0], 0xEE);
  CHECK_EQ(v[1], 0xAA);  // unverified
  CHECK_EQ(v[2], 0x10);  // unverified
  CHECK_EQ(r.rd(0x8A), 0x29);
  CHECK_EQ(r.rd(0x13), 0x00);
  r.wr(0xC0, 0x00);  // read-only
  CHECK_EQ(r.rd(0xC0), 0xEE);
}

TEST(bank_select_keeps_writes_to_0x00_from_starting_a_measurement) {
  Rig r;
  r.wr(0xFF, 0x01);
  r.wr(0x00, 0x01);  // bank 1: not SYSRANGE_START
  CHECK(!r.tof.ranging());
  CHECK_EQ(r.tof.bank1()[0x00], 0x01);
  CHECK_EQ(r.rd(0x00), 0x01);     // bank 1's register
  CHECK_EQ(r.rd(0xFF), 0x01);
  r.wr(0xFF, 0x00);
  CHECK_EQ(r.rd(0x00), 0x00);     // bank 0: SYSRANGE_START idle
  r.t += 100 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0);  // nothing was measured
  CHECK_EQ(r.tof.measurements(), 0u);
}

TEST(stop_variable_only_in_its_bank_state) {
  Rig r;
  r.tof.set_stop_variable(0x5A);
  CHECK_EQ(r.rd(0x91), 0x00);  // bank 0
  r.wr(0xFF, 0x01);
  CHECK_EQ(r.rd(0x91), 0x00);  // bank 1, but 0x80 not set
  r.wr(0xFF, 0x00);
  // The Pololu sequence: 0x80=1, 0xFF=1, 0x00=0, read 0x91, 0x00=1, 0xFF=0, 0x80=0
  r.wr(0x80, 0x01);
  r.wr(0xFF, 0x01);
  r.wr(0x00, 0x00);
  CHECK_EQ(r.rd(0x91), 0x5A);
  r.wr(0x91, 0x3C);  // written back in that state
  CHECK_EQ(r.tof.stop_variable(), 0x3C);
  r.wr(0x00, 0x01);
  CHECK_EQ(r.rd(0x91), 0x00);  // out of the window
  r.wr(0xFF, 0x00);
  r.wr(0x80, 0x00);
  CHECK(!r.tof.ranging());
}

TEST(single_shot_takes_the_budget_and_reports_big_endian_mm) {
  Rig r;
  r.range(0.3456, 11);
  const int64_t t0 = r.t;
  r.wr(0x00, 0x01);
  CHECK(r.tof.ranging());
  CHECK_EQ(r.rd(0x00) & 0x01, 1);  // in progress
  r.t = t0 + 32 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0);
  r.t = t0 + 33 * kMs;  // the default 33 ms budget
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  CHECK_EQ(r.rd(0x00) & 0x01, 0);
  CHECK_EQ(r.rd(0x14), 11 << 3);  // device status 11 in bits 6:3: 0x58
  const auto v = r.rd(0x1E, 2);    // 0.3456 m → 346 mm = 0x015A, big-endian
  CHECK_EQ(v[0], 0x01);
  CHECK_EQ(v[1], 0x5A);
  CHECK_EQ(r.range_mm(), 346);
  r.t += 500 * kMs;  // single shot: only one measurement
  CHECK_EQ(r.tof.measurements(), 1u);
  CHECK(!r.tof.ranging());
}

TEST(interrupt_clear) {
  Rig r;
  r.wr(0x00, 0x01);
  r.t += 40 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  r.wr(0x0B, 0x00);  // not the clear bit
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  r.wr(0x0B, 0x01);
  CHECK_EQ(r.rd(0x13) & 0x07, 0x00);
  CHECK_EQ(r.rd(0x0B), 0x00);
}

TEST(continuous_back_to_back) {
  Rig r;
  r.range(1.0, 11);
  const int64_t t0 = r.t;
  r.wr(0x00, 0x02);
  CHECK(r.tof.continuous());
  r.t = t0 + 33 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  CHECK_EQ(r.range_mm(), 1000);
  r.wr(0x0B, 0x01);
  r.range(0.25, 11);  // during the second measurement
  r.t = t0 + 50 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0);
  CHECK_EQ(r.range_mm(), 1000);
  r.t = t0 + 66 * kMs;  // the next starts at once: done at 2 × 33 ms
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  CHECK_EQ(r.range_mm(), 250);
  CHECK_EQ(r.tof.measurements(), 2u);
  r.t = t0 + 330 * kMs;  // a clock jump: the ones that fit, the newest shows
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
  CHECK_EQ(r.tof.measurements(), 10u);
  r.wr(0x00, 0x00);  // stop
  CHECK(!r.tof.ranging());
  r.wr(0x0B, 0x01);
  r.t += 500 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0);
  CHECK_EQ(r.tof.measurements(), 10u);
  r.wr(0x00, 0x02);
  r.wr(0x00, 0x01);  // ST's stop: 0x01 while continuous
  CHECK(!r.tof.ranging());
}

TEST(timing_budget_hook) {
  Rig r;
  r.tof.set_timing_budget_us(20'000);
  const int64_t t0 = r.t;
  r.wr(0x00, 0x02);
  r.t = t0 + 19 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0);
  r.t = t0 + 20 * kMs;
  CHECK_EQ(r.rd(0x13) & 0x07, 0x04);
}

TEST(invalid_statuses_and_out_of_range) {
  Rig r;
  r.wr(0x00, 0x02);
  for (const int status : {4, 5, 6}) {
    r.range(0.5, static_cast<uint8_t>(status));
    r.t += 33 * kMs;
    CHECK_EQ(r.rd(0x14), status << 3);
    CHECK_EQ(r.range_mm(), 8190);  // out of range reading: 0x1FFE
    const auto v = r.rd(0x1E, 2);
    CHECK_EQ(v[0], 0x1F);
    CHECK_EQ(v[1], 0xFE);
    r.wr(0x0B, 0x01);
  }
  r.range(12.0, 11);  // valid but beyond the scale: saturates
  r.t += 33 * kMs;
  CHECK_EQ(r.range_mm(), 8190);
  r.range(0.0304, 11);
  r.t += 33 * kMs;
  CHECK_EQ(r.range_mm(), 30);
  CHECK_EQ(r.rd(0x14), 0x58);
}

TEST(set_range_with_time_completes_earlier_measurements_first) {
  Rig r;
  r.range(1.0, 11);
  const int64_t t0 = r.t;
  r.wr(0x00, 0x02);
  r.bus.with_device(kAddr, [&](hw::I2cDevice& d) {
    static_cast<emulated::Vl53l0x&>(d).set_range(2.0, 11, t0 + 34 * kMs);
  });
  r.t = t0 + 35 * kMs;
  CHECK_EQ(r.range_mm(), 1000);  // completed at 33 ms, before the change
  r.t = t0 + 66 * kMs;
  CHECK_EQ(r.range_mm(), 2000);
}

TEST(new_address_is_reported_to_the_owner) {
  Rig r;
  int seen = -1;
  r.tof.on_address_change = [&](uint8_t a) { seen = a; };
  r.wr(0x8A, 0x30);
  CHECK_EQ(seen, 0x30);
  CHECK_EQ(r.tof.address(), 0x30);
  // The owner moves the model (outside the bus lock): the chip answers at its new address.
  auto moved = std::make_unique<emulated::Vl53l0x>();
  r.bus.detach(kAddr);
  r.bus.attach(0x30, std::move(moved));
  uint8_t id = 0;
  CHECK(hw::read_regs(r.bus, 0x30, 0xC0, {&id, 1}, kOnce).status == I2cStatus::kOk);
  CHECK_EQ(id, 0xEE);
}

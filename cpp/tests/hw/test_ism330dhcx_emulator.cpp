// The ISM330DHCX model against datasheet facts, over the raw bus (never through its driver): expected bytes
// are computed here from the sensitivities and register layout (hardware.md), not taken from the model.
#include <cmath>
#include <cstdint>
#include <numbers>
#include <vector>

#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "check.hpp"

using namespace ballu;
using hw::EmulatedI2c;
using hw::I2cStatus;

namespace {

constexpr uint8_t kAddr = 0x6A;
constexpr double kG = 9.80665;
constexpr hw::RetryPolicy kOnce{.attempts = 1};

struct Rig {
  int64_t t = 1'000'000'000;  // 1 s
  EmulatedI2c bus{[this] { return t; }};
  emulated::Ism330dhcx& imu = bus.attach_as(kAddr, std::make_unique<emulated::Ism330dhcx>());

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
  void wr(uint8_t reg, uint8_t value) {
    CHECK(hw::write_reg8(bus, kAddr, reg, value, kOnce).status == I2cStatus::kOk);
  }
  void physics(double ax, double ay, double az, double gx = 0, double gy = 0, double gz = 0, double temp = 25) {
    const double a[3] = {ax, ay, az};
    const double g[3] = {gx, gy, gz};
    bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Ism330dhcx&>(d).set_physical(a, g, temp); });
  }
};

int16_t le16(const std::vector<uint8_t>& v, size_t i) {
  return static_cast<int16_t>(static_cast<uint16_t>(v[i] | (v[i + 1] << 8)));
}

// Datasheet: LSB of a reading, rounded and saturated to int16.
int16_t expect_lsb(double value_per_lsb_units) {
  const double r = std::round(value_per_lsb_units);
  return static_cast<int16_t>(std::fmax(-32768.0, std::fmin(32767.0, r)));
}

constexpr int64_t kPeriod104 = 9'615'385;  // 1 / 104 Hz in ns (rounded up)

}  // namespace

TEST(who_am_i_and_reset_values) {
  Rig r;
  CHECK_EQ(r.rd(0x0F), 0x6B);
  CHECK_EQ(r.rd(0x12), 0x04);  // CTRL3_C: IF_INC
  CHECK_EQ(r.rd(0x10), 0x00);  // CTRL1_XL: power-down
  CHECK_EQ(r.rd(0x11), 0x00);  // CTRL2_G: power-down
  CHECK_EQ(r.rd(0x1E), 0x00);  // STATUS_REG: no data
  CHECK_EQ(r.rd(0x02), 0x3F);  // PIN_CTRL (unverified reset value)
  CHECK_EQ(r.rd(0x18), 0xE0);  // CTRL9_XL (unverified reset value)
  CHECK_EQ(r.imu.registers()[0x0F], 0x6B);
  CHECK_EQ(r.imu.odr_hz(), 0.0);
  r.wr(0x0F, 0x00);  // read-only: ACKed, ignored
  CHECK_EQ(r.rd(0x0F), 0x6B);
}

TEST(sw_reset_restores_and_clears_itself_on_the_bus_clock) {
  Rig r;
  r.wr(0x10, 0x48);  // 104 Hz, ±4 g
  r.wr(0x11, 0x4C);  // 104 Hz, 2000 dps
  CHECK_EQ(r.imu.odr_hz(), 104.0);
  r.wr(0x12, 0x01);  // SW_RESET
  CHECK_EQ(r.imu.resets(), 1u);
  r.t += 10'000;  // 10 µs later: still resetting
  CHECK_EQ(r.rd(0x12), 0x05);
  CHECK_EQ(r.rd(0x10), 0x00);
  CHECK_EQ(r.rd(0x11), 0x00);
  r.wr(0x10, 0x48);  // ignored during the reset
  r.t += 40'000;  // 50 µs after the reset: done
  CHECK_EQ(r.rd(0x12), 0x04);
  CHECK_EQ(r.rd(0x10), 0x00);
  CHECK_EQ(r.imu.odr_hz(), 0.0);
  r.wr(0x10, 0x48);
  CHECK_EQ(r.rd(0x10), 0x48);
}

TEST(auto_increment_follows_if_inc) {
  Rig r;
  r.wr(0x10, 0x11);
  r.wr(0x11, 0x22);
  auto v = r.rd(0x0F, 3);  // IF_INC (reset value): WHO_AM_I, CTRL1_XL, CTRL2_G
  CHECK_EQ(v[0], 0x6B);
  CHECK_EQ(v[1], 0x11);
  CHECK_EQ(v[2], 0x22);
  const uint8_t two[] = {0x33, 0x44};
  CHECK(hw::write_reg(r.bus, kAddr, 0x10, two, kOnce).status == I2cStatus::kOk);
  CHECK_EQ(r.rd(0x10), 0x33);
  CHECK_EQ(r.rd(0x11), 0x44);
  r.wr(0x12, 0x00);  // IF_INC off: the pointer stays
  v = r.rd(0x0F, 3);
  CHECK_EQ(v[0], 0x6B);
  CHECK_EQ(v[1], 0x6B);
  CHECK_EQ(v[2], 0x6B);
  CHECK(hw::write_reg(r.bus, kAddr, 0x10, two, kOnce).status == I2cStatus::kOk);
  CHECK_EQ(r.rd(0x10), 0x44);  // both bytes went to CTRL1_XL, the last one stays
  CHECK_EQ(r.rd(0x11), 0x44);  // unchanged from before
}

TEST(accelerometer_full_scales) {
  // FS_XL code → (range, mg/LSB) from the datasheet.
  struct Fs { uint8_t code; double mg_per_lsb; };
  const Fs scales[] = {{0, 0.061}, {2, 0.122}, {3, 0.244}, {1, 0.488}};  // ±2, ±4, ±8, ±16 g
  for (const Fs& fs : scales) {
    Rig r;
    r.physics(-0.5 * kG, 0.25 * kG, kG);
    r.wr(0x10, static_cast<uint8_t>(0x40 | (fs.code << 2)));  // 104 Hz
    r.t += kPeriod104;
    const auto v = r.rd(0x28, 6);
    CHECK_EQ(le16(v, 0), expect_lsb(-0.5 / (fs.mg_per_lsb * 1e-3)));
    CHECK_EQ(le16(v, 2), expect_lsb(0.25 / (fs.mg_per_lsb * 1e-3)));
    CHECK_EQ(le16(v, 4), expect_lsb(1.0 / (fs.mg_per_lsb * 1e-3)));
    if (fs.code == 2) {  // ±4 g: 1 g = round(1 / 0.000122) = 8197 = 0x2005
      CHECK_EQ(v[4], 0x05);
      CHECK_EQ(v[5], 0x20);
    }
  }
}

TEST(gyroscope_full_scales) {
  struct Fs { uint8_t code; double mdps_per_lsb; };
  const Fs scales[] = {{0x2, 4.375}, {0x0, 8.75}, {0x4, 17.5}, {0x8, 35.0}, {0xC, 70.0}, {0x1, 140.0}};
  const double w[3] = {1.0, -0.5, 0.1};  // rad/s
  for (const Fs& fs : scales) {
    Rig r;
    r.physics(0, 0, kG, w[0], w[1], w[2]);
    r.wr(0x11, static_cast<uint8_t>(0x40 | fs.code));
    r.t += kPeriod104;
    const auto v = r.rd(0x22, 6);
    for (int i = 0; i < 3; ++i) {
      const double dps = w[i] * 180.0 / std::numbers::pi;
      CHECK_EQ(le16(v, 2 * static_cast<size_t>(i)), expect_lsb(dps / (fs.mdps_per_lsb * 1e-3)));
    }
  }
  // 250 dps: 1 rad/s = 57.29578 dps / 0.00875 = 6548.09 → 6548 = 0x1994
  Rig r;
  r.physics(0, 0, 0, 1.0, 0, 0);
  r.wr(0x11, 0x40);
  r.t += kPeriod104;
  const auto v = r.rd(0x22, 2);
  CHECK_EQ(v[0], 0x94);
  CHECK_EQ(v[1], 0x19);
}

TEST(outputs_saturate_at_int16) {
  Rig r;
  r.physics(3 * kG, -3 * kG, 0, 100.0, -100.0, 0);  // beyond ±2 g and ±250 dps
  r.wr(0x10, 0x40);  // 104 Hz, ±2 g
  r.wr(0x11, 0x40);  // 104 Hz, 250 dps
  r.t += kPeriod104;
  const auto a = r.rd(0x28, 4);
  CHECK_EQ(a[0], 0xFF);  // 32767 = 0x7FFF
  CHECK_EQ(a[1], 0x7F);
  CHECK_EQ(a[2], 0x00);  // -32768 = 0x8000
  CHECK_EQ(a[3], 0x80);
  const auto g = r.rd(0x22, 4);
  CHECK_EQ(le16(g, 0), 32767);
  CHECK_EQ(le16(g, 2), -32768);
}

TEST(temperature) {
  Rig r;
  r.physics(0, 0, kG, 0, 0, 0, 30.5);
  r.wr(0x10, 0x40);
  r.t += kPeriod104;
  auto v = r.rd(0x20, 2);  // (30.5 − 25)·256 = 1408 = 0x0580
  CHECK_EQ(v[0], 0x80);
  CHECK_EQ(v[1], 0x05);
  r.physics(0, 0, kG, 0, 0, 0, -10.0);
  r.t += kPeriod104;
  v = r.rd(0x20, 2);  // −35·256 = −8960 = 0xDD00
  CHECK_EQ(v[0], 0x00);
  CHECK_EQ(v[1], 0xDD);
}

TEST(data_ready_bits_follow_the_odr) {
  Rig r;
  r.physics(0, 0, kG);
  const int64_t t0 = r.t;
  r.wr(0x10, 0x48);  // 104 Hz, ±4 g
  r.wr(0x11, 0x40);  // 104 Hz, 250 dps
  r.t = t0 + 5'000'000;
  CHECK_EQ(r.rd(0x1E), 0x00);  // before the first boundary (9.615 ms)
  r.t = t0 + 9'700'000;
  CHECK_EQ(r.rd(0x1E), 0x07);  // XLDA | GDA | TDA
  auto v = r.rd(0x20, 14);
  CHECK_EQ(le16(v, 12), 8197);
  CHECK_EQ(r.rd(0x1E), 0x00);  // the high bytes were read: cleared
  r.physics(0, 0, 2 * kG);     // between boundaries: appears at the next one
  r.t = t0 + 15'000'000;
  CHECK_EQ(r.rd(0x1E), 0x00);
  CHECK_EQ(le16(r.rd(0x28, 6), 4), 8197);
  r.t = t0 + 19'300'000;        // second boundary at 19.23 ms
  CHECK_EQ(r.rd(0x1E), 0x07);
  CHECK_EQ(le16(r.rd(0x28, 6), 4), expect_lsb(2.0 / 0.000122));
  CHECK_EQ(r.rd(0x1E), 0x06);   // accel read: XLDA cleared, gyro and temperature not yet
  (void)r.rd(0x22, 2);
  CHECK_EQ(r.rd(0x1E), 0x04);
  (void)r.rd(0x20, 2);
  CHECK_EQ(r.rd(0x1E), 0x00);
  const uint64_t before = r.imu.samples();
  r.t = t0 + 1'000'000'000;  // many periods later: one fresh sample, not a backlog
  CHECK_EQ(r.rd(0x1E), 0x07);
  CHECK_EQ(r.imu.samples(), before + 1);
  // Power-down: no data, no DA bits.
  r.wr(0x10, 0x08);
  r.wr(0x11, 0x00);
  CHECK_EQ(r.rd(0x1E), 0x00);
  r.t += 1'000'000'000;
  CHECK_EQ(r.rd(0x1E), 0x00);
}

TEST(data_ready_at_12_5_hz_and_6667_hz) {
  Rig r;
  const int64_t t0 = r.t;
  r.wr(0x10, 0x18);  // 12.5 Hz: 80 ms
  r.t = t0 + 79'000'000;
  CHECK_EQ(r.rd(0x1E) & 1, 0);
  r.t = t0 + 80'000'001;
  CHECK_EQ(r.rd(0x1E) & 1, 1);
  r.wr(0x10, 0xA8);  // 6667 Hz: 150 µs
  const int64_t t1 = r.t;
  (void)r.rd(0x28, 6);
  r.t = t1 + 140'000;
  CHECK_EQ(r.rd(0x1E) & 1, 0);
  r.t = t1 + 151'000;
  CHECK_EQ(r.rd(0x1E) & 1, 1);
}

TEST(bdu_keeps_a_pair_from_one_sample) {
  for (const bool bdu : {false, true}) {
    Rig r;
    r.wr(0x12, bdu ? 0x44 : 0x04);
    r.physics(0, 0, kG);               // 8197 = 0x2005 at ±4 g
    const int64_t t0 = r.t;
    r.wr(0x10, 0x48);
    r.t = t0 + kPeriod104;
    CHECK_EQ(r.rd(0x2C), 0x05);        // OUTZ_L_A of sample 1
    r.physics(0, 0, 2 * kG);           // 16393 = 0x4009
    r.t = t0 + 2 * kPeriod104;         // sample 2 latched between the two bytes
    const uint8_t high = r.rd(0x2D);
    if (bdu) {
      CHECK_EQ(high, 0x20);            // same sample as the low byte
      CHECK_EQ(r.rd(0x2C), 0x09);      // then the newest sample shows
      CHECK_EQ(r.rd(0x2D), 0x40);
    } else {
      CHECK_EQ(high, 0x40);            // torn: 0x4005 is neither sample
    }
  }
}

TEST(set_physical_with_time_latches_earlier_boundaries_with_earlier_values) {
  Rig r;
  r.physics(0, 0, kG);
  const int64_t t0 = r.t;
  r.wr(0x10, 0x48);
  const double a[3] = {0, 0, 2 * kG};
  const double g[3] = {0, 0, 0};
  // The feeder knows it is past the first boundary: that sample must still be 1 g.
  r.bus.with_device(kAddr, [&](hw::I2cDevice& d) {
    static_cast<emulated::Ism330dhcx&>(d).set_physical(a, g, 25.0, t0 + kPeriod104 + 1000);
  });
  r.t = t0 + kPeriod104 + 2000;
  CHECK_EQ(le16(r.rd(0x28, 6), 4), 8197);
  r.t = t0 + 2 * kPeriod104;
  CHECK_EQ(le16(r.rd(0x28, 6), 4), expect_lsb(2.0 / 0.000122));
}

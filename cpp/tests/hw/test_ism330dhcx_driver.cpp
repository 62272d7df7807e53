// The ISM330DHCX driver against the emulated chip: config validation, the init sequence, reads in SI units at
// the ODR, every injected bus fault (retry, degraded, failed, re-probe, recovery), a chip reset behind the
// driver's back, a wrong chip at the address, and the wire time of a sample at 100/400 kHz.
#include <cstdio>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <string>
#include <thread>

#include "ballu/bus/clock.hpp"

#include "ballu/drivers/ism330dhcx.hpp"
#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/emulated/vl53l0x.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "check.hpp"

using namespace ballu;
using drivers::HealthState;
using drivers::ImuConfig;
using drivers::ImuSample;
using drivers::ReadResult;

namespace {

constexpr double kG = 9.80665;
constexpr int64_t kMs = 1'000'000;
constexpr hw::RetryPolicy kFast{.attempts = 3, .backoff = std::chrono::microseconds(1)};

ImuConfig fast_config() {
  ImuConfig c;
  c.retry = kFast;
  return c;
}

struct Rig {
  int64_t t = 1'000'000'000;
  int64_t tick = 0;  // added to the clock at every transaction (a chip reset needs time to pass)
  hw::EmulatedI2c bus{[this] { return t += tick; }};
  emulated::Ism330dhcx* chip = nullptr;

  explicit Rig(int64_t reset_ns = 0) { fresh_chip(reset_ns); }
  emulated::Ism330dhcx& fresh_chip(int64_t reset_ns = 0) {
    chip = &bus.attach_as(0x6A, std::make_unique<emulated::Ism330dhcx>());
    chip->set_reset_duration_ns(reset_ns);
    return *chip;
  }
  void physics(double az, double gx = 0, double temp = 25.0) {
    const double a[3] = {0, 0, az};
    const double g[3] = {gx, 0, 0};
    bus.with_device(0x6A, [&](hw::I2cDevice& d) { static_cast<emulated::Ism330dhcx&>(d).set_physical(a, g, temp); });
  }
};

// Forwards to a bus, but a burst of 14 bytes reads all 0xFF (SDA stuck high after the status read).
struct StuckBurst : hw::I2cBus {
  hw::I2cBus& inner;
  bool on = true;
  explicit StuckBurst(hw::I2cBus& b) : inner(b) {}
  hw::I2cStatus transfer(uint8_t addr, std::span<const hw::I2cMsg> msgs) noexcept override {
    const hw::I2cStatus s = inner.transfer(addr, msgs);
    for (const auto& m : msgs) {
      if (on && m.read && m.len == 14) std::memset(m.data, 0xFF, m.len);
    }
    return s;
  }
  const char* name() const noexcept override { return "stuck-burst"; }
};

}  // namespace

TEST(config_is_checked) {
  CHECK(drivers::Ism330dhcx::check(ImuConfig{}).empty());
  ImuConfig c;
  c.odr_hz = 100;
  CHECK(drivers::Ism330dhcx::check(c).find("odr_hz 100") != std::string::npos);
  c = {};
  c.odr_hz = 12.5;
  CHECK(drivers::Ism330dhcx::check(c).empty());
  c.accel_full_scale_g = 3;
  CHECK(drivers::Ism330dhcx::check(c).find("accel_full_scale_g 3") != std::string::npos);
  c = {};
  c.gyro_full_scale_dps = 300;
  CHECK(drivers::Ism330dhcx::check(c).find("gyro_full_scale_dps 300") != std::string::npos);
  c = {};
  c.address = 0x29;
  CHECK(drivers::Ism330dhcx::check(c).find("0x29") != std::string::npos);
  Rig r;
  c = fast_config();
  c.odr_hz = 1000;
  drivers::Ism330dhcx imu(r.bus, c);
  CHECK(!imu.config_error().empty());
  CHECK(!imu.init(r.t));
  CHECK(imu.health().state == HealthState::kFailed);
  CHECK_EQ(r.bus.transactions(), 0u);  // nothing was sent
  ImuSample s;
  CHECK(imu.read(r.t, s) == ReadResult::kError);
}

TEST(init_resets_and_configures_the_chip) {
  Rig r;
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  CHECK(imu.health().state == HealthState::kOk);
  CHECK_EQ(r.chip->resets(), 1u);
  CHECK_EQ(r.chip->registers()[0x12], 0x44);  // BDU | IF_INC
  CHECK_EQ(r.chip->registers()[0x10], 0x48);  // 104 Hz (4) | ±4 g (2 << 2)
  CHECK_EQ(r.chip->registers()[0x11], 0x40);  // 104 Hz | 250 dps (0)
  CHECK_EQ(imu.odr_hz(), 104.0);
  ImuConfig c = fast_config();
  c.odr_hz = 833;
  c.accel_full_scale_g = 16;
  c.gyro_full_scale_dps = 2000;
  drivers::Ism330dhcx imu2(r.bus, c);
  CHECK(imu2.init(r.t));
  CHECK_EQ(r.chip->registers()[0x10], 0x74);  // 833 Hz (7) | ±16 g (1 << 2)
  CHECK_EQ(r.chip->registers()[0x11], 0x7C);  // 833 Hz | 2000 dps (0xC)
  c.gyro_full_scale_dps = 4000;
  c.accel_full_scale_g = 2;
  c.odr_hz = 6667;
  drivers::Ism330dhcx imu3(r.bus, c);
  CHECK(imu3.init(r.t));
  CHECK_EQ(r.chip->registers()[0x10], 0xA0);
  CHECK_EQ(r.chip->registers()[0x11], 0xA1);
}

TEST(init_polls_the_reset_on_the_bus_clock) {
  Rig r(50'000);
  r.tick = 5'000;  // 5 µs per transaction: the reset is over after ~10 polls
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  Rig frozen(50'000);  // time never passes: the reset never ends, init gives up (10 ms wall time)
  drivers::Ism330dhcx imu2(frozen.bus, fast_config());
  CHECK(!imu2.init(frozen.t));
  CHECK(std::string(imu2.health().last_error) == "SW_RESET did not clear within 10 ms");
  CHECK(imu2.health().state == HealthState::kFailed);
}

TEST(reads_at_the_odr_in_si_units) {
  Rig r;
  r.physics(kG, 1.0, 30.5);
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  ImuSample s;
  CHECK(imu.read(r.t, s) == ReadResult::kNotReady);
  r.t += 9'700'000;  // one 104 Hz period (9.615 ms)
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK_EQ(s.t_ns, r.t);
  CHECK(std::fabs(s.accel_m_per_s2[2] - kG) < 0.122e-3 * kG);      // within one LSB at ±4 g
  CHECK(std::fabs(s.accel_m_per_s2[0]) < 1e-6);
  CHECK(std::fabs(s.gyro_rad_per_s[0] - 1.0) < 8.75e-3 * M_PI / 180);  // one LSB at 250 dps
  CHECK(std::fabs(s.temp_c - 30.5f) < 1e-4);
  CHECK_EQ(s.status, 0x07);
  CHECK(imu.read(r.t + kMs, s) == ReadResult::kNotReady);  // the same sample is not read twice
  r.physics(-kG);
  r.t += 9'700'000;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK(std::fabs(s.accel_m_per_s2[2] + kG) < 0.122e-3 * kG);
  CHECK(imu.health().state == HealthState::kOk);
  CHECK_EQ(imu.health().errors, 0u);
}

TEST(short_fault_bursts_are_retried_and_degrade) {
  Rig r;
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  ImuSample s;
  r.t += 10 * kMs;
  r.bus.set_faults(0x6A, {.nack_next = 2});  // the status read needs all 3 attempts
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK(imu.health().state == HealthState::kDegraded);
  CHECK_EQ(imu.health().retries, 2u);
  r.t += 10 * kMs;
  r.bus.set_faults(0x6A, {.timeout_next = 1});
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK(imu.health().state == HealthState::kDegraded);
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);  // clean: ok again
  CHECK(imu.health().state == HealthState::kOk);
  r.bus.set_faults(0x6A, {.nack_next = 3});  // longer than the retries: one error
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kError);
  CHECK(imu.health().state == HealthState::kDegraded);
  CHECK(std::string(imu.health().last_error) == "STATUS_REG read failed (i2c)");
  CHECK(imu.last_io_status() == hw::I2cStatus::kNack);
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
}

// Drive a driver into failed with `faults`, check it stops talking to the chip between re-probes, clear the
// faults and check it recovers within kReprobeEvery reads.
static void fail_and_recover(const hw::I2cFaults& faults, const char* expected_error) {
  Rig r;
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  r.bus.set_faults(0x6A, faults);
  ImuSample s;
  for (unsigned i = 0; i < drivers::Health::kFailAfter; ++i) {
    r.t += 10 * kMs;
    CHECK(imu.read(r.t, s) == ReadResult::kError);
  }
  CHECK(imu.health().state == HealthState::kFailed);
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kError);  // the ID re-check before the next read fails
  CHECK(std::string(imu.health().last_error) == expected_error);
  const uint64_t before = r.bus.transactions();
  for (unsigned i = 0; i + 1 < drivers::Health::kReprobeEvery; ++i) {
    r.t += 10 * kMs;
    CHECK(imu.read(r.t, s) == ReadResult::kError);
  }
  CHECK_EQ(r.bus.transactions(), before);  // failed: no I/O between re-probes
  r.bus.clear_faults(0x6A);
  int n = 0;
  ReadResult res = ReadResult::kError;
  while (res == ReadResult::kError && n++ < 2 * static_cast<int>(drivers::Health::kReprobeEvery)) {
    r.t += 10 * kMs;
    res = imu.read(r.t, s);
  }
  CHECK(res == ReadResult::kNotReady);  // re-probed and re-initialised
  CHECK(imu.health().state == HealthState::kOk);
  CHECK_EQ(imu.health().reinits, 1u);
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
}

TEST(long_nack_burst_fails_then_recovers) {
  fail_and_recover({.nack_next = 1000}, "WHO_AM_I read failed (i2c)");
}

TEST(timeouts_fail_then_recover) { fail_and_recover({.timeout_next = 1000}, "WHO_AM_I read failed (i2c)"); }

TEST(absent_device_fails_then_recovers) { fail_and_recover({.absent = true}, "WHO_AM_I read failed (i2c)"); }

TEST(stuck_0xff_is_never_a_sample_and_fails_the_id_check) {
  fail_and_recover({.stuck_byte = 0xFF},
                   "WHO_AM_I is not 0x6B (another chip at this address, or a stuck bus)");
}

TEST(a_burst_of_all_0xff_is_an_error) {
  Rig r;
  StuckBurst stuck(r.bus);
  drivers::Ism330dhcx imu(stuck, fast_config());
  CHECK(imu.init(r.t));
  r.t += 10 * kMs;
  ImuSample s;
  s.t_ns = -1;
  CHECK(imu.read(r.t, s) == ReadResult::kError);
  CHECK_EQ(s.t_ns, -1);  // not written
  CHECK(std::string(imu.health().last_error) == "all 14 output bytes 0xFF (SDA stuck high?)");
  stuck.on = false;
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
}

TEST(bit_flips_never_crash_or_hang_and_clear) {
  Rig r;
  r.physics(kG);
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  r.bus.set_faults(0x6A, {.bit_flip_rate = 0.02, .seed = 7});
  ImuSample s;
  int fresh = 0, errors = 0;
  for (int i = 0; i < 2000; ++i) {
    r.t += 5 * kMs;
    const ReadResult res = imu.read(r.t, s);
    fresh += res == ReadResult::kNew;
    errors += res == ReadResult::kError;
  }
  CHECK(fresh > 500);   // most polls still deliver
  CHECK(errors > 0);    // some corruption is detectable (reserved status bits, ID, read-back)
  r.bus.clear_faults(0x6A);
  int n = 0;
  while (imu.health().state != HealthState::kOk && n++ < 100) {
    r.t += 5 * kMs;
    (void)imu.read(r.t, s);
  }
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK(imu.health().state == HealthState::kOk);
  CHECK(std::fabs(s.accel_m_per_s2[2] - kG) < 0.01);
}

TEST(a_chip_reset_behind_the_drivers_back_is_noticed_and_reinitialised) {
  Rig r;
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  ImuSample s;
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  r.fresh_chip();  // power glitch: a chip in its reset state (power-down) at the same address
  ReadResult res = ReadResult::kNotReady;
  int polls = 0;
  while (res == ReadResult::kNotReady && polls++ < 100) {
    r.t += 5 * kMs;
    res = imu.read(r.t, s);
  }
  CHECK(res == ReadResult::kError);
  CHECK_EQ(imu.stale_after_ns(), static_cast<int64_t>(10 * 1e9 / 104));  // 10 periods (96 ms) > 50 ms
  CHECK(polls * 5 * kMs > imu.stale_after_ns());  // not before the stale limit
  CHECK(polls * 5 * kMs <= imu.stale_after_ns() + 5 * kMs);
  CHECK(std::string(imu.health().last_error) == "no new data for 10 ODR periods (chip reset or stopped?)");
  CHECK_EQ(imu.health().reinits, 1u);
  CHECK_EQ(r.chip->registers()[0x10], 0x48);  // the new chip was configured
  r.t += 10 * kMs;
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK(imu.health().state == HealthState::kOk);
}

TEST(a_wrong_chip_at_the_address_fails_with_a_clear_error) {
  Rig r;
  r.bus.attach(0x6A, std::make_unique<emulated::Vl53l0x>());  // a ToF sensor where the IMU should be
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(!imu.init(r.t));
  CHECK(imu.health().state == HealthState::kFailed);
  CHECK(std::string(imu.health().last_error) ==
        "WHO_AM_I is not 0x6B (another chip at this address, or a stuck bus)");
  ImuSample s;
  for (int i = 0; i < 50; ++i) CHECK(imu.read(r.t, s) == ReadResult::kError);
  CHECK(imu.health().state == HealthState::kFailed);
}

TEST(wire_time_of_a_sample_at_400_and_100_khz) {
  Rig r;
  drivers::Ism330dhcx imu(r.bus, fast_config());
  CHECK(imu.init(r.t));
  r.bus.set_timing({.clock_hz = 400'000, .sleep = false});
  ImuSample s;
  r.t += 10 * kMs;
  uint64_t before = r.bus.bus_busy_ns();
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  // STATUS_REG: addr+reg, addr, 1 byte = 4 bytes; burst: addr+reg, addr, 14 bytes = 17 bytes.
  const int64_t burst_400 = (9 * 17 + 2) * 2500;  // 387.5 µs ≈ 0.39 ms
  CHECK_EQ(burst_400, 387'500);
  CHECK_EQ(r.bus.bus_busy_ns() - before, static_cast<uint64_t>((9 * 4 + 2) * 2500 + burst_400));
  r.bus.set_timing({.clock_hz = 100'000, .sleep = false});
  r.t += 10 * kMs;
  before = r.bus.bus_busy_ns();
  CHECK(imu.read(r.t, s) == ReadResult::kNew);
  CHECK_EQ(r.bus.bus_busy_ns() - before, static_cast<uint64_t>((9 * 4 + 2) * 10'000 + (9 * 17 + 2) * 10'000));
}

TEST(physics_fed_from_another_thread_while_the_driver_reads) {
  hw::EmulatedI2c bus;  // the monotonic clock, as in hardware-in-the-loop
  bus.attach(0x6A, std::make_unique<emulated::Ism330dhcx>());
  ImuConfig c = fast_config();
  c.odr_hz = 1666;
  drivers::Ism330dhcx imu(bus, c);
  {  // the chip senses 1 g before the first sample (else the first samples would be of a 0 g world)
    const double a[3] = {0, 0, kG}, g[3] = {0, 0, 0};
    bus.with_device(0x6A, [&](hw::I2cDevice& d) { static_cast<emulated::Ism330dhcx&>(d).set_physical(a, g, 25); });
  }
  CHECK(imu.init(ballu::bus::monotonic_ns()));
  std::atomic<bool> stop{false};
  std::thread feeder([&] {
    for (int i = 0; !stop.load(); ++i) {
      const double a[3] = {0, 0, kG * (1 + (i % 2))};
      const double g[3] = {0, 0, 0};
      bus.with_device(0x6A, [&](hw::I2cDevice& d) { static_cast<emulated::Ism330dhcx&>(d).set_physical(a, g, 25); });
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
  });
  int fresh = 0;
  ImuSample s;
  const int64_t until = ballu::bus::monotonic_ns() + 100 * kMs;
  while (ballu::bus::monotonic_ns() < until) {
    if (imu.read(ballu::bus::monotonic_ns(), s) == ReadResult::kNew) {
      ++fresh;
      const double z = s.accel_m_per_s2[2];
      const bool whole = std::fabs(z - kG) < 0.01 || std::fabs(z - 2 * kG) < 0.01;  // one sample, never torn
      if (!whole) std::fprintf(stderr, "torn or stale sample: z = %.6f\n", z);
      CHECK(whole);
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  stop = true;
  feeder.join();
  CHECK(fresh > 20);
  CHECK_EQ(imu.health().errors, 0u);
}

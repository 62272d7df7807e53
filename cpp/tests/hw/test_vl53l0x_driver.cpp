// The VL53L0X driver against the emulated chip: the start-up sequence, reads at the timing budget, invalid
// ranges, every injected bus fault, the result timeout and re-init (ranging stopped, chip reset), a wrong
// chip at the address, and the wire time of a result.
#include <cmath>
#include <string>

#include "ballu/drivers/vl53l0x.hpp"
#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/emulated/vl53l0x.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "check.hpp"

using namespace ballu;
using drivers::HealthState;
using drivers::ReadResult;
using drivers::TofConfig;
using drivers::TofSample;

namespace {

constexpr int64_t kMs = 1'000'000;
constexpr hw::RetryPolicy kFast{.attempts = 3, .backoff = std::chrono::microseconds(1)};

TofConfig fast_config() {
  TofConfig c;
  c.retry = kFast;
  return c;
}

struct Rig {
  int64_t t = 1'000'000'000;
  hw::EmulatedI2c bus{[this] { return t; }};
  emulated::Vl53l0x* chip = nullptr;
  Rig() { fresh_chip(); }
  emulated::Vl53l0x& fresh_chip() {
    chip = &bus.attach_as(0x29, std::make_unique<emulated::Vl53l0x>());
    return *chip;
  }
  void range(double m, uint8_t status = 11) {
    bus.with_device(0x29, [&](hw::I2cDevice& d) { static_cast<emulated::Vl53l0x&>(d).set_range(m, status); });
  }
};

}  // namespace

TEST(config_is_checked) {
  CHECK(drivers::Vl53l0x::check(TofConfig{}).empty());
  TofConfig c;
  c.timing_budget_us = 1000;
  CHECK(drivers::Vl53l0x::check(c).find("timing_budget_us 1000") != std::string::npos);
  c = {};
  c.timeout_factor = 0.5;
  CHECK(!drivers::Vl53l0x::check(c).empty());
  c = {};
  c.address = 0x90;
  CHECK(!drivers::Vl53l0x::check(c).empty());
  Rig r;
  drivers::Vl53l0x tof(r.bus, c);
  CHECK(!tof.init(r.t));
  CHECK_EQ(r.bus.transactions(), 0u);
}

TEST(init_reads_the_stop_variable_and_starts_continuous_ranging) {
  Rig r;
  r.chip->set_stop_variable(0x5A);
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  CHECK(tof.health().state == HealthState::kOk);
  CHECK_EQ(tof.stop_variable(), 0x5A);
  CHECK_EQ(r.chip->stop_variable(), 0x5A);  // written back unchanged
  CHECK(r.chip->continuous());
  CHECK_EQ(r.chip->registers()[0x80], 0x00);  // left in bank 0, 0x80 cleared
  CHECK_EQ(r.chip->bank1()[0x00], 0x01);
  CHECK_EQ(tof.timeout_ns(), 99 * kMs);     // 3 × 33 ms
}

TEST(reads_at_the_budget_in_metres) {
  Rig r;
  r.range(0.3456);
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  TofSample s;
  r.t += 20 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNotReady);
  r.t += 14 * kMs;  // 34 ms after the start
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK_EQ(s.t_ns, r.t);
  CHECK_EQ(s.range_status, 11);
  CHECK(std::fabs(s.range_m - 0.346f) < 1e-6);
  CHECK_EQ(r.chip->registers()[0x13] & 0x07, 0);  // the interrupt was cleared
  CHECK(tof.read(r.t + kMs, s) == ReadResult::kNotReady);
  r.range(1.5);
  r.t += 33 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(std::fabs(s.range_m - 1.5f) < 1e-6);
  CHECK(tof.health().state == HealthState::kOk);
}

TEST(invalid_and_out_of_range_read_nan) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  TofSample s;
  for (const int status : {4, 5, 6}) {
    r.range(0.5, static_cast<uint8_t>(status));
    r.t += 33 * kMs;
    CHECK(tof.read(r.t, s) == ReadResult::kNew);  // a valid answer: "nothing in range"
    CHECK_EQ(s.range_status, status);
    CHECK(std::isnan(s.range_m));
  }
  r.range(9.0, 11);  // status valid but at the 8190 mm ceiling
  r.t += 33 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(std::isnan(s.range_m));
  CHECK(tof.health().state == HealthState::kOk);
}

TEST(short_fault_bursts_are_retried) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  TofSample s;
  r.t += 34 * kMs;
  r.bus.set_faults(0x29, {.nack_next = 2});
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(tof.health().state == HealthState::kDegraded);
  CHECK_EQ(tof.health().retries, 2u);
  r.t += 33 * kMs;
  r.bus.set_faults(0x29, {.timeout_next = 3});
  CHECK(tof.read(r.t, s) == ReadResult::kError);
  CHECK(tof.last_io_status() == hw::I2cStatus::kTimeout);
  CHECK(tof.read(r.t, s) == ReadResult::kNew);  // the result waited
  CHECK(tof.health().state == HealthState::kOk);
}

static void fail_and_recover(const hw::I2cFaults& faults, const char* expected_error) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  r.bus.set_faults(0x29, faults);
  TofSample s;
  for (unsigned i = 0; i < drivers::Health::kFailAfter; ++i) {
    r.t += 33 * kMs;
    CHECK(tof.read(r.t, s) == ReadResult::kError);
  }
  CHECK(tof.health().state == HealthState::kFailed);
  r.t += 33 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kError);  // re-probe fails
  CHECK(std::string(tof.health().last_error) == expected_error);
  const uint64_t before = r.bus.transactions();
  for (unsigned i = 0; i + 1 < drivers::Health::kReprobeEvery; ++i) CHECK(tof.read(r.t, s) == ReadResult::kError);
  CHECK_EQ(r.bus.transactions(), before);
  r.bus.clear_faults(0x29);
  ReadResult res = ReadResult::kError;
  int n = 0;
  while (res == ReadResult::kError && n++ < 2 * static_cast<int>(drivers::Health::kReprobeEvery)) {
    r.t += kMs;
    res = tof.read(r.t, s);
  }
  CHECK(res == ReadResult::kNotReady);
  CHECK(tof.health().state == HealthState::kOk);
  CHECK_EQ(tof.health().reinits, 1u);
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
}

TEST(nack_burst_fails_then_recovers) { fail_and_recover({.nack_next = 1000}, "model ID read failed (i2c)"); }
TEST(timeouts_fail_then_recover) { fail_and_recover({.timeout_next = 1000}, "model ID read failed (i2c)"); }
TEST(absent_device_fails_then_recovers) { fail_and_recover({.absent = true}, "model ID read failed (i2c)"); }
TEST(stuck_0xff_fails_then_recovers) {
  fail_and_recover({.stuck_byte = 0xFF}, "model ID is not 0xEE (another chip at this address, or a stuck bus)");
}

TEST(bit_flips_never_crash_or_hang_and_clear) {
  Rig r;
  r.range(0.8);
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  r.bus.set_faults(0x29, {.bit_flip_rate = 0.02, .seed = 11});
  TofSample s;
  int fresh = 0;
  for (int i = 0; i < 1000; ++i) {
    r.t += 10 * kMs;
    fresh += tof.read(r.t, s) == ReadResult::kNew;
  }
  CHECK(fresh > 100);
  r.bus.clear_faults(0x29);
  int n = 0;
  ReadResult res = ReadResult::kError;
  while (!(res == ReadResult::kNew && tof.health().state == HealthState::kOk) && n++ < 300) {
    r.t += 10 * kMs;
    res = tof.read(r.t, s);
  }
  CHECK(res == ReadResult::kNew);
  CHECK(tof.health().state == HealthState::kOk);
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(std::fabs(s.range_m - 0.8f) < 1e-6);
}

TEST(ranging_stopped_behind_the_drivers_back_times_out_and_restarts) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  TofSample s;
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(hw::write_reg8(r.bus, 0x29, 0x00, 0x00).status == hw::I2cStatus::kOk);  // someone stops it
  const int64_t last = r.t;
  ReadResult res = ReadResult::kNotReady;
  while (res == ReadResult::kNotReady && r.t - last < 1000 * kMs) {
    r.t += 5 * kMs;
    res = tof.read(r.t, s);
  }
  CHECK(res == ReadResult::kError);
  CHECK(r.t - last > tof.timeout_ns());
  CHECK(r.t - last <= tof.timeout_ns() + 5 * kMs);
  CHECK(std::string(tof.health().last_error) == "timeout: no range result within timeout_factor x timing budget");
  CHECK(tof.health().state == HealthState::kDegraded);
  CHECK(r.chip->continuous());  // restarted
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  CHECK(tof.health().state == HealthState::kOk);
}

TEST(a_chip_reset_behind_the_drivers_back_is_reinitialised) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  TofSample s;
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  r.fresh_chip();  // brown-out: idle, default registers
  r.chip->set_stop_variable(0x77);
  ReadResult res = ReadResult::kNotReady;
  int polls = 0;
  while (res == ReadResult::kNotReady && polls++ < 100) {
    r.t += 5 * kMs;
    res = tof.read(r.t, s);
  }
  CHECK(res == ReadResult::kError);
  CHECK_EQ(tof.health().reinits, 1u);
  CHECK_EQ(tof.stop_variable(), 0x77);  // re-read from the new chip
  CHECK(r.chip->continuous());
  r.t += 34 * kMs;
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
}

TEST(a_driver_left_in_bank_1_finds_its_chip_again) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(hw::write_reg8(r.bus, 0x29, 0xFF, 0x01).status == hw::I2cStatus::kOk);  // a sequence cut off half-way
  CHECK(tof.init(r.t));
  CHECK(r.chip->continuous());
}

TEST(a_wrong_chip_at_the_address_fails_with_a_clear_error) {
  Rig r;
  r.bus.attach(0x29, std::make_unique<emulated::Ism330dhcx>());
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(!tof.init(r.t));
  CHECK(tof.health().state == HealthState::kFailed);
  CHECK(std::string(tof.health().last_error) ==
        "model ID is not 0xEE (another chip at this address, or a stuck bus)");
  TofSample s;
  for (int i = 0; i < 50; ++i) CHECK(tof.read(r.t, s) == ReadResult::kError);
  CHECK(tof.health().state == HealthState::kFailed);
}

TEST(wire_time_of_a_result_at_400_khz) {
  Rig r;
  drivers::Vl53l0x tof(r.bus, fast_config());
  CHECK(tof.init(r.t));
  r.bus.set_timing({.clock_hz = 400'000, .sleep = false});
  TofSample s;
  r.t += 34 * kMs;
  const uint64_t before = r.bus.bus_busy_ns();
  CHECK(tof.read(r.t, s) == ReadResult::kNew);
  // status: 1+1+1+1 = 4 bytes; result burst: 1+1+1+12 = 15; interrupt clear: 1+1+1 = 3 (2.5 µs per 9-bit byte)
  const uint64_t expected = ((9 * 4 + 2) + (9 * 15 + 2) + (9 * 3 + 2)) * 2500ull;
  CHECK_EQ(r.bus.bus_busy_ns() - before, expected);
}

// The AM4096 driver against the emulated chip: probe, decoding (angles, SRCH, magnet flags), one transaction
// per read and no EEPROM access, and every injected fault (NACK burst, timeout, absent then back, stuck 0xFF,
// bit flips, the chip busy programming its EEPROM) → retry, degraded / failed health, recovery, no hang.
#include <atomic>
#include <cmath>
#include <numbers>
#include <thread>

#include "ballu/drivers/am4096.hpp"
#include "ballu/emulated/am4096.hpp"
#include "check.hpp"

using namespace ballu;
using drivers::EncoderSample;
using drivers::HealthState;
using drivers::ReadResult;

namespace {

constexpr uint8_t kAddr = 0x10;
constexpr double kPi = std::numbers::pi;
constexpr double kCount = 2 * kPi / 4096;

struct Rig {
  int64_t t = 1'000'000;
  hw::EmulatedI2c bus{[this] { return t; }};
  emulated::Am4096& chip = bus.attach_as(kAddr, std::make_unique<emulated::Am4096>(kAddr));
  drivers::Am4096 enc{bus, drivers::EncoderConfig{kAddr, {3, std::chrono::microseconds(50)}}};
  void angle(double a) {
    bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_angle(a); });
  }
  ReadResult read(EncoderSample& s) {
    t += 1'000'000;
    return enc.read(t, s);
  }
};

bool near(double a, double b, double tol) { return std::fabs(a - b) <= tol; }

}  // namespace

TEST(init_then_angles) {
  Rig r;
  CHECK(r.enc.health().state == HealthState::kFailed);  // until init
  CHECK(r.enc.init(r.t));
  CHECK(r.enc.health().state == HealthState::kOk);
  EncoderSample s;
  r.angle(kPi / 2);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(s.counts, 1024);
  CHECK(near(s.angle_rad, kPi / 2, 1e-12));
  CHECK(s.valid);
  CHECK_EQ(s.t_ns, r.t);
  r.angle(-kPi / 2);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(s.counts, 3072);
  CHECK(near(s.angle_rad, -kPi / 2, 1e-12));
  r.angle(kPi);  // 2048 counts: the half turn is -π in [-π, π)
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(s.counts, 2048);
  CHECK(near(s.angle_rad, -kPi, 1e-12));
  r.angle(kPi - kCount);  // 2047 counts
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(near(s.angle_rad, kPi - kCount, 1e-12));
  for (double a = -10; a < 10; a += 0.37) {  // any angle: within one count of the truth, wrapped
    r.angle(a);
    CHECK(r.read(s) == ReadResult::kNew);
    CHECK(s.angle_rad >= -kPi && s.angle_rad < kPi);
    const double d = std::remainder(a - s.angle_rad, 2 * kPi);
    CHECK(d >= -1e-9 && d < kCount + 1e-9);
  }
}

TEST(one_transaction_per_read_and_no_eeprom) {
  Rig r;
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_pi_clock_stretch_bug(true); });
  CHECK(r.enc.init(r.t));
  const uint64_t before = r.bus.transactions();
  EncoderSample s;
  for (int i = 0; i < 100; ++i) CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(r.bus.transactions() - before, 100u);
  CHECK_EQ(r.chip.eeprom_reads(), 0u);
  CHECK_EQ(r.chip.eeprom_writes(), 0u);
}

TEST(srch_and_magnet_are_samples_not_errors) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_searching(true); });
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(s.srch);
  CHECK(!s.valid);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) {
    auto& c = static_cast<emulated::Am4096&>(d);
    c.set_searching(false);
    c.set_magnet(true, false);
  });
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(!s.srch);
  CHECK(s.magnet_too_far);
  CHECK(!s.magnet_too_close);
  CHECK(!s.valid);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_magnet(false, true); });
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(s.magnet_too_close);
  CHECK(!s.valid);
  r.bus.with_device(kAddr, [](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_magnet(false, false); });
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(s.valid);
  CHECK(r.enc.health().state == HealthState::kOk);
  CHECK_EQ(r.enc.health().errors, 0u);
}

TEST(srch_at_power_up_until_the_chip_has_found_its_position) {
  Rig r;
  r.bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).power_up(r.t, 3'500'000); });
  CHECK(r.enc.init(r.t));  // the chip answers: init passes, samples are not valid yet
  EncoderSample s;
  CHECK(r.read(s) == ReadResult::kNew);  // +1 ms
  CHECK(!s.valid);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.read(s) == ReadResult::kNew);  // +3 ms
  CHECK(!s.valid);
  CHECK(r.read(s) == ReadResult::kNew);  // +4 ms
  CHECK(s.valid);
}

TEST(nack_burst_within_retries_is_degraded_then_ok) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  r.bus.set_faults(kAddr, {.nack_next = 2});
  CHECK(r.read(s) == ReadResult::kNew);  // third attempt
  CHECK(r.enc.health().state == HealthState::kDegraded);
  CHECK_EQ(r.enc.health().retries, 2u);
  CHECK_EQ(r.enc.health().errors, 0u);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.enc.health().state == HealthState::kOk);
}

TEST(nack_burst_beyond_retries_is_an_error_then_recovers) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  s.counts = 77;
  r.bus.set_faults(kAddr, {.nack_next = 4});
  CHECK(r.read(s) == ReadResult::kError);  // 3 attempts NACKed
  CHECK_EQ(s.counts, 77);                  // untouched
  CHECK(r.enc.health().state == HealthState::kDegraded);
  CHECK_EQ(r.enc.health().errors, 1u);
  CHECK(r.read(s) == ReadResult::kNew);  // 4th NACK, then ok
  CHECK(r.enc.health().state == HealthState::kDegraded);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.enc.health().state == HealthState::kOk);
}

TEST(timeouts_then_recovery) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  r.bus.set_faults(kAddr, {.timeout_next = 3});
  CHECK(r.read(s) == ReadResult::kError);
  CHECK_EQ(std::string(r.enc.health().last_error), std::string("am4096 read: timeout"));
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.enc.health().state == HealthState::kOk);
}

TEST(absent_then_back_fails_reprobes_and_recovers) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  r.bus.set_faults(kAddr, {.absent = true});
  for (unsigned i = 0; i < drivers::Health::kFailAfter; ++i) CHECK(r.read(s) == ReadResult::kError);
  CHECK(r.enc.health().state == HealthState::kFailed);
  // failed: the next read re-probes (3 attempts), then no traffic until the kReprobeEvery-th read
  uint64_t before = r.bus.transactions();
  CHECK(r.read(s) == ReadResult::kError);
  CHECK_EQ(r.bus.transactions() - before, 3u);
  before = r.bus.transactions();
  for (unsigned i = 1; i < drivers::Health::kReprobeEvery; ++i) CHECK(r.read(s) == ReadResult::kError);
  CHECK_EQ(r.bus.transactions() - before, 0u);
  CHECK(r.read(s) == ReadResult::kError);  // kReprobeEvery reads after the last probe: a probe
  CHECK_EQ(r.bus.transactions() - before, 3u);
  // the chip is back: the next probe passes and yields the sample
  r.bus.clear_faults(kAddr);
  r.angle(kPi / 2);
  ReadResult res = ReadResult::kError;
  unsigned polls = 0;
  while (res != ReadResult::kNew && polls < 100) {
    res = r.read(s);
    ++polls;
  }
  CHECK(res == ReadResult::kNew);
  CHECK_EQ(polls, drivers::Health::kReprobeEvery);
  CHECK_EQ(s.counts, 1024);
  CHECK(r.enc.health().state == HealthState::kOk);
  CHECK_EQ(r.enc.health().reinits, 1u);
  CHECK(r.read(s) == ReadResult::kNew);
}

TEST(absent_at_init_then_attached) {
  int64_t t = 0;
  hw::EmulatedI2c bus([&] { return t; });
  drivers::Am4096 enc(bus, {kAddr, {2, std::chrono::microseconds(10)}});
  CHECK(!enc.init(t));
  CHECK(enc.health().state == HealthState::kFailed);
  bus.attach(kAddr, std::make_unique<emulated::Am4096>(kAddr));
  EncoderSample s;
  CHECK(enc.read(++t, s) == ReadResult::kNew);  // the first read of a failed chip probes
  CHECK(enc.health().state == HealthState::kOk);
  CHECK_EQ(enc.health().reinits, 0u);  // the first pass is not a re-init
}

TEST(stuck_ff_is_implausible_then_recovers) {
  Rig r;
  CHECK(r.enc.init(r.t));
  EncoderSample s;
  r.bus.set_faults(kAddr, {.stuck_byte = 0xFF});
  for (unsigned i = 0; i < drivers::Health::kFailAfter; ++i) CHECK(r.read(s) == ReadResult::kError);
  CHECK(r.enc.health().state == HealthState::kFailed);
  CHECK_EQ(r.enc.health().retries, 0u);  // the transfer itself succeeded: no retries, implausible data
  CHECK(std::string(r.enc.health().last_error).find("implausible") != std::string::npos);
  CHECK(r.read(s) == ReadResult::kError);  // the probe sees 0xFFFF too
  r.bus.clear_faults(kAddr);
  for (unsigned i = 1; i < drivers::Health::kReprobeEvery; ++i) CHECK(r.read(s) == ReadResult::kError);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.enc.health().state == HealthState::kOk);
}

TEST(stuck_zero_reads_as_angle_zero) {
  // A bus stuck low is indistinguishable from angle 0 with a good magnet: documented, not detected.
  Rig r;
  CHECK(r.enc.init(r.t));
  r.angle(1.0);
  r.bus.set_faults(kAddr, {.stuck_byte = 0x00});
  EncoderSample s;
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(s.counts, 0);
}

TEST(bit_flips_never_crash_and_samples_stay_in_range) {
  Rig r;
  CHECK(r.enc.init(r.t));
  r.angle(0.5);
  r.bus.set_faults(kAddr, {.bit_flip_rate = 0.02, .seed = 42});
  EncoderSample s;
  unsigned fresh = 0, errors = 0;
  for (int i = 0; i < 3000; ++i) {
    const ReadResult res = r.read(s);
    if (res == ReadResult::kNew) {
      ++fresh;
      CHECK(s.counts < 4096);
      CHECK(s.angle_rad >= -kPi && s.angle_rad < kPi);
    } else {
      ++errors;
    }
  }
  CHECK(fresh > 1000);
  CHECK(errors > 0);  // flips into bits [14:12] or both magnet bits are caught
  r.bus.clear_faults(kAddr);
  for (unsigned i = 0; i <= drivers::Health::kReprobeEvery; ++i) r.read(s);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK_EQ(s.counts, static_cast<uint16_t>(std::floor(0.5 / kCount)));
  CHECK(r.enc.health().state == HealthState::kOk);
}

TEST(chip_programming_eeprom_nacks_for_20_ms) {
  Rig r;
  CHECK(r.enc.init(r.t));
  // someone else (a setup tool) writes EEPROM word 1: the chip is deaf for 20 ms
  const uint8_t w[3] = {1, 0x00, 0x01};
  const hw::I2cMsg m = hw::I2cMsg::write(w);
  CHECK(r.bus.transfer(kAddr, {&m, 1}) == hw::I2cStatus::kOk);
  EncoderSample s;
  unsigned errors = 0;
  for (int i = 0; i < 19; ++i) errors += r.read(s) == ReadResult::kError;  // 1 ms each
  CHECK_EQ(errors, 19u);
  CHECK(r.enc.health().state == HealthState::kFailed);
  for (unsigned i = 0; i <= drivers::Health::kReprobeEvery; ++i) r.read(s);
  CHECK(r.read(s) == ReadResult::kNew);
  CHECK(r.enc.health().state == HealthState::kOk);
  CHECK_EQ(r.chip.eeprom_writes(), 1u);  // only the tool's
}

namespace {
// Another chip at the encoder's address: registers that are not AM4096 words.
struct Impostor : hw::I2cDevice {
  void start(bool, int64_t) noexcept override {}
  bool write_byte(uint8_t) noexcept override { return true; }
  uint8_t read_byte() noexcept override { return 0x7A; }
};
}  // namespace

TEST(another_chip_at_the_address_fails_init) {
  int64_t t = 0;
  hw::EmulatedI2c bus([&] { return t; });
  bus.attach(kAddr, std::make_unique<Impostor>());
  drivers::Am4096 enc(bus, {kAddr, {}});
  CHECK(!enc.init(t));
  CHECK(std::string(enc.health().last_error).find("implausible") != std::string::npos);
}

TEST(encoder_set_reads_four_joints) {
  int64_t t = 0;
  hw::EmulatedI2c bus([&] { return t; });
  std::array<drivers::EncoderConfig, 4> cfgs;
  for (uint8_t i = 0; i < 4; ++i) {
    cfgs[i].address = static_cast<uint8_t>(0x10 + i);
    cfgs[i].retry = {2, std::chrono::microseconds(10)};
    auto& c = bus.attach_as(cfgs[i].address, std::make_unique<emulated::Am4096>(cfgs[i].address));
    c.set_counts(static_cast<uint16_t>(100 * (i + 1)));
  }
  drivers::EncoderSet set(bus, cfgs);
  CHECK(set.init(t));
  EncoderSample out[4];
  CHECK(set.read_all(++t, out) == ReadResult::kNew);
  for (int i = 0; i < 4; ++i) CHECK_EQ(out[i].counts, 100 * (i + 1));
  CHECK_EQ(set.encoder(drivers::Joint::kLeftKnee).address(), 0x12);
  bus.set_faults(0x12, {.absent = true});
  CHECK(set.read_all(++t, out) == ReadResult::kError);
  CHECK(set.result(2) == ReadResult::kError);
  CHECK(set.result(3) == ReadResult::kNew);
  CHECK(set.health(2).state == HealthState::kDegraded);
  CHECK(set.health(0).state == HealthState::kOk);
}

TEST(physics_thread_feeds_angles_while_the_driver_reads) {
  hw::EmulatedI2c bus;  // the monotonic clock
  bus.attach(kAddr, std::make_unique<emulated::Am4096>(kAddr));
  drivers::Am4096 enc(bus, {kAddr, {}});
  CHECK(enc.init(0));
  std::atomic<bool> stop{false};
  std::thread physics([&] {
    double a = 0;
    while (!stop.load()) {
      a += 0.001;
      bus.with_device(kAddr, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_angle(a); });
    }
  });
  EncoderSample s;
  unsigned fresh = 0;
  for (int i = 0; i < 2000; ++i) fresh += enc.read(i, s) == ReadResult::kNew;
  stop = true;
  physics.join();
  CHECK_EQ(fresh, 2000u);
}

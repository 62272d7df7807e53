// The PCA9685 driver and its PwmOutput channels against the emulated chip: the init sequence (prescale,
// wake, the 500 µs before RESTART, AI), pulses within one count of the command, bad arguments, every injected
// fault → an errno status naming chip/address/register, health, recovery (also from a chip that browned out
// and came back asleep with reset registers). The bus runs on the monotonic clock, because the driver's
// oscillator wait is a real sleep.
#include <cerrno>
#include <cmath>
#include <string>

#include "ballu/drivers/pca9685.hpp"
#include "ballu/emulated/pca9685.hpp"
#include "check.hpp"

using namespace ballu;
using drivers::HealthState;

namespace {

constexpr uint8_t kAddr = 0x40;

struct Rig {
  hw::EmulatedI2c bus;
  emulated::Pca9685* chip = &bus.attach_as(kAddr, std::make_unique<emulated::Pca9685>());
  drivers::Pca9685 pca{bus, drivers::Pca9685Config{kAddr, 25e6, {3, std::chrono::microseconds(20)}}};
  double count_ns() const { return chip->period_ns() / 4096.0; }
  void replace_with_fresh_chip() {  // a brown-out: the chip is back with its reset registers
    chip = &bus.attach_as(kAddr, std::make_unique<emulated::Pca9685>());
  }
};

bool contains(const std::string& s, const char* part) { return s.find(part) != std::string::npos; }

}  // namespace

TEST(init_at_50_hz) {
  Rig r;
  CHECK(!r.pca.initialized());
  const hw::PwmStatus s = r.pca.init(50.0);
  CHECK(s);
  CHECK(s.what.empty());
  CHECK_EQ(r.chip->prescale(), 121);
  CHECK(!r.chip->sleeping());
  CHECK(!r.chip->stopped());
  CHECK_EQ(r.chip->early_restarts(), 0u);  // waited ≥ 500 µs before RESTART
  CHECK_EQ(r.chip->reg(0x00), 0x21);      // AI | ALLCALL, RESTART cleared
  CHECK_EQ(r.chip->reg(0x01), 0x04);      // OUTDRV
  CHECK(std::fabs(r.pca.frequency_hz() - 25e6 / (4096.0 * 122)) < 1e-9);
  CHECK(std::fabs(r.pca.frequency_hz() - r.chip->frequency_hz()) < 1e-9);
  CHECK(r.pca.health().state == HealthState::kOk);
}

TEST(pulses_within_one_count) {
  Rig r;
  CHECK(r.pca.init(50.0));
  for (int ch = 0; ch < 16; ch += 5) {
    for (uint64_t p = 500'000; p <= 2'500'000; p += 12'345) {
      const uint64_t before = r.bus.transactions();
      CHECK(r.pca.set_pulse_ns(ch, p));
      CHECK_EQ(r.bus.transactions() - before, 1u);  // one 4-byte write
      CHECK(std::fabs(r.chip->pulse_ns(ch) - static_cast<double>(p)) <= r.count_ns());
    }
  }
  // 1500 µs: OFF = 307 = bytes 0x33 0x01 at LED3 (0x12)
  CHECK(r.pca.set_pulse_ns(3, 1'500'000));
  CHECK_EQ(r.chip->reg(0x12), 0x00);
  CHECK_EQ(r.chip->reg(0x13), 0x00);
  CHECK_EQ(r.chip->reg(0x14), 0x33);
  CHECK_EQ(r.chip->reg(0x15), 0x01);
  CHECK(r.pca.set_off(3));
  CHECK_EQ(r.chip->pulse_ns(3), 0.0);
  CHECK_EQ(r.chip->reg(0x15), 0x10);
  CHECK(r.pca.set_pulse_ns(3, 0));
  CHECK_EQ(r.chip->pulse_ns(3), 0.0);
  CHECK(r.pca.set_pulse_ns(3, 20'000'000));  // the whole (requested) period: full on
  CHECK_EQ(r.chip->pulse_ns(3), r.chip->period_ns());
  CHECK(r.pca.health().state == HealthState::kOk);
}

TEST(bad_arguments_are_einval) {
  Rig r;
  CHECK_EQ(r.pca.set_pulse_ns(0, 1'000'000).error, EINVAL);  // before init
  CHECK_EQ(r.pca.init(10.0).error, EINVAL);                  // prescale > 255
  CHECK_EQ(r.pca.init(2000.0).error, EINVAL);                // prescale < 3
  CHECK_EQ(r.pca.init(0.0).error, EINVAL);
  CHECK_EQ(r.bus.transactions(), 0u);
  CHECK(r.pca.init(50.0));
  CHECK_EQ(r.pca.set_pulse_ns(16, 1'000'000).error, EINVAL);
  CHECK_EQ(r.pca.set_pulse_ns(-1, 1'000'000).error, EINVAL);
  CHECK_EQ(r.pca.set_off(16).error, EINVAL);
  const hw::PwmStatus s = r.pca.set_pulse_ns(0, 30'000'000);
  CHECK_EQ(s.error, EINVAL);
  CHECK(contains(s.what, "pca9685@0x40"));
}

TEST(prescale_formula) {
  CHECK_EQ(drivers::Pca9685::prescale_for(25e6, 50), 121);
  CHECK_EQ(drivers::Pca9685::prescale_for(25e6, 200), 30);  // the reset value 0x1E
  CHECK_EQ(drivers::Pca9685::prescale_for(25e6, 1526), 3);
  CHECK_EQ(drivers::Pca9685::prescale_for(25e6, 23), -1);
  CHECK_EQ(drivers::Pca9685::counts_for(1'500'000, 20e6), 307u);
  CHECK_EQ(drivers::Pca9685::counts_for(20'000'000, 20e6), 4096u);
}

TEST(nack_within_retries_degraded_then_ok) {
  Rig r;
  CHECK(r.pca.init(50.0));
  r.bus.set_faults(kAddr, {.nack_next = 2});
  CHECK(r.pca.set_pulse_ns(1, 1'000'000));
  CHECK(r.pca.health().state == HealthState::kDegraded);
  CHECK_EQ(r.pca.health().retries, 2u);
  CHECK(std::fabs(r.chip->pulse_ns(1) - 1e6) <= r.count_ns());
  CHECK(r.pca.set_pulse_ns(1, 1'100'000));
  CHECK(r.pca.health().state == HealthState::kOk);
}

TEST(nack_beyond_retries_is_eremoteio_naming_the_register) {
  Rig r;
  CHECK(r.pca.init(50.0));
  r.bus.set_faults(kAddr, {.nack_next = 3});
  const hw::PwmStatus s = r.pca.set_pulse_ns(3, 1'000'000);
  CHECK_EQ(s.error, EREMOTEIO);
  CHECK(contains(s.what, "pca9685@0x40"));
  CHECK(contains(s.what, "LED3 (0x12)"));
  CHECK(contains(s.what, "nack"));
  CHECK(r.pca.health().state == HealthState::kDegraded);
  CHECK_EQ(r.pca.health().errors, 1u);
  // the next call verifies MODE1 and PRE_SCALE (two reads), then writes
  const uint64_t before = r.bus.transactions();
  CHECK(r.pca.set_pulse_ns(3, 1'000'000));
  CHECK_EQ(r.bus.transactions() - before, 3u);
  CHECK(std::fabs(r.chip->pulse_ns(3) - 1e6) <= r.count_ns());
  CHECK(r.pca.health().state == HealthState::kOk);
}

TEST(timeout_is_etimedout) {
  Rig r;
  CHECK(r.pca.init(50.0));
  r.bus.set_faults(kAddr, {.timeout_next = 3});
  const hw::PwmStatus s = r.pca.set_off(0);
  CHECK_EQ(s.error, ETIMEDOUT);
  CHECK(contains(s.what, "timeout"));
  CHECK(r.pca.set_off(0));
}

TEST(init_fault_names_the_step) {
  Rig r;
  r.bus.set_faults(kAddr, {.absent = true});
  const hw::PwmStatus s = r.pca.init(50.0);
  CHECK_EQ(s.error, EREMOTEIO);
  CHECK(contains(s.what, "read MODE1"));
  CHECK(r.pca.health().state == HealthState::kFailed);
  CHECK(!r.pca.initialized());
  r.bus.clear_faults(kAddr);
  CHECK(r.pca.set_pulse_ns(2, 1'500'000));  // the failed chip is re-probed (init), then written
  CHECK(r.pca.initialized());
  CHECK(std::fabs(r.chip->pulse_ns(2) - 1.5e6) <= r.count_ns());
}

TEST(absent_fails_then_a_reset_chip_comes_back) {
  Rig r;
  CHECK(r.pca.init(50.0));
  CHECK(r.pca.set_pulse_ns(4, 1'200'000));
  r.bus.set_faults(kAddr, {.absent = true});
  // first failure, then four failed verifications
  for (unsigned i = 0; i < drivers::Health::kFailAfter; ++i) CHECK_EQ(r.pca.set_pulse_ns(4, 1'200'000).error, EREMOTEIO);
  CHECK(r.pca.health().state == HealthState::kFailed);
  uint64_t before = r.bus.transactions();
  CHECK(!r.pca.set_pulse_ns(4, 1'200'000));  // the first call of a failed chip re-probes (3 attempts)
  CHECK_EQ(r.bus.transactions() - before, 3u);
  before = r.bus.transactions();
  for (unsigned i = 1; i < drivers::Health::kReprobeEvery; ++i) {
    const hw::PwmStatus s = r.pca.set_pulse_ns(4, 1'200'000);
    CHECK_EQ(s.error, EIO);
    CHECK(contains(s.what, "re-probe"));
  }
  CHECK_EQ(r.bus.transactions() - before, 0u);  // no traffic between re-probes
  // the chip is back after a brown-out: reset registers, asleep
  r.bus.clear_faults(kAddr);
  r.replace_with_fresh_chip();
  CHECK(r.chip->sleeping());
  CHECK(r.pca.set_pulse_ns(4, 1'200'000));  // the re-probe runs init, then the pulse is written
  CHECK(!r.chip->sleeping());
  CHECK_EQ(r.chip->prescale(), 121);
  CHECK(std::fabs(r.chip->pulse_ns(4) - 1.2e6) <= r.count_ns());
  CHECK(r.pca.health().state == HealthState::kOk);
  CHECK_EQ(r.pca.health().reinits, 1u);
}

TEST(brown_out_between_two_writes_is_noticed) {
  Rig r;
  CHECK(r.pca.init(50.0));
  CHECK(r.pca.set_pulse_ns(0, 1'000'000));
  r.bus.set_faults(kAddr, {.absent = true});
  CHECK(!r.pca.set_pulse_ns(0, 1'000'000));
  r.bus.clear_faults(kAddr);
  r.replace_with_fresh_chip();  // asleep, PRE_SCALE 0x1E: a blind write would do nothing
  CHECK(r.pca.set_pulse_ns(0, 1'000'000));
  CHECK(!r.chip->sleeping());
  CHECK_EQ(r.chip->prescale(), 121);
  CHECK(std::fabs(r.chip->pulse_ns(0) - 1e6) <= r.count_ns());
}

TEST(stuck_ff_fails_the_prescale_read_back) {
  Rig r;
  r.bus.set_faults(kAddr, {.stuck_byte = 0xFF});
  const hw::PwmStatus s = r.pca.init(50.0);
  CHECK_EQ(s.error, EIO);
  CHECK(contains(s.what, "PRE_SCALE (0xfe) reads 0xff"));
  r.bus.clear_faults(kAddr);
  CHECK(r.pca.init(50.0));
  CHECK(r.pca.health().state == HealthState::kOk);
}

namespace {
struct Impostor : hw::I2cDevice {
  void start(bool, int64_t) noexcept override {}
  bool write_byte(uint8_t) noexcept override { return true; }
  uint8_t read_byte() noexcept override { return 0x00; }
};
}  // namespace

TEST(another_chip_at_the_address_fails_init) {
  hw::EmulatedI2c bus;
  bus.attach(kAddr, std::make_unique<Impostor>());
  drivers::Pca9685 pca(bus, {});
  const hw::PwmStatus s = pca.init(50.0);
  CHECK_EQ(s.error, EIO);
  CHECK(pca.health().state == HealthState::kFailed);
}

TEST(bit_flips_never_crash_and_recover) {
  Rig r;
  CHECK(r.pca.init(50.0));
  r.bus.set_faults(kAddr, {.bit_flip_rate = 0.05, .seed = 7});
  unsigned ok = 0;
  for (int i = 0; i < 300; ++i) ok += static_cast<bool>(r.pca.set_pulse_ns(i % 16, 1'000'000 + 1000u * unsigned(i)));
  CHECK(ok > 0);  // writes are not corrupted (flips hit reads), so most pass
  r.bus.clear_faults(kAddr);
  for (unsigned i = 0; i <= drivers::Health::kReprobeEvery; ++i) (void)r.pca.set_pulse_ns(5, 1'500'000);
  CHECK(r.pca.set_pulse_ns(5, 1'500'000));
  CHECK(std::fabs(r.chip->pulse_ns(5) - 1.5e6) <= r.count_ns());
  CHECK(!r.chip->sleeping());
}

TEST(channels_share_the_chip) {
  Rig r;
  drivers::Pca9685Channel left(r.pca, 0), right(r.pca, 1), other(r.pca, 2), same(r.pca, 3);
  CHECK_EQ(left.name(), std::string("pca9685@0x40/ch0"));
  CHECK_EQ(left.set_pulse(1'000'000).error, EINVAL);  // before open
  CHECK(left.open(20'000'000));
  CHECK(r.pca.initialized());
  CHECK_EQ(r.chip->prescale(), 121);
  const uint64_t before = r.bus.transactions();
  CHECK(right.open(20'000'000));  // same period: the chip is not initialised again
  CHECK_EQ(r.bus.transactions() - before, 1u);  // only its set_off
  const hw::PwmStatus s = other.open(10'000'000);  // 100 Hz on a 50 Hz chip
  CHECK_EQ(s.error, EINVAL);
  CHECK(contains(s.what, "one frequency per chip"));
  CHECK(same.open(20'000'100));  // a period that gives the same prescale is fine
  // pulse remembered while disabled, written on enable
  CHECK(left.set_pulse(1'500'000));
  CHECK_EQ(r.chip->pulse_ns(0), 0.0);
  CHECK(left.enable(true));
  CHECK(left.enabled());
  CHECK(std::fabs(r.chip->pulse_ns(0) - 1.5e6) <= r.count_ns());
  CHECK(left.set_pulse(1'700'000));
  CHECK(std::fabs(r.chip->pulse_ns(0) - 1.7e6) <= r.count_ns());
  CHECK_EQ(left.set_pulse(20'000'001).error, EINVAL);
  CHECK(right.set_pulse(1'200'000));
  CHECK(right.enable(true));
  CHECK(std::fabs(r.chip->pulse_ns(1) - 1.2e6) <= r.count_ns());
  CHECK(left.enable(false));
  CHECK_EQ(r.chip->pulse_ns(0), 0.0);
  CHECK(std::fabs(r.chip->pulse_ns(1) - 1.2e6) <= r.count_ns());
  // through the interface
  hw::PwmOutput& out = right;
  r.bus.set_faults(kAddr, {.nack_next = 3});
  CHECK_EQ(out.set_pulse(1'300'000).error, EREMOTEIO);
  CHECK(out.set_pulse(1'300'000));
  CHECK(std::fabs(r.chip->pulse_ns(1) - 1.3e6) <= r.count_ns());
}

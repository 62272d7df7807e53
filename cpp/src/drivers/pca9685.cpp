#include "ballu/drivers/pca9685.hpp"

#include <cerrno>
#include <chrono>
#include <cmath>
#include <algorithm>
#include <cstdio>
#include <thread>

#include "ballu/bus/clock.hpp"

namespace ballu::drivers {

namespace {

int errno_of(hw::I2cStatus s) noexcept {
  switch (s) {
    case hw::I2cStatus::kOk: return 0;
    case hw::I2cStatus::kNack: return EREMOTEIO;
    case hw::I2cStatus::kTimeout: return ETIMEDOUT;
    case hw::I2cStatus::kBusError: return EIO;
    case hw::I2cStatus::kInvalid: return EINVAL;
  }
  return EIO;
}

unsigned extra_of(const hw::TransferResult& r) noexcept { return r.attempts > 0 ? r.attempts - 1 : 0; }

}  // namespace

Pca9685::Pca9685(hw::I2cBus& bus, const Pca9685Config& cfg) : bus_(bus), cfg_(cfg) {}

int Pca9685::prescale_for(double oscillator_hz, double frequency_hz) noexcept {
  if (!(frequency_hz > 0) || !std::isfinite(frequency_hz) || !(oscillator_hz > 0)) return -1;
  const double p = std::round(oscillator_hz / (4096.0 * frequency_hz)) - 1;
  if (p < 3 || p > 255) return -1;
  return static_cast<int>(p);
}

unsigned Pca9685::counts_for(uint64_t pulse_ns, double period_ns) noexcept {
  if (!(period_ns > 0)) return 0;
  const double c = std::round(static_cast<double>(pulse_ns) * 4096.0 / period_ns);
  return c >= 4096 ? 4096u : static_cast<unsigned>(c);
}

double Pca9685::frequency_hz() const {
  return initialized_ ? cfg_.oscillator_hz / (4096.0 * (prescale_ + 1)) : 0.0;
}

double Pca9685::period_ns() const { return initialized_ ? 1e9 / frequency_hz() : 0.0; }

hw::PwmStatus Pca9685::error(int errnum, const std::string& what) const {
  char head[32];
  std::snprintf(head, sizeof head, "pca9685@0x%02x: ", cfg_.address);
  return {errnum, head + what};
}

void Pca9685::note_bad(const char* why, unsigned extra) noexcept {
  const bool was_failed = health_.state == HealthState::kFailed;
  health_.bad(why, extra);
  verify_ = true;
  if (!was_failed && health_.state == HealthState::kFailed) failed_calls_ = 0;  // probe on the next call
}

hw::PwmStatus Pca9685::fail(const hw::TransferResult& r, const char* op, uint8_t reg, int channel) {
  note_bad(r.status == hw::I2cStatus::kTimeout ? "pca9685: timeout" : "pca9685: i2c error", extra_of(r));
  char buf[96];
  if (channel >= 0) {
    std::snprintf(buf, sizeof buf, "%s LED%d (0x%02x): %s after %u attempts", op, channel, reg,
                  hw::to_string(r.status), r.attempts);
  } else {
    std::snprintf(buf, sizeof buf, "%s 0x%02x: %s after %u attempts", op, reg, hw::to_string(r.status),
                  r.attempts);
  }
  return error(errno_of(r.status), buf);
}

hw::PwmStatus Pca9685::init(double frequency_hz) {
  const int p = prescale_for(cfg_.oscillator_hz, frequency_hz);
  if (p < 0) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "init: %.3f Hz is outside what PRE_SCALE 3..255 can make", frequency_hz);
    return error(EINVAL, buf);
  }
  requested_hz_ = frequency_hz;
  prescale_ = static_cast<uint8_t>(p);
  return run_init();
}

hw::PwmStatus Pca9685::run_init() {
  const bool reprobe = initialized_;
  unsigned extra = 0;
  uint8_t mode1 = 0;
  hw::TransferResult r = hw::read_regs(bus_, cfg_.address, kMode1, {&mode1, 1}, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: read MODE1", kMode1);
  extra += extra_of(r);
  r = hw::write_reg8(bus_, cfg_.address, kMode1, kSleep | kAi | kAllCall, cfg_.retry);  // RESTART 0: no effect
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: write MODE1 (sleep)", kMode1);
  extra += extra_of(r);
  r = hw::write_reg8(bus_, cfg_.address, kMode2, kOutDrv, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: write MODE2", kMode2);
  extra += extra_of(r);
  r = hw::write_reg8(bus_, cfg_.address, kPreScale, prescale_, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: write PRE_SCALE", kPreScale);
  extra += extra_of(r);
  uint8_t back = 0;
  r = hw::read_regs(bus_, cfg_.address, kPreScale, {&back, 1}, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: read PRE_SCALE", kPreScale);
  extra += extra_of(r);
  if (back != prescale_) {
    note_bad("pca9685: PRE_SCALE does not read back (not a PCA9685?)", extra);
    char buf[96];
    std::snprintf(buf, sizeof buf, "init: PRE_SCALE (0xfe) reads 0x%02x after writing 0x%02x", back, prescale_);
    return error(EIO, buf);
  }
  r = hw::write_reg8(bus_, cfg_.address, kMode1, kAi | kAllCall, cfg_.retry);  // wake
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: write MODE1 (wake)", kMode1);
  extra += extra_of(r);
  std::this_thread::sleep_for(std::chrono::nanoseconds(kOscillatorWaitNs));  // the oscillator settles
  r = hw::write_reg8(bus_, cfg_.address, kMode1, kRestart | kAi | kAllCall, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "init: write MODE1 (restart)", kMode1);
  extra += extra_of(r);
  if (reprobe && health_.state != HealthState::kOk) ++health_.reinits;
  health_.good(bus::monotonic_ns(), extra);
  initialized_ = true;
  verify_ = false;
  failed_calls_ = 0;
  return {};
}

hw::PwmStatus Pca9685::before_write() {
  if (requested_hz_ == 0.0) return error(EINVAL, "not initialised (init or open first)");
  if (health_.state == HealthState::kFailed) {
    const bool due = failed_calls_ % Health::kReprobeEvery == 0;
    ++failed_calls_;
    if (!due) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "failed (%s); re-probe in %u calls", health_.last_error,
                    Health::kReprobeEvery - (failed_calls_ - 1) % Health::kReprobeEvery);
      return error(EIO, buf);
    }
    return run_init();
  }
  if (!verify_) return {};
  // a write failed since the last good one: is the chip still awake and at our frequency?
  uint8_t mode1 = 0, pre = 0;
  hw::TransferResult r = hw::read_regs(bus_, cfg_.address, kMode1, {&mode1, 1}, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "verify: read MODE1", kMode1);
  r = hw::read_regs(bus_, cfg_.address, kPreScale, {&pre, 1}, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, "verify: read PRE_SCALE", kPreScale);
  if ((mode1 & kSleep) || !(mode1 & kAi) || pre != prescale_) return run_init();  // reset chip: again
  verify_ = false;
  return {};
}

hw::PwmStatus Pca9685::write_led(int channel, const uint8_t bytes[4], const char* op) {
  if (channel < 0 || channel >= kChannels) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%s: no channel %d (0..15)", op, channel);
    return error(EINVAL, buf);
  }
  if (hw::PwmStatus s = before_write(); !s) return s;
  const uint8_t reg = static_cast<uint8_t>(kLed0 + 4 * channel);
  const hw::TransferResult r = hw::write_reg(bus_, cfg_.address, reg, {bytes, 4}, cfg_.retry);
  if (r.status != hw::I2cStatus::kOk) return fail(r, op, reg, channel);
  health_.good(bus::monotonic_ns(), extra_of(r));
  return {};
}

hw::PwmStatus Pca9685::set_pulse_ns(int channel, uint64_t pulse_ns) {
  if (channel < 0 || channel >= kChannels) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "set pulse: no channel %d (0..15)", channel);
    return error(EINVAL, buf);
  }
  if (initialized_) {
    const double period = period_ns();
    const double limit = std::max(period, 1e9 / requested_hz_);
    if (static_cast<double>(pulse_ns) > limit + 0.5) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "set pulse LED%d: %llu ns > period %.0f ns", channel,
                    static_cast<unsigned long long>(pulse_ns), limit);
      return error(EINVAL, buf);
    }
    const unsigned c = counts_for(pulse_ns, period);
    uint8_t b[4] = {0, 0, 0, 0};
    if (c >= 4096) {
      b[1] = kFullBit;  // full on
    } else if (c == 0) {
      b[3] = kFullBit;  // full off
    } else {
      b[2] = static_cast<uint8_t>(c & 0xFF);
      b[3] = static_cast<uint8_t>(c >> 8);
    }
    return write_led(channel, b, "set pulse");
  }
  // an init failed (the chip is failed): the failed-chip rule re-probes, then the pulse is written
  if (hw::PwmStatus st = before_write(); !st) return st;
  if (!initialized_) return error(EIO, "set pulse: not initialised");
  return set_pulse_ns(channel, pulse_ns);
}

hw::PwmStatus Pca9685::set_off(int channel) {
  const uint8_t b[4] = {0, 0, 0, kFullBit};
  return write_led(channel, b, "set off");
}

// ---- Pca9685Channel ----

Pca9685Channel::Pca9685Channel(Pca9685& chip, int channel) : chip_(chip), channel_(channel) {}

std::string Pca9685Channel::name() const {
  char buf[32];
  std::snprintf(buf, sizeof buf, "pca9685@0x%02x/ch%d", chip_.address(), channel_);
  return buf;
}

hw::PwmStatus Pca9685Channel::open(uint64_t period_ns) {
  if (channel_ < 0 || channel_ >= Pca9685::kChannels) return {EINVAL, name() + ": no such channel (0..15)"};
  if (period_ns == 0) return {EINVAL, name() + ": open: period 0"};
  const double f = 1e9 / static_cast<double>(period_ns);
  if (chip_.initialized()) {
    if (Pca9685::prescale_for(chip_.oscillator_hz(), f) != chip_.prescale()) {
      char buf[128];
      std::snprintf(buf, sizeof buf, ": open: period %llu ns, but the chip runs at %.3f Hz (one frequency per chip)",
                    static_cast<unsigned long long>(period_ns), chip_.frequency_hz());
      return {EINVAL, name() + buf};
    }
  } else if (hw::PwmStatus s = chip_.init(f); !s) {
    return s;
  }
  period_ns_ = period_ns;
  enabled_ = false;
  return chip_.set_off(channel_);
}

hw::PwmStatus Pca9685Channel::set_pulse(uint64_t pulse_ns) {
  if (period_ns_ == 0) return {EINVAL, name() + ": set_pulse before open"};
  if (pulse_ns > period_ns_) return {EINVAL, name() + ": pulse longer than the period"};
  pulse_ns_ = pulse_ns;
  return enabled_ ? chip_.set_pulse_ns(channel_, pulse_ns) : hw::PwmStatus{};
}

hw::PwmStatus Pca9685Channel::enable(bool on) {
  if (period_ns_ == 0) return {EINVAL, name() + ": enable before open"};
  hw::PwmStatus s = on ? chip_.set_pulse_ns(channel_, pulse_ns_) : chip_.set_off(channel_);
  if (s) enabled_ = on;
  return s;
}

}  // namespace ballu::drivers

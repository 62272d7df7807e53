#include "ballu/emulated/pca9685.hpp"

namespace ballu::emulated {

namespace {
// Register index of byte `k` (0..3: ON_L, ON_H, OFF_L, OFF_H) of channel `n`.
constexpr size_t led(int n, int k) noexcept { return static_cast<size_t>(Pca9685::kLed0 + 4 * n + k); }
}  // namespace

Pca9685::Pca9685(double oscillator_hz) : osc_hz_(oscillator_hz) { reset(); }

void Pca9685::reset() noexcept {
  regs_.fill(0);
  regs_[kMode1] = kSleep | kAllCall;  // 0x11
  regs_[kMode2] = 0x04;               // OUTDRV
  regs_[0x02] = 0xE2;
  regs_[0x03] = 0xE4;
  regs_[0x04] = 0xE8;
  regs_[0x05] = 0xE0;
  for (int n = 0; n < kChannels; ++n) regs_[led(n, 3)] = kFullBit;  // full off
  regs_[kPreScale] = 0x1E;
  restart_pending_ = false;
  stopped_ = false;
  awake_at_ns_ = 0;
  ptr_ = 0;
  have_ptr_ = false;
}

double Pca9685::frequency_hz() const noexcept { return osc_hz_ / (4096.0 * (regs_[kPreScale] + 1)); }

bool Pca9685::any_running() const noexcept {
  for (int n = 0; n < kChannels; ++n) {
    if ((regs_[led(n, 3)] & kFullBit) == 0) return true;
  }
  return false;
}

double Pca9685::pulse_ns(int channel) const noexcept {
  if (channel < 0 || channel >= kChannels || sleeping() || stopped_) return 0.0;
  const uint8_t* r = &regs_[led(channel, 0)];
  if (r[3] & kFullBit) return 0.0;
  if (r[1] & kFullBit) return period_ns();
  const unsigned on = unsigned(r[1] & 0x0F) << 8 | r[0];
  const unsigned off = unsigned(r[3] & 0x0F) << 8 | r[2];
  const unsigned high = (off + 4096 - on) % 4096;
  return high * period_ns() / 4096.0;
}

void Pca9685::store(uint8_t r, uint8_t v) noexcept {
  ++writes_;
  if (r == kMode1) {
    const bool was_sleeping = sleeping();
    const bool sleep = (v & kSleep) != 0;
    if (!was_sleeping && sleep && any_running() && !stopped_) restart_pending_ = true;  // PWM was running
    if (was_sleeping && !sleep) {
      awake_at_ns_ = now_ns_ + kOscillatorSettleNs;
      stopped_ = restart_pending_;  // channels held until RESTART
    }
    if ((v & kRestart) && restart_pending_ && !sleep) {
      if (now_ns_ < awake_at_ns_) ++early_restarts_;
      restart_pending_ = false;
      stopped_ = false;
    } else if ((v & kRestart) && !sleep && now_ns_ < awake_at_ns_) {
      ++early_restarts_;  // a restart before the oscillator settled, even with nothing to restart
    }
    regs_[kMode1] = static_cast<uint8_t>((v & 0x7F) | (restart_pending_ ? kRestart : 0));
  } else if (r == kPreScale) {
    if (sleeping()) regs_[kPreScale] = v < 3 ? 3 : v;
  } else if (r >= kAllLed && r <= kAllLed + 3) {
    for (int n = 0; n < kChannels; ++n) regs_[led(n, r - kAllLed)] = v;
  } else if (r == 0xFF) {
    // TestMode: the datasheet says not to write it; ignored
  } else if (r < kLed0 + 4 * kChannels) {
    regs_[r] = v;
  }  // 0x46–0xF9 reserved: ignored
}

void Pca9685::start(bool read, int64_t now_ns) noexcept {
  now_ns_ = now_ns;
  if (!read) have_ptr_ = false;
}

bool Pca9685::write_byte(uint8_t byte) noexcept {
  if (!have_ptr_) {
    ptr_ = byte;
    have_ptr_ = true;
    return true;
  }
  store(ptr_, byte);
  advance();
  return true;
}

uint8_t Pca9685::read_byte() noexcept {
  const uint8_t r = ptr_;
  advance();
  if (r >= kAllLed && r <= kAllLed + 3) return 0;
  return regs_[r];
}

}  // namespace ballu::emulated

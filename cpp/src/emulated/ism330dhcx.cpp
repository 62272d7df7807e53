#include "ballu/emulated/ism330dhcx.hpp"

#include <cmath>
#include <cstring>
#include <numbers>

namespace ballu::emulated {

namespace {

int16_t saturate16(double lsb) noexcept {
  if (std::isnan(lsb)) return 0;
  const double r = std::round(lsb);
  if (r >= 32767.0) return 32767;
  if (r <= -32768.0) return -32768;
  return static_cast<int16_t>(r);
}

void put16(uint8_t* p, int16_t v) noexcept {
  const auto u = static_cast<uint16_t>(v);
  p[0] = static_cast<uint8_t>(u & 0xFF);
  p[1] = static_cast<uint8_t>(u >> 8);
}

}  // namespace

double Ism330dhcx::odr_from_code(unsigned code) noexcept {
  static constexpr double kOdr[11] = {0, 12.5, 26, 52, 104, 208, 416, 833, 1666, 3332, 6667};
  return code <= 10 ? kOdr[code] : 0.0;
}

double Ism330dhcx::accel_mg_per_lsb(unsigned fs_xl_bits) noexcept {
  static constexpr double kSens[4] = {0.061, 0.488, 0.122, 0.244};  // ±2, ±16, ±4, ±8 g
  return kSens[fs_xl_bits & 3];
}

double Ism330dhcx::gyro_mdps_per_lsb(unsigned fs_g_bits) noexcept {
  if (fs_g_bits & 0x1) return 140.0;   // FS_4000
  if (fs_g_bits & 0x2) return 4.375;   // FS_125
  static constexpr double kSens[4] = {8.75, 17.5, 35.0, 70.0};  // FS_G [3:2]: 250, 500, 1000, 2000 dps
  return kSens[(fs_g_bits >> 2) & 3];
}

Ism330dhcx::Ism330dhcx() { reset_registers(); }

void Ism330dhcx::reset_registers() noexcept {
  std::memset(regs_, 0, sizeof regs_);
  std::memset(latched_, 0, sizeof latched_);
  std::memset(held_, 0, sizeof held_);
  regs_[kPinCtrl] = 0x3F;   // unverified
  regs_[kWhoAmI] = kWhoAmIValue;
  regs_[kCtrl3C] = kIfInc;
  regs_[kCtrl9Xl] = 0xE0;   // unverified
  xl_ = {};
  g_ = {};
}

double Ism330dhcx::odr_hz() const noexcept { return odr_from_code(regs_[kCtrl1Xl] >> 4); }
double Ism330dhcx::gyro_odr_hz() const noexcept { return odr_from_code(regs_[kCtrl2G] >> 4); }

bool Ism330dhcx::writable(uint8_t reg) noexcept {
  // FUNC_CFG_ACCESS, PIN_CTRL, FIFO_CTRL1..4, COUNTER_BDR_REG1..2, INT1/2_CTRL, CTRL1_XL..CTRL10_C,
  // TAP/wake-up/free-fall configuration, INTERNAL_FREQ (no), X/Y/Z_OFS_USR. Unverified in detail.
  return reg == 0x01 || reg == 0x02 || (reg >= 0x07 && reg <= 0x0E) || (reg >= 0x10 && reg <= 0x19) ||
         (reg >= 0x56 && reg <= 0x5F) || (reg >= 0x73 && reg <= 0x75);
}

void Ism330dhcx::latch_accel() noexcept {
  const double sens_g = accel_mg_per_lsb((regs_[kCtrl1Xl] >> 2) & 3) * 1e-3;
  for (int i = 0; i < 3; ++i) put16(&latched_[8 + 2 * i], saturate16(accel_[i] / kG / sens_g));
}

void Ism330dhcx::latch_gyro() noexcept {
  const double sens_dps = gyro_mdps_per_lsb(regs_[kCtrl2G] & 0x0F) * 1e-3;
  for (int i = 0; i < 3; ++i) {
    put16(&latched_[2 + 2 * i], saturate16(gyro_[i] * 180.0 / std::numbers::pi / sens_dps));
  }
}

void Ism330dhcx::latch_temp() noexcept { put16(&latched_[0], saturate16((temp_c_ - 25.0) * 256.0)); }

void Ism330dhcx::publish() noexcept {
  const bool bdu = (regs_[kCtrl3C] & kBdu) != 0;
  for (int pair = 0; pair < 7; ++pair) {
    if (bdu && held_[pair]) continue;
    regs_[kOutTempL + 2 * pair] = latched_[2 * pair];
    regs_[kOutTempL + 2 * pair + 1] = latched_[2 * pair + 1];
  }
}

void Ism330dhcx::advance(int64_t now_ns) noexcept {
  if (reset_until_ >= 0 && now_ns >= reset_until_) {
    reset_until_ = -1;
    regs_[kCtrl3C] &= static_cast<uint8_t>(~kSwReset);
  }
  // Boundaries passed since the last look: one sample each; only the newest is visible, so latch once.
  auto due = [now_ns](Stream& s, double odr) {
    if (odr <= 0 || now_ns <= s.epoch_ns) return false;
    const double period_ns = 1e9 / odr;
    const auto index = static_cast<int64_t>(std::floor(static_cast<double>(now_ns - s.epoch_ns) / period_ns));
    if (index <= s.last_index) return false;
    s.last_index = index;
    return true;
  };
  const double xl_odr = odr_hz();
  const double g_odr = gyro_odr_hz();
  bool any = false;
  if (due(xl_, xl_odr)) {
    latch_accel();
    latch_temp();
    regs_[kStatusReg] |= kXlda | kTda;
    any = true;
  }
  if (due(g_, g_odr)) {
    latch_gyro();
    if (xl_odr <= 0) {
      latch_temp();
      regs_[kStatusReg] |= kTda;
    }
    regs_[kStatusReg] |= kGda;
    any = true;
  }
  if (any) {
    ++samples_;
    publish();
  }
}

void Ism330dhcx::set_physical(const double accel_m_per_s2[3], const double gyro_rad_per_s[3],
                              double temp_c) noexcept {
  for (int i = 0; i < 3; ++i) {
    accel_[i] = accel_m_per_s2[i];
    gyro_[i] = gyro_rad_per_s[i];
  }
  temp_c_ = temp_c;
}

void Ism330dhcx::set_physical(const double accel_m_per_s2[3], const double gyro_rad_per_s[3], double temp_c,
                              int64_t now_ns) noexcept {
  if (now_ns > 0) advance(now_ns - 1);  // boundaries strictly before now take the previous values
  set_physical(accel_m_per_s2, gyro_rad_per_s, temp_c);
}

void Ism330dhcx::start(bool read, int64_t now_ns) noexcept {
  now_ = now_ns;
  advance(now_ns);
  want_ptr_ = !read;
}

void Ism330dhcx::stop() noexcept { want_ptr_ = false; }

void Ism330dhcx::write_register(uint8_t reg, uint8_t value) noexcept {
  if (reset_until_ >= 0) return;  // the chip is resetting: ignored
  if (reg >= sizeof regs_ || !writable(reg)) return;
  if (reg == kCtrl3C) {
    if (value & kSwReset) {
      reset_registers();
      regs_[kCtrl3C] = kIfInc | kSwReset;
      regs_[kStatusReg] = 0;
      reset_until_ = now_ + reset_ns_;
      ++resets_;
      if (reset_ns_ <= 0) advance(now_);
      return;
    }
    const bool bdu_off = (value & kBdu) == 0;
    regs_[kCtrl3C] = static_cast<uint8_t>(value & ~kBoot);  // BOOT: accepted, clears at once (not modelled)
    if (bdu_off) {
      std::memset(held_, 0, sizeof held_);
      publish();
    }
    return;
  }
  if (reg == kCtrl1Xl || reg == kCtrl2G) {
    const bool odr_changed = (regs_[reg] >> 4) != (value >> 4);
    regs_[reg] = value;
    Stream& s = reg == kCtrl1Xl ? xl_ : g_;
    if (odr_changed) s = {now_, 0};
    if ((value >> 4) == 0 || odr_from_code(value >> 4) <= 0) {
      regs_[kStatusReg] &= static_cast<uint8_t>(reg == kCtrl1Xl ? ~kXlda : ~kGda);
      if (odr_hz() <= 0 && gyro_odr_hz() <= 0) regs_[kStatusReg] &= static_cast<uint8_t>(~kTda);
    }
    return;
  }
  regs_[reg] = value;
}

bool Ism330dhcx::write_byte(uint8_t byte) noexcept {
  if (want_ptr_) {
    ptr_ = byte;
    want_ptr_ = false;
    return true;
  }
  write_register(ptr_, byte);
  if (regs_[kCtrl3C] & kIfInc) ++ptr_;
  return true;  // the chip ACKs every byte, read-only registers included
}

uint8_t Ism330dhcx::read_byte() noexcept {
  const uint8_t reg = ptr_;
  uint8_t value = reg < sizeof regs_ ? regs_[reg] : 0;
  if (reg >= kOutTempL && reg <= kOutTempL + 13) {
    const int pair = (reg - kOutTempL) / 2;
    const bool high = ((reg - kOutTempL) & 1) != 0;
    if (!high) {
      if (regs_[kCtrl3C] & kBdu) held_[pair] = true;
    } else {
      const uint8_t da = pair == 0 ? kTda : pair <= 3 ? kGda : kXlda;
      regs_[kStatusReg] &= static_cast<uint8_t>(~da);
      if (held_[pair]) {
        held_[pair] = false;
        regs_[reg - 1] = latched_[2 * pair];  // the newest sample now shows
        regs_[reg] = latched_[2 * pair + 1];
      }
    }
  }
  if (regs_[kCtrl3C] & kIfInc) ++ptr_;
  return value;
}

}  // namespace ballu::emulated

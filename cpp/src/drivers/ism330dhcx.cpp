#include "ballu/drivers/ism330dhcx.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <thread>

#include "ballu/bus/clock.hpp"

namespace ballu::drivers {

namespace {

constexpr uint8_t kRegWhoAmI = 0x0F;
constexpr uint8_t kRegCtrl1Xl = 0x10;
constexpr uint8_t kRegCtrl3C = 0x12;
constexpr uint8_t kRegStatus = 0x1E;
constexpr uint8_t kRegOutTempL = 0x20;
constexpr uint8_t kBdu = 0x40, kIfInc = 0x04, kSwReset = 0x01;
constexpr uint8_t kXlda = 0x01, kGda = 0x02;
constexpr double kG = 9.80665;

constexpr double kOdrs[10] = {12.5, 26, 52, 104, 208, 416, 833, 1666, 3332, 6667};  // codes 1..10

int odr_code(double hz) {
  for (int i = 0; i < 10; ++i) {
    if (std::fabs(hz - kOdrs[i]) < 1e-9) return i + 1;
  }
  return -1;
}

struct AccelFs { int g; uint8_t bits; double mg_per_lsb; };
constexpr AccelFs kAccelFs[] = {{2, 0, 0.061}, {4, 2, 0.122}, {8, 3, 0.244}, {16, 1, 0.488}};
struct GyroFs { int dps; uint8_t bits; double mdps_per_lsb; };
constexpr GyroFs kGyroFs[] = {{125, 0x2, 4.375}, {250, 0x0, 8.75},  {500, 0x4, 17.5},
                              {1000, 0x8, 35.0}, {2000, 0xC, 70.0}, {4000, 0x1, 140.0}};

const AccelFs* find_accel(int g) {
  for (const auto& f : kAccelFs) {
    if (f.g == g) return &f;
  }
  return nullptr;
}
const GyroFs* find_gyro(int dps) {
  for (const auto& f : kGyroFs) {
    if (f.dps == dps) return &f;
  }
  return nullptr;
}

std::string hex(unsigned v) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%02X", v);
  return buf;
}

int16_t le16(const uint8_t* p) noexcept { return static_cast<int16_t>(static_cast<uint16_t>(p[0] | (p[1] << 8))); }

}  // namespace

std::string Ism330dhcx::check(const ImuConfig& cfg) {
  if (cfg.address != 0x6A && cfg.address != 0x6B) {
    return "address " + hex(cfg.address) + " is not an ISM330DHCX address (0x6A or 0x6B)";
  }
  if (odr_code(cfg.odr_hz) < 0) {
    return "odr_hz " + std::to_string(cfg.odr_hz) +
           " is not an ISM330DHCX rate (12.5, 26, 52, 104, 208, 416, 833, 1666, 3332, 6667)";
  }
  if (!find_accel(cfg.accel_full_scale_g)) {
    return "accel_full_scale_g " + std::to_string(cfg.accel_full_scale_g) + " is not one of 2, 4, 8, 16";
  }
  if (!find_gyro(cfg.gyro_full_scale_dps)) {
    return "gyro_full_scale_dps " + std::to_string(cfg.gyro_full_scale_dps) +
           " is not one of 125, 250, 500, 1000, 2000, 4000";
  }
  if (cfg.retry.attempts < 1) return "retry.attempts must be at least 1";
  return "";
}

Ism330dhcx::Ism330dhcx(hw::I2cBus& bus, const ImuConfig& cfg) : bus_(bus), cfg_(cfg), config_error_(check(cfg)) {
  health_.state = HealthState::kFailed;
  if (!config_error_.empty()) {
    health_.last_error = "invalid config (see config_error())";
    return;
  }
  const auto code = static_cast<uint8_t>(odr_code(cfg.odr_hz));
  const AccelFs* a = find_accel(cfg.accel_full_scale_g);
  const GyroFs* g = find_gyro(cfg.gyro_full_scale_dps);
  ctrl1_xl_ = static_cast<uint8_t>((code << 4) | (a->bits << 2));
  ctrl2_g_ = static_cast<uint8_t>((code << 4) | g->bits);
  accel_scale_ = a->mg_per_lsb * 1e-3 * kG;
  gyro_scale_ = g->mdps_per_lsb * 1e-3 * std::numbers::pi / 180.0;
  stale_ns_ = static_cast<int64_t>(kStaleAfterPeriods * 1e9 / cfg.odr_hz);
  if (stale_ns_ < kStaleMinNs) stale_ns_ = kStaleMinNs;
}

bool Ism330dhcx::io(const hw::TransferResult& r, unsigned& extra_attempts) noexcept {
  if (r.attempts > 1) extra_attempts += r.attempts - 1;
  if (r.status != hw::I2cStatus::kOk) last_io_ = r.status;
  return r.status == hw::I2cStatus::kOk;
}

const char* Ism330dhcx::probe(unsigned& extra) {
  const uint8_t a = cfg_.address;
  uint8_t id = 0;
  if (!io(hw::read_regs(bus_, a, kRegWhoAmI, {&id, 1}, cfg_.retry), extra)) return "WHO_AM_I read failed (i2c)";
  if (id != kWhoAmIValue) return "WHO_AM_I is not 0x6B (another chip at this address, or a stuck bus)";
  if (!io(hw::write_reg8(bus_, a, kRegCtrl3C, kSwReset | kIfInc, cfg_.retry), extra)) {
    return "SW_RESET write failed (i2c)";
  }
  const int64_t deadline = bus::monotonic_ns() + kResetPollNs;
  for (;;) {
    uint8_t c3 = kSwReset;
    if (io(hw::read_regs(bus_, a, kRegCtrl3C, {&c3, 1}, cfg_.retry), extra) && (c3 & kSwReset) == 0) break;
    if (bus::monotonic_ns() >= deadline) return "SW_RESET did not clear within 10 ms";
    std::this_thread::sleep_for(std::chrono::microseconds(20));
  }
  if (!io(hw::write_reg8(bus_, a, kRegCtrl3C, kBdu | kIfInc, cfg_.retry), extra)) return "CTRL3_C write failed (i2c)";
  const uint8_t ctrl[2] = {ctrl1_xl_, ctrl2_g_};
  if (!io(hw::write_reg(bus_, a, kRegCtrl1Xl, ctrl, cfg_.retry), extra)) return "CTRL1_XL/CTRL2_G write failed (i2c)";
  uint8_t back[3] = {};
  if (!io(hw::read_regs(bus_, a, kRegCtrl1Xl, back, cfg_.retry), extra)) return "CTRL read-back failed (i2c)";
  if (back[0] != ctrl1_xl_ || back[1] != ctrl2_g_ || back[2] != (kBdu | kIfInc)) {
    return "CTRL1_XL/CTRL2_G/CTRL3_C read back differ from what was written";
  }
  return nullptr;
}

bool Ism330dhcx::init(int64_t now_ns) {
  if (!config_error_.empty()) {
    health_.state = HealthState::kFailed;
    health_.last_error = "invalid config (see config_error())";
    return false;
  }
  unsigned extra = 0;
  const char* why = probe(extra);
  if (!reprobe_.after_init(health_, why, extra)) return false;
  last_data_ns_ = now_ns;
  return true;
}

void Ism330dhcx::fail(const char* why, unsigned extra_attempts) noexcept { reprobe_.on_error(health_, why, extra_attempts); }

ReadResult Ism330dhcx::failed_read(int64_t now_ns) {
  if (!reprobe_.due()) return ReadResult::kError;
  unsigned extra = 0;
  const char* why = config_error_.empty() ? probe(extra) : "invalid config (see config_error())";
  if (!reprobe_.after_reprobe(health_, why, extra)) return ReadResult::kError;
  last_data_ns_ = now_ns;
  return ReadResult::kNotReady;  // just configured: the first sample comes one ODR period later
}

ReadResult Ism330dhcx::read(int64_t now_ns, ImuSample& out) {
  if (health_.state == HealthState::kFailed) return failed_read(now_ns);
  const uint8_t a = cfg_.address;
  unsigned extra = 0;
  uint8_t status = 0;
  if (!io(hw::read_regs(bus_, a, kRegStatus, {&status, 1}, cfg_.retry), extra)) {
    fail("STATUS_REG read failed (i2c)", extra);
    return ReadResult::kError;
  }
  if (status & 0xF8) {
    fail("STATUS_REG reserved bits set (corrupt read or stuck bus)", extra);
    return ReadResult::kError;
  }
  if ((status & (kXlda | kGda)) == 0) {
    if (now_ns - last_data_ns_ > stale_ns_) {
      fail("no new data for 10 ODR periods (chip reset or stopped?)", extra);
      if (health_.state != HealthState::kFailed) {  // failed: the next read re-probes anyway
        unsigned extra2 = 0;
        const char* why = probe(extra2);
        health_.retries += extra2;
        if (why) {
          health_.last_error = why;
        } else {
          ++health_.reinits;
          last_data_ns_ = now_ns;
        }
      }
      return ReadResult::kError;
    }
    ++health_.reads;
    health_.retries += extra;
    return ReadResult::kNotReady;
  }
  uint8_t b[kAccelRegsBurst];
  if (!io(hw::read_regs(bus_, a, kRegOutTempL, b, cfg_.retry), extra)) {
    fail("output burst read failed (i2c)", extra);
    return ReadResult::kError;
  }
  bool all_ff = true;
  for (uint8_t v : b) all_ff = all_ff && v == 0xFF;
  if (all_ff) {
    fail("all 14 output bytes 0xFF (SDA stuck high?)", extra);
    return ReadResult::kError;
  }
  out.t_ns = now_ns;
  out.status = status;
  out.temp_c = static_cast<float>(le16(&b[0]) / 256.0 + 25.0);
  for (int i = 0; i < 3; ++i) {
    out.gyro_rad_per_s[i] = static_cast<float>(le16(&b[2 + 2 * i]) * gyro_scale_);
    out.accel_m_per_s2[i] = static_cast<float>(le16(&b[8 + 2 * i]) * accel_scale_);
  }
  health_.good(now_ns, extra);
  last_data_ns_ = now_ns;
  return ReadResult::kNew;
}

}  // namespace ballu::drivers

#include "ballu/drivers/vl53l0x.hpp"

#include <cmath>
#include <limits>

namespace ballu::drivers {

namespace {

constexpr uint8_t kRegSysrangeStart = 0x00;
constexpr uint8_t kRegInterruptClear = 0x0B;
constexpr uint8_t kRegInterruptStatus = 0x13;
constexpr uint8_t kRegRangeStatus = 0x14;
constexpr uint8_t kRegModelId = 0xC0;
constexpr uint8_t kRegBank = 0xFF;

}  // namespace

std::string Vl53l0x::check(const TofConfig& cfg) {
  if (cfg.address > 0x7F) return "address is not a 7-bit I2C address";
  if (cfg.timing_budget_us < 20000 || cfg.timing_budget_us > 2'000'000) {
    return "timing_budget_us " + std::to_string(cfg.timing_budget_us) + " is outside 20000..2000000";
  }
  if (!(cfg.timeout_factor >= 1.0 && cfg.timeout_factor <= 100.0)) return "timeout_factor must be in 1..100";
  if (cfg.retry.attempts < 1) return "retry.attempts must be at least 1";
  return "";
}

Vl53l0x::Vl53l0x(hw::I2cBus& bus, const TofConfig& cfg) : bus_(bus), cfg_(cfg), config_error_(check(cfg)) {
  health_.state = HealthState::kFailed;
  if (!config_error_.empty()) {
    health_.last_error = "invalid config (see config_error())";
    return;
  }
  timeout_ns_ = static_cast<int64_t>(cfg.timeout_factor * cfg.timing_budget_us * 1000.0);
}

bool Vl53l0x::io(const hw::TransferResult& r, unsigned& extra_attempts) noexcept {
  if (r.attempts > 1) extra_attempts += r.attempts - 1;
  if (r.status != hw::I2cStatus::kOk) last_io_ = r.status;
  return r.status == hw::I2cStatus::kOk;
}

bool Vl53l0x::write_seq(const uint8_t (*pairs)[2], size_t n, unsigned& extra) noexcept {
  for (size_t i = 0; i < n; ++i) {
    if (!io(hw::write_reg8(bus_, cfg_.address, pairs[i][0], pairs[i][1], cfg_.retry), extra)) return false;
  }
  return true;
}

const char* Vl53l0x::probe(unsigned& extra) {
  const uint8_t a = cfg_.address;
  uint8_t id = 0;
  if (!io(hw::read_regs(bus_, a, kRegModelId, {&id, 1}, cfg_.retry), extra)) return "model ID read failed (i2c)";
  if (id != kModelIdValue) {
    // Perhaps ours, left in bank 1 by a sequence cut off half-way: back to bank 0 once and look again.
    if (!io(hw::write_reg8(bus_, a, kRegBank, 0x00, cfg_.retry), extra)) return "model ID read failed (i2c)";
    if (!io(hw::read_regs(bus_, a, kRegModelId, {&id, 1}, cfg_.retry), extra)) return "model ID read failed (i2c)";
    if (id != kModelIdValue) return "model ID is not 0xEE (another chip at this address, or a stuck bus)";
  }
  static constexpr uint8_t kEnter[][2] = {{0x88, 0x00}, {0x80, 0x01}, {kRegBank, 0x01}, {0x00, 0x00}};
  static constexpr uint8_t kLeave[][2] = {{0x00, 0x01}, {kRegBank, 0x00}, {0x80, 0x00}};
  if (!write_seq(kEnter, 4, extra)) return "stop variable sequence failed (i2c)";
  uint8_t stop = 0;
  if (!io(hw::read_regs(bus_, a, 0x91, {&stop, 1}, cfg_.retry), extra)) return "stop variable read failed (i2c)";
  if (!write_seq(kLeave, 3, extra)) return "stop variable sequence failed (i2c)";
  stop_variable_ = stop;
  const uint8_t start[][2] = {{kRegInterruptClear, 0x01}, {0x80, 0x01}, {kRegBank, 0x01}, {0x00, 0x00},
                              {0x91, stop_variable_},     {0x00, 0x01}, {kRegBank, 0x00}, {0x80, 0x00},
                              {kRegSysrangeStart, 0x02}};
  if (!write_seq(start, sizeof start / sizeof start[0], extra)) return "start continuous ranging failed (i2c)";
  return nullptr;
}

bool Vl53l0x::init(int64_t now_ns) {
  if (!config_error_.empty()) {
    health_.state = HealthState::kFailed;
    health_.last_error = "invalid config (see config_error())";
    return false;
  }
  unsigned extra = 0;
  const char* why = probe(extra);
  if (!reprobe_.after_init(health_, why, extra)) return false;
  last_result_ns_ = now_ns;
  return true;
}

void Vl53l0x::fail(const char* why, unsigned extra_attempts) noexcept { reprobe_.on_error(health_, why, extra_attempts); }

ReadResult Vl53l0x::failed_read(int64_t now_ns) {
  if (!reprobe_.due()) return ReadResult::kError;
  unsigned extra = 0;
  const char* why = config_error_.empty() ? probe(extra) : "invalid config (see config_error())";
  if (!reprobe_.after_reprobe(health_, why, extra)) return ReadResult::kError;
  last_result_ns_ = now_ns;
  return ReadResult::kNotReady;  // ranging again: the first result comes one budget later
}

ReadResult Vl53l0x::read(int64_t now_ns, TofSample& out) {
  if (health_.state == HealthState::kFailed) return failed_read(now_ns);
  const uint8_t a = cfg_.address;
  unsigned extra = 0;
  uint8_t irq = 0;
  if (!io(hw::read_regs(bus_, a, kRegInterruptStatus, {&irq, 1}, cfg_.retry), extra)) {
    fail("RESULT_INTERRUPT_STATUS read failed (i2c)", extra);
    return ReadResult::kError;
  }
  if ((irq & 0x07) == 0) {
    if (now_ns - last_result_ns_ > timeout_ns_) {
      fail("timeout: no range result within timeout_factor x timing budget", extra);
      if (health_.state != HealthState::kFailed) {  // restart ranging (a reset chip is idle)
        unsigned extra2 = 0;
        const char* why = probe(extra2);
        health_.retries += extra2;
        if (why) {
          health_.last_error = why;
        } else {
          ++health_.reinits;
        }
        last_result_ns_ = now_ns;  // a fresh timeout from here
      }
      return ReadResult::kError;
    }
    ++health_.reads;
    health_.retries += extra;
    return ReadResult::kNotReady;
  }
  uint8_t b[kResultBurst];
  if (!io(hw::read_regs(bus_, a, kRegRangeStatus, b, cfg_.retry), extra)) {
    fail("result read failed (i2c)", extra);
    return ReadResult::kError;
  }
  bool all_ff = true;
  for (uint8_t v : b) all_ff = all_ff && v == 0xFF;
  if (all_ff) {
    fail("all result bytes 0xFF (SDA stuck high?)", extra);
    return ReadResult::kError;
  }
  const auto status = static_cast<uint8_t>((b[0] & 0x78) >> 3);
  if (status > 14) {
    fail("undefined device status 15 (corrupt read?)", extra);
    return ReadResult::kError;
  }
  if (!io(hw::write_reg8(bus_, a, kRegInterruptClear, 0x01, cfg_.retry), extra)) {
    fail("interrupt clear failed (i2c)", extra);  // the result stays pending: read again next poll
    return ReadResult::kError;
  }
  const auto mm = static_cast<uint16_t>((b[10] << 8) | b[11]);
  out.t_ns = now_ns;
  out.range_status = status;
  out.range_m = status == kValidStatus && mm < kOutOfRangeMm ? static_cast<float>(mm / 1000.0)
                                                             : std::numeric_limits<float>::quiet_NaN();
  health_.good(now_ns, extra);
  last_result_ns_ = now_ns;
  return ReadResult::kNew;
}

}  // namespace ballu::drivers

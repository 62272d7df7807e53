#include "ballu/drivers/am4096.hpp"

#include <numbers>

namespace ballu::drivers {

Am4096::Am4096(hw::I2cBus& bus, const EncoderConfig& cfg) : bus_(bus), cfg_(cfg) {}

bool Am4096::decode(uint16_t w33, uint16_t w34, int64_t t_ns, EncoderSample& out) noexcept {
  const bool far = (w34 & kMagnetTooFar) != 0;
  const bool close = (w34 & kMagnetTooClose) != 0;
  if ((w33 & kMustBeZero) != 0 || (far && close)) return false;
  out.t_ns = t_ns;
  out.counts = static_cast<uint16_t>(w33 & 0x0FFF);
  // [-π, π): counts 2048..4095 are the negative half turn
  const int signed_counts = out.counts >= 2048 ? int(out.counts) - 4096 : int(out.counts);
  out.angle_rad = signed_counts * (2.0 * std::numbers::pi / 4096.0);
  out.srch = (w33 & kSrch) != 0;
  out.magnet_too_far = far;
  out.magnet_too_close = close;
  out.valid = !out.srch && !far && !close;
  return true;
}

namespace {
inline uint16_t be16(const uint8_t* b) noexcept { return static_cast<uint16_t>(b[0] << 8 | b[1]); }
}  // namespace

bool Am4096::probe(int64_t now_ns, EncoderSample* out) {
  uint8_t word = kWordFirstData;
  uint8_t b[8] = {};
  const hw::I2cMsg msgs[2] = {hw::I2cMsg::write({&word, 1}), hw::I2cMsg::read_into(b)};
  const hw::TransferResult r = hw::transfer_with_retry(bus_, cfg_.address, msgs, cfg_.retry);
  const unsigned extra = r.attempts > 0 ? r.attempts - 1 : 0;
  if (r.status != hw::I2cStatus::kOk) {
    health_.bad("am4096 probe: no answer at the address (words 32-35)", extra);
    return false;
  }
  EncoderSample s;
  const uint16_t w32 = be16(b), w33 = be16(b + 2), w34 = be16(b + 4);
  if ((w32 & kMustBeZero) != 0 || !decode(w33, w34, now_ns, s)) {
    health_.bad("am4096 probe: implausible data words (bits that must be zero are set)", extra);
    return false;
  }
  if (health_.state == HealthState::kFailed && ever_ok_) ++health_.reinits;  // a re-probe that passed
  ever_ok_ = true;
  health_.good(now_ns, extra);
  failed_polls_ = 0;
  if (out) *out = s;
  return true;
}

bool Am4096::init(int64_t now_ns) { return probe(now_ns, nullptr); }

ReadResult Am4096::read(int64_t now_ns, EncoderSample& out) {
  if (health_.state == HealthState::kFailed) {
    // the failed-chip rule: probe on the first read after failing, then every kReprobeEvery-th read
    const bool due = failed_polls_ % Health::kReprobeEvery == 0;
    ++failed_polls_;
    if (!due) return ReadResult::kError;
    return probe(now_ns, &out) ? ReadResult::kNew : ReadResult::kError;
  }
  uint8_t word = kWordAbsolute;
  uint8_t b[4] = {};
  const hw::I2cMsg msgs[2] = {hw::I2cMsg::write({&word, 1}), hw::I2cMsg::read_into(b)};
  const hw::TransferResult r = hw::transfer_with_retry(bus_, cfg_.address, msgs, cfg_.retry);
  const unsigned extra = r.attempts > 0 ? r.attempts - 1 : 0;
  if (r.status != hw::I2cStatus::kOk) {
    health_.bad(r.status == hw::I2cStatus::kTimeout ? "am4096 read: timeout" : "am4096 read: bus error or nack",
                extra);
    if (health_.state == HealthState::kFailed) failed_polls_ = 0;
    return ReadResult::kError;
  }
  if (!decode(be16(b), be16(b + 2), now_ns, out)) {
    health_.bad("am4096 read: implausible data (bits that must be zero are set)", extra);
    if (health_.state == HealthState::kFailed) failed_polls_ = 0;
    return ReadResult::kError;
  }
  health_.good(now_ns, extra);
  return ReadResult::kNew;
}

namespace {
std::array<Am4096, EncoderSet::kCount> make(hw::I2cBus& bus, const std::array<EncoderConfig, EncoderSet::kCount>& c) {
  return {Am4096(bus, c[0]), Am4096(bus, c[1]), Am4096(bus, c[2]), Am4096(bus, c[3])};
}
}  // namespace

EncoderSet::EncoderSet(hw::I2cBus& bus, const std::array<EncoderConfig, kCount>& cfgs) : encoders_(make(bus, cfgs)) {}

bool EncoderSet::init(int64_t now_ns) {
  bool all = true;
  for (auto& e : encoders_) all = e.init(now_ns) && all;
  return all;
}

ReadResult EncoderSet::read_all(int64_t now_ns, EncoderSample out[kCount]) {
  bool any_error = false, all_new = true;
  for (size_t i = 0; i < kCount; ++i) {
    results_[i] = encoders_[i].read(now_ns, out[i]);
    any_error = any_error || results_[i] == ReadResult::kError;
    all_new = all_new && results_[i] == ReadResult::kNew;
  }
  return any_error ? ReadResult::kError : all_new ? ReadResult::kNew : ReadResult::kNotReady;
}

}  // namespace ballu::drivers

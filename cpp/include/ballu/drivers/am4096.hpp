// The driver of the AM4096 12-bit magnetic encoder (one per BALLU3 joint, dissertation §2.2.8), and a set of
// four for the poller.
//
// What it relies on (shared/notes/hardware.md; emulated/am4096.hpp models it):
//   - 16-bit words, MSB first; a read is [word address], repeated start, 2 bytes per word, continuing with the
//     next word (auto-increment by word: unverified on the real chip).
//   - word 33: absolute position [11:0] (4096 counts = 360°), bit 15 SRCH (1 = position not valid);
//     word 34: bit 14 magnet too far, bit 13 magnet too close.
//   - words 0–31 are EEPROM: never written (a write NACKs the chip for 20 ms and wears the EEPROM) and never
//     read (EEPROM reads stretch the clock ≥ 20 µs, which the Raspberry Pi's controller mishandles). The
//     driver touches data words 32–35 only, in init as in the loop.
//
// Identity without EEPROM. The AM4096 has no ID register in its data words, and its address lives in EEPROM
// word 0, so `init` cannot read "who am I". It verifies instead that
//   1. a chip ACKs the configured address and the word address 32 (nothing else answers there on BALLU's bus);
//   2. the data words are plausible: bits [14:12] of words 32 and 33 are zero (the position is 12 bits), and
//      word 34 does not claim the magnet is both too far and too close. A bus stuck at 0xFF, another chip
//      at the address returning its registers, or a reading during an EEPROM write (0xFF) fails this check.
// The same plausibility check runs on every read: a sample that fails it is kError, not data. (Reading the
// RAM copy of the settings, word 48, whose bits [6:0] hold the address, would be a true identity check; it is
// not done because whether RAM reads also stretch the clock is unverified.) There is no CRC on the AM4096's
// I²C data, so a bit flip in the position bits [11:0] cannot be detected by the driver.
//
// One read is ONE transaction: write [33], repeated start, read 4 bytes (words 33 and 34), with the bounded
// retry of `EncoderConfig::retry`. A sample with SRCH or a magnet flag is kNew with valid = false: the chip
// answered and told us its position is not to be trusted, which is not a bus error.
//
// The failed-chip rule (drivers/driver.hpp): while health() is kFailed, `read` does not read; it re-probes
// (`init`) on the first read after the chip failed and then on every Health::kReprobeEvery-th read; a probe
// that passes makes the chip ok again and its data (words 32–35) is that read's sample.
//
// No allocation, no exception on the read path. Not thread-safe: one poller thread per driver.
#pragma once

#include <array>
#include <cstdint>

#include "ballu/drivers/driver.hpp"
#include "ballu/drivers/health.hpp"
#include "ballu/hw/i2c.hpp"

namespace ballu::drivers {

struct EncoderConfig {
  uint8_t address = 0x10;
  hw::RetryPolicy retry{};
};

struct EncoderSample {
  int64_t t_ns = 0;
  uint16_t counts = 0;      // absolute position, 0..4095
  double angle_rad = 0.0;   // counts·2π/4096 wrapped to [-π, π)
  bool valid = false;       // !srch && no magnet flag
  bool srch = false;
  bool magnet_too_far = false;
  bool magnet_too_close = false;
};

class Am4096 {
 public:
  static constexpr uint8_t kWordFirstData = 32;
  static constexpr uint8_t kWordAbsolute = 33;
  static constexpr uint16_t kSrch = 0x8000;
  static constexpr uint16_t kMustBeZero = 0x7000;    // words 32/33 bits [14:12]
  static constexpr uint16_t kMagnetTooFar = 0x4000;
  static constexpr uint16_t kMagnetTooClose = 0x2000;

  Am4096(hw::I2cBus& bus, const EncoderConfig& cfg);

  // Probe: read words 32–35 once and check them (see the identity note above). True: health ok.
  bool init(int64_t now_ns);
  // ONE transaction (write [33], read words 33 and 34) → `out` on kNew.
  ReadResult read(int64_t now_ns, EncoderSample& out);

  const Health& health() const noexcept { return health_; }
  uint8_t address() const noexcept { return cfg_.address; }

  // Decoding, exposed for tests: false if the words are implausible.
  static bool decode(uint16_t w33, uint16_t w34, int64_t t_ns, EncoderSample& out) noexcept;

 private:
  bool probe(int64_t now_ns, EncoderSample* out);

  hw::I2cBus& bus_;
  EncoderConfig cfg_;
  Health health_;
  unsigned failed_polls_ = 0;  // reads since the chip failed (re-probe cadence)
  bool ever_ok_ = false;       // a probe passed once: later passes are re-inits
};

// The four joint encoders of BALLU3, read one after the other (one transaction each) by the poller.
enum class Joint : uint8_t { kLeftHip = 0, kRightHip = 1, kLeftKnee = 2, kRightKnee = 3 };

class EncoderSet {
 public:
  static constexpr size_t kCount = 4;
  EncoderSet(hw::I2cBus& bus, const std::array<EncoderConfig, kCount>& cfgs);

  // Every encoder's init; true if all passed (those that did not are failed and re-probed by read_all).
  bool init(int64_t now_ns);
  // Read all four (each with its own retries and failed-chip rule); `out[i]` is written where result(i) is
  // kNew. Returns kNew if all four are kNew, kError if any is kError, else kNotReady.
  ReadResult read_all(int64_t now_ns, EncoderSample out[kCount]);
  ReadResult result(size_t i) const noexcept { return results_[i]; }

  Am4096& encoder(size_t i) noexcept { return encoders_[i]; }
  Am4096& encoder(Joint j) noexcept { return encoders_[static_cast<size_t>(j)]; }
  const Health& health(size_t i) const noexcept { return encoders_[i].health(); }

 private:
  std::array<Am4096, kCount> encoders_;
  std::array<ReadResult, kCount> results_{};
};

}  // namespace ballu::drivers

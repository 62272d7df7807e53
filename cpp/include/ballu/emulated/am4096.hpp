// A register-level model of the RLS AM4096 12-bit magnetic rotary encoder, one per BALLU3 joint (dissertation
// §2.2.8: a custom encoder board on each hip and knee, a magnet in the shaft), as its driver sees it on I²C.
//
// The chip speaks 16-bit words, MSB first (shared/notes/hardware.md):
//   write  S addr+W [word address] [MSB] [LSB] ([MSB] [LSB] ...) P
//   read   S addr+W [word address] Sr addr+R [MSB] [LSB] ([MSB] [LSB] ...) P
// Consecutive words continue at the next word address (auto-increment by word: unverified on the real chip;
// a driver that needs one transaction per sample relies on it for words 33→34 only).
//
// Memory (hardware.md; bit layouts beyond these are not modelled and read as zero):
//   words 0–31   EEPROM. Word 0 bits [6:0] hold the chip's I²C address (hardware.md: default 0x00).
//   words 32–35  data, read-only (writes are ACKed and ignored: unverified):
//                32 relative position [11:0], bit 15 SRCH (1 = searching: position not valid)
//                   — modelled equal to the absolute position (the zero-offset setting is not modelled)
//                33 absolute position [11:0], bit 15 SRCH; bits [14:12] read zero
//                34 bit 14 magnet too far, bit 13 magnet too close
//                35 tacho and other status: always zero here (not modelled)
//   words 48–55  RAM copy of the settings words 0–7, loaded from EEPROM at power-up. The address the chip
//                answers at is the RAM copy's (`address()`): writing EEPROM word 0 takes effect at the next
//                power-up (`power_up`), writing RAM word 48 at once (both unverified). The emulated bus does
//                not move the model: its owner attaches it at `address()`.
//   other words  read zero, writes ACKed and ignored (unverified; the real chip may NACK them).
//
// Two timing facts the driver must respect, modelled on the bus clock (the `now_ns` of every START):
//   - an EEPROM write (a complete word to words 0–31) makes the chip NACK its address for 20 ms while it
//     programs. The I2cDevice interface cannot NACK an address, so the model NACKs every byte written to it
//     (every AM4096 transaction begins with a word address, so the driver sees kNack) and reads 0xFF (the
//     released bus) during those 20 ms. `eeprom_writes()` counts them: a driver must never write EEPROM in
//     its loop (the EEPROM also wears out).
//   - reading EEPROM words stretches the clock ≥ 20 µs, which the Raspberry Pi's I²C controller mishandles
//     (hardware.md). `set_pi_clock_stretch_bug(true)` models what the Pi then reads: 0xFF bytes for every
//     EEPROM word. The driver must read only words 32–35 (`eeprom_reads()` counts EEPROM word reads).
//
// Physics in (under the bus lock: EmulatedI2c::with_device): `set_angle` (absolute shaft angle, any real
// value: counts = floor(wrap(angle)·4096/2π) mod 4096, wrap to [0, 2π)), `set_magnet`, `set_searching`, and
// `power_up(now, search_ns)` (SRCH is set for `search_ns` after power-up, as on the real chip while it
// finds the magnet's position; the duration is unverified).
#pragma once

#include <array>
#include <cstdint>

#include "ballu/hw/emulated_i2c.hpp"

namespace ballu::emulated {

class Am4096 : public hw::I2cDevice {
 public:
  static constexpr uint8_t kEepromWords = 32;         // words 0–31
  static constexpr uint8_t kWordRelative = 32;
  static constexpr uint8_t kWordAbsolute = 33;
  static constexpr uint8_t kWordMagnet = 34;
  static constexpr uint8_t kWordTacho = 35;
  static constexpr uint8_t kWordRamSettings = 48;     // words 48–55: RAM copy of words 0–7
  static constexpr uint16_t kSrch = 0x8000;           // bit 15 of words 32 and 33
  static constexpr uint16_t kMagnetTooFar = 0x4000;   // bit 14 of word 34
  static constexpr uint16_t kMagnetTooClose = 0x2000; // bit 13 of word 34
  static constexpr int64_t kEepromWriteNs = 20'000'000;  // 20 ms of NACK after an EEPROM write

  // A chip whose EEPROM word 0 holds `address` in bits [6:0] (the rest of the EEPROM zero), powered up.
  explicit Am4096(uint8_t address = 0x10);

  // The I²C address the chip answers at (RAM word 48 bits [6:0], loaded from EEPROM word 0).
  uint8_t address() const noexcept { return static_cast<uint8_t>(words_[kWordRamSettings] & 0x7F); }

  // Physics.
  void set_angle(double angle_rad) noexcept;
  void set_counts(uint16_t counts) noexcept { counts_ = counts & 0x0FFF; }
  uint16_t counts() const noexcept { return counts_; }
  void set_magnet(bool too_far, bool too_close) noexcept;
  void set_searching(bool srch) noexcept { srch_ = srch; }
  // Power-up at `now_ns`: RAM settings reloaded from EEPROM, SRCH set until now_ns + search_ns.
  void power_up(int64_t now_ns, int64_t search_ns = 0) noexcept;

  // Faults and observations.
  void set_pi_clock_stretch_bug(bool on) noexcept { pi_stretch_bug_ = on; }
  uint64_t eeprom_writes() const noexcept { return eeprom_writes_; }
  uint64_t eeprom_reads() const noexcept { return eeprom_reads_; }
  bool busy(int64_t now_ns) const noexcept { return now_ns < busy_until_ns_; }
  // A word as the chip would return it at `now_ns` (what the bus reads, before the Pi's stretch bug).
  uint16_t word(uint8_t address, int64_t now_ns) const noexcept;

  // I2cDevice
  void start(bool read, int64_t now_ns) noexcept override;
  bool write_byte(uint8_t byte) noexcept override;
  uint8_t read_byte() noexcept override;
  void stop() noexcept override;

 private:
  static constexpr unsigned kWords = 64;  // word addresses 0–63
  void store(uint8_t address, uint16_t value) noexcept;

  std::array<uint16_t, kWords> words_{};  // EEPROM, RAM settings (data words are computed)
  uint16_t counts_ = 0;
  bool srch_ = false;
  bool too_far_ = false;
  bool too_close_ = false;
  int64_t srch_until_ns_ = 0;
  bool pi_stretch_bug_ = false;

  // Transaction state.
  int64_t now_ns_ = 0;
  int64_t busy_until_ns_ = INT64_MIN;
  uint8_t ptr_ = 0;          // word address
  bool have_ptr_ = false;    // a write's first byte is the word address
  bool low_byte_ = false;    // next byte is the LSB of the word at ptr_
  uint8_t msb_ = 0;          // of a word being written
  uint16_t read_word_ = 0;   // latched at its MSB, so MSB and LSB come from one sample

  uint64_t eeprom_writes_ = 0;
  uint64_t eeprom_reads_ = 0;
};

}  // namespace ballu::emulated

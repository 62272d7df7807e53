#include "ballu/emulated/am4096.hpp"

#include <cmath>
#include <numbers>

namespace ballu::emulated {

Am4096::Am4096(uint8_t address) {
  words_[0] = address & 0x7F;
  power_up(0);
}

void Am4096::set_angle(double angle_rad) noexcept {
  if (!std::isfinite(angle_rad)) return;
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double a = std::fmod(angle_rad, kTwoPi);
  if (a < 0) a += kTwoPi;
  // floor of the count; the 1e-9 absorbs the rounding of angles that are exact counts in decimal degrees
  // (90° = π/2 may come out as 1023.9999999 counts)
  const double c = std::floor(a * 4096.0 / kTwoPi + 1e-9);
  counts_ = static_cast<uint16_t>(static_cast<unsigned>(c) % 4096u);
}

void Am4096::set_magnet(bool too_far, bool too_close) noexcept {
  too_far_ = too_far;
  too_close_ = too_close;
}

void Am4096::power_up(int64_t now_ns, int64_t search_ns) noexcept {
  for (unsigned i = 0; i < 8; ++i) words_[kWordRamSettings + i] = words_[i];
  srch_until_ns_ = search_ns > 0 ? now_ns + search_ns : 0;
  busy_until_ns_ = INT64_MIN;
  have_ptr_ = false;
  low_byte_ = false;
}

uint16_t Am4096::word(uint8_t address, int64_t now_ns) const noexcept {
  const bool srch = srch_ || now_ns < srch_until_ns_;
  switch (address) {
    case kWordRelative:
    case kWordAbsolute: return static_cast<uint16_t>(counts_ | (srch ? kSrch : 0));
    case kWordMagnet:
      return static_cast<uint16_t>((too_far_ ? kMagnetTooFar : 0) | (too_close_ ? kMagnetTooClose : 0));
    case kWordTacho: return 0;
    default: return address < kWords ? words_[address] : 0;
  }
}

void Am4096::store(uint8_t address, uint16_t value) noexcept {
  if (address < kEepromWords) {
    words_[address] = value;
    ++eeprom_writes_;
    busy_until_ns_ = now_ns_ + kEepromWriteNs;
  } else if (address >= kWordRamSettings && address < kWordRamSettings + 8) {
    words_[address] = value;
  }  // data words are read-only, other addresses ignored
}

void Am4096::start(bool read, int64_t now_ns) noexcept {
  now_ns_ = now_ns;
  if (!read) have_ptr_ = false;  // a write begins with the word address
  low_byte_ = false;
}

bool Am4096::write_byte(uint8_t byte) noexcept {
  if (busy(now_ns_)) return false;  // programming EEPROM: not answering
  if (!have_ptr_) {
    ptr_ = byte;
    have_ptr_ = true;
    low_byte_ = false;
    return true;
  }
  if (!low_byte_) {
    msb_ = byte;
    low_byte_ = true;
    return true;
  }
  store(ptr_, static_cast<uint16_t>(msb_ << 8 | byte));
  ptr_ = static_cast<uint8_t>(ptr_ + 1);
  low_byte_ = false;
  return true;
}

uint8_t Am4096::read_byte() noexcept {
  if (busy(now_ns_)) return 0xFF;  // nobody drives SDA
  if (!low_byte_) {
    read_word_ = word(ptr_, now_ns_);
    if (ptr_ < kEepromWords) {
      ++eeprom_reads_;
      if (pi_stretch_bug_) read_word_ = 0xFFFF;
    }
    low_byte_ = true;
    return static_cast<uint8_t>(read_word_ >> 8);
  }
  low_byte_ = false;
  ptr_ = static_cast<uint8_t>(ptr_ + 1);
  return static_cast<uint8_t>(read_word_ & 0xFF);
}

void Am4096::stop() noexcept {
  low_byte_ = false;  // a half-written word is dropped
}

}  // namespace ballu::emulated

#include "ballu/emulated/vl53l0x.hpp"

#include <cmath>

namespace ballu::emulated {

Vl53l0x::Vl53l0x() {
  main_[kModelId] = kModelIdValue;
  main_[0xC1] = 0xAA;  // unverified
  main_[0xC2] = 0x10;  // revision, unverified
  main_[kSlaveDeviceAddress] = 0x29;
}

void Vl53l0x::set_range(double range_m, uint8_t device_status) noexcept {
  range_m_ = range_m;
  device_status_ = device_status;
}

void Vl53l0x::set_range(double range_m, uint8_t device_status, int64_t now_ns) noexcept {
  if (now_ns > 0) advance(now_ns - 1);
  set_range(range_m, device_status);
}

void Vl53l0x::complete() noexcept {
  uint16_t mm = kOutOfRangeMm;
  if (device_status_ == kValidStatus && std::isfinite(range_m_)) {
    const double r = std::round(range_m_ * 1000.0);
    mm = r <= 0 ? 0 : r >= kOutOfRangeMm ? kOutOfRangeMm : static_cast<uint16_t>(r);
  }
  main_[kResultInterruptStatus] = static_cast<uint8_t>((main_[kResultInterruptStatus] & ~0x07) | 0x04);
  main_[kResultRangeStatus] = static_cast<uint8_t>((device_status_ & 0x0F) << 3);
  main_[kResultRangeMm] = static_cast<uint8_t>(mm >> 8);
  main_[kResultRangeMm + 1] = static_cast<uint8_t>(mm & 0xFF);
  ++measurements_;
}

void Vl53l0x::advance(int64_t now_ns) noexcept {
  if (mode_ == Mode::kIdle || budget_ns_ <= 0 || now_ns < meas_start_ + budget_ns_) return;
  if (mode_ == Mode::kSingle) {
    complete();
    mode_ = Mode::kIdle;
    main_[kSysrangeStart] = 0x00;
    return;
  }
  const int64_t done = (now_ns - meas_start_) / budget_ns_;  // back-to-back: all that fit; the newest shows
  complete();
  measurements_ += static_cast<uint64_t>(done - 1);
  meas_start_ += done * budget_ns_;
}

bool Vl53l0x::stop_variable_window() const noexcept {
  return bank_select_ == 0x01 && main_[0x80] == 0x01 && bank1_[0x00] == 0x00;
}

uint8_t Vl53l0x::read_register(uint8_t reg) const noexcept {
  if (reg == kBankSelect) return bank_select_;
  if (bank_select_ == 0x01) {
    if (reg == 0x91 && stop_variable_window()) return stop_variable_;
    return bank1_[reg];
  }
  return main_[reg];
}

void Vl53l0x::write_register(uint8_t reg, uint8_t value) noexcept {
  if (reg == kBankSelect) {
    bank_select_ = value;
    return;
  }
  if (bank_select_ == 0x01) {
    if (reg == 0x91 && stop_variable_window()) {
      stop_variable_ = value;
    } else {
      bank1_[reg] = value;
    }
    return;
  }
  switch (reg) {
    case kSysrangeStart:
      if (value == 0x00 || (value == 0x01 && mode_ == Mode::kContinuous)) {
        mode_ = Mode::kIdle;
        main_[kSysrangeStart] = 0x00;
      } else if (value & 0x06) {  // back-to-back (0x02); timed (0x04) run as back-to-back
        mode_ = Mode::kContinuous;
        meas_start_ = now_;
        main_[kSysrangeStart] = 0x02;
      } else if ((value & 0x01) && mode_ == Mode::kIdle) {
        mode_ = Mode::kSingle;
        meas_start_ = now_;
        main_[kSysrangeStart] = 0x01;
      }
      return;
    case kSystemInterruptClear:
      if (value & 0x01) main_[kResultInterruptStatus] &= static_cast<uint8_t>(~0x07);
      main_[reg] = 0x00;
      return;
    case kSlaveDeviceAddress:
      main_[reg] = value & 0x7F;
      address_changed_ = true;
      return;
    case kModelId:
    case 0xC1:
    case 0xC2:
    case kResultInterruptStatus:
      return;  // read-only
    default:
      main_[reg] = value;
  }
}

void Vl53l0x::start(bool read, int64_t now_ns) noexcept {
  now_ = now_ns;
  advance(now_ns);
  want_ptr_ = !read;
}

bool Vl53l0x::write_byte(uint8_t byte) noexcept {
  if (want_ptr_) {
    ptr_ = byte;
    want_ptr_ = false;
    return true;
  }
  write_register(ptr_++, byte);
  return true;
}

uint8_t Vl53l0x::read_byte() noexcept { return read_register(ptr_++); }

void Vl53l0x::stop() noexcept {
  want_ptr_ = false;
  if (address_changed_) {
    address_changed_ = false;
    if (on_address_change) on_address_change(address());
  }
}

}  // namespace ballu::emulated

#include "ballu/hw/emulated_i2c.hpp"

#include <cerrno>
#include <chrono>
#include <ctime>
#include <thread>

#include "ballu/bus/clock.hpp"

namespace ballu::hw {

EmulatedI2c::EmulatedI2c() : EmulatedI2c([] { return bus::monotonic_ns(); }) {}

EmulatedI2c::EmulatedI2c(Clock clock) : clock_(std::move(clock)) {}

I2cDevice& EmulatedI2c::attach(uint8_t addr, std::unique_ptr<I2cDevice> device) {
  std::lock_guard lock(mutex_);
  auto& slot = devices_[addr];
  slot = std::move(device);
  return *slot;
}

void EmulatedI2c::detach(uint8_t addr) {
  std::lock_guard lock(mutex_);
  devices_.erase(addr);
}

bool EmulatedI2c::present(uint8_t addr) const {
  std::lock_guard lock(mutex_);
  return devices_.count(addr) != 0;
}

void EmulatedI2c::with_device(uint8_t addr, const std::function<void(I2cDevice&)>& f) {
  std::lock_guard lock(mutex_);
  auto it = devices_.find(addr);
  if (it != devices_.end()) f(*it->second);
}

void EmulatedI2c::set_faults(uint8_t addr, const I2cFaults& faults) {
  std::lock_guard lock(mutex_);
  faults_[addr] = {faults, faults.seed ? faults.seed : 1};
}

I2cFaults EmulatedI2c::faults(uint8_t addr) const {
  std::lock_guard lock(mutex_);
  auto it = faults_.find(addr);
  return it == faults_.end() ? I2cFaults{} : it->second.faults;
}

void EmulatedI2c::set_timing(const I2cTiming& timing) {
  std::lock_guard lock(mutex_);
  timing_ = timing;
}

int64_t EmulatedI2c::wire_ns_locked(size_t bytes) const noexcept {
  if (timing_.clock_hz == 0) return 0;
  return static_cast<int64_t>((9 * bytes + 2) * 1'000'000'000ULL / timing_.clock_hz);
}

int64_t EmulatedI2c::wire_ns(size_t bytes) const {
  std::lock_guard lock(mutex_);
  return wire_ns_locked(bytes);
}

uint8_t EmulatedI2c::corrupt(FaultState& f, uint8_t byte) noexcept {
  if (f.faults.stuck_byte >= 0) byte = static_cast<uint8_t>(f.faults.stuck_byte);
  if (f.faults.bit_flip_rate > 0) {
    for (int bit = 0; bit < 8; ++bit) {
      f.rng ^= f.rng << 13;  // xorshift64: cheap, seeded, reproducible
      f.rng ^= f.rng >> 7;
      f.rng ^= f.rng << 17;
      if (static_cast<double>(f.rng >> 11) * 0x1.0p-53 < f.faults.bit_flip_rate) byte ^= static_cast<uint8_t>(1u << bit);
    }
  }
  return byte;
}

I2cStatus EmulatedI2c::transfer(uint8_t addr, std::span<const I2cMsg> msgs) noexcept {
  if (addr > 0x7F || msgs.empty() || msgs.size() > kMaxMsgs) return I2cStatus::kInvalid;
  int64_t busy = 0;
  bool sleep = false;
  I2cStatus status = I2cStatus::kOk;
  {
    std::lock_guard lock(mutex_);
    transactions_.fetch_add(1, std::memory_order_relaxed);
    FaultState* f = nullptr;
    if (auto fi = faults_.find(addr); fi != faults_.end()) f = &fi->second;
    size_t wire = 0;
    for (const I2cMsg& m : msgs) wire += 1 + m.len;  // the address byte of each (repeated) START, and data
    busy = wire_ns_locked(wire);
    auto it = devices_.find(addr);
    if (it == devices_.end() || (f && f->faults.absent)) {
      status = I2cStatus::kNack;
      busy = wire_ns_locked(1);  // only the address went out
    } else if (f && f->faults.nack_next > 0) {
      --f->faults.nack_next;
      status = I2cStatus::kNack;
      busy = wire_ns_locked(1);
    } else if (f && f->faults.timeout_next > 0) {
      --f->faults.timeout_next;
      status = I2cStatus::kTimeout;
    } else {
      I2cDevice& dev = *it->second;
      const int64_t now = clock_();
      for (const I2cMsg& m : msgs) {
        dev.start(m.read, now);
        for (size_t i = 0; i < m.len && status == I2cStatus::kOk; ++i) {
          if (m.read) {
            const uint8_t byte = dev.read_byte();
            m.data[i] = f ? corrupt(*f, byte) : byte;
          } else if (!dev.write_byte(m.data[i])) {
            status = I2cStatus::kNack;
          }
        }
        if (status != I2cStatus::kOk) break;
      }
      dev.stop();
    }
    sleep = timing_.sleep;
  }
  busy_ns_.fetch_add(static_cast<uint64_t>(busy), std::memory_order_relaxed);
  if (busy > 0 && sleep) {  // outside the lock: physics may feed the models meanwhile
    // A sleep, not a spin: the caller's thread is off the CPU while "the wire" is busy, as with an
    // interrupt-driven controller (i2c-dev blocks in the kernel). It overshoots by the scheduler's wake-up
    // latency (tens of µs here), as the kernel's completion does.
    const int64_t until = bus::monotonic_ns() + busy;
    timespec ts{static_cast<time_t>(until / 1'000'000'000), static_cast<long>(until % 1'000'000'000)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
  }
  return status;
}

}  // namespace ballu::hw

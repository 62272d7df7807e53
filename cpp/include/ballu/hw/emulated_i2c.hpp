// An I²C bus of emulated chips: what the drivers run against in tests and in hardware-in-the-loop.
//
// A device model sees the bus as a chip does: a (repeated) START addressed to it with a direction, bytes
// written to it (each ACKed or NACKed by the model), bytes read from it, and the STOP that ends the
// transaction. Register pointers, auto-increment, banks and self-clearing bits are the model's business
// (cpp/include/ballu/emulated/). The bus gives every START the time, from its clock: the monotonic clock by
// default, or a clock the owner sets (tests step it; a lockstep HIL run follows simulated time), so that
// data-ready bits and timing budgets behave as on the real chip.
//
// Threads: `transfer` and `with_device` take one lock, so a driver's transaction and the physics feeding a
// model (HIL: the simulator's values) never interleave inside a transaction.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <span>

#include "ballu/hw/i2c.hpp"

namespace ballu::hw {

class I2cDevice {
 public:
  virtual ~I2cDevice() = default;
  // A START or repeated START with this device's address; `read`: the master reads next.
  virtual void start(bool read, int64_t now_ns) noexcept = 0;
  // A byte from the master: true = ACK, false = NACK (the master then stops).
  virtual bool write_byte(uint8_t byte) noexcept = 0;
  // A byte to the master.
  virtual uint8_t read_byte() noexcept = 0;
  // The STOP that ends the transaction.
  virtual void stop() noexcept {}
};

// Faults injected at one address, applied by the bus (the device model never sees them): what a robot's
// I²C bus does on a bad day. Counters count down per transaction.
struct I2cFaults {
  unsigned nack_next = 0;       // the next N transactions NACK the address
  unsigned timeout_next = 0;    // the next N transactions time out (the clock is held: kTimeout)
  bool absent = false;          // the device is gone (unplugged, brown-out) until cleared: NACK
  int stuck_byte = -1;          // 0..255: every byte read is this value (SDA stuck); -1: off
  double bit_flip_rate = 0.0;   // each bit of each byte read flips with this probability
  uint64_t seed = 1;            // of the bit flips
};

// Transfer time: at `clock_hz` (100 kHz standard, 400 kHz fast mode) a transaction of n bytes on the wire
// (address bytes included) takes about (9 n + 2) / clock_hz s. `sleep`: the transfer really takes that long,
// the calling thread asleep meanwhile (poll budgets and CPU use as on the robot); else the time is only
// counted (`bus_busy_ns`).
struct I2cTiming {
  uint32_t clock_hz = 0;  // 0: instant
  bool sleep = true;
};

class EmulatedI2c : public I2cBus {
 public:
  using Clock = std::function<int64_t()>;

  EmulatedI2c();  // the monotonic clock
  explicit EmulatedI2c(Clock clock);

  // Attach a device at a 7-bit address (replacing any there); the bus owns it.
  I2cDevice& attach(uint8_t addr, std::unique_ptr<I2cDevice> device);
  template <class D>
  D& attach_as(uint8_t addr, std::unique_ptr<D> device) {
    D& ref = *device;
    attach(addr, std::move(device));
    return ref;
  }
  void detach(uint8_t addr);
  bool present(uint8_t addr) const;

  // Run `f(device)` under the bus lock (feeding a model its physical values between transactions).
  void with_device(uint8_t addr, const std::function<void(I2cDevice&)>& f);

  I2cStatus transfer(uint8_t addr, std::span<const I2cMsg> msgs) noexcept override;
  const char* name() const noexcept override { return "emulated"; }

  void set_faults(uint8_t addr, const I2cFaults& faults);
  void clear_faults(uint8_t addr) { set_faults(addr, {}); }
  I2cFaults faults(uint8_t addr) const;
  void set_timing(const I2cTiming& timing);

  int64_t now_ns() const { return clock_(); }
  uint64_t transactions() const noexcept { return transactions_.load(std::memory_order_relaxed); }
  uint64_t bus_busy_ns() const noexcept { return busy_ns_.load(std::memory_order_relaxed); }
  // The wire time of a transaction of `bytes` bytes (address bytes included) at the configured clock.
  int64_t wire_ns(size_t bytes) const;

 private:
  struct FaultState {
    I2cFaults faults;
    uint64_t rng = 1;
  };
  uint8_t corrupt(FaultState& f, uint8_t byte) noexcept;
  int64_t wire_ns_locked(size_t bytes) const noexcept;

  Clock clock_;
  mutable std::mutex mutex_;
  std::map<uint8_t, std::unique_ptr<I2cDevice>> devices_;
  std::map<uint8_t, FaultState> faults_;
  I2cTiming timing_;
  std::atomic<uint64_t> transactions_{0};
  std::atomic<uint64_t> busy_ns_{0};
};

}  // namespace ballu::hw

// The emulated I²C bus itself: addressing, combined transactions with repeated start, NACK, the clock, and
// the retry helper's policy (bounded attempts, transient statuses only).
#include <string>
#include <vector>

#include "ballu/bus/clock.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "check.hpp"

using namespace ballu::hw;

namespace {

// Records what a chip would see on the wire; a tiny register file with auto-increment.
struct Recorder : I2cDevice {
  std::vector<std::string> events;
  uint8_t regs[16] = {};
  uint8_t ptr = 0;
  bool have_ptr = false;
  int nack_after = -1;  // NACK the byte with this index of a write (-1: never)
  int written = 0;
  int64_t last_now = 0;
  void start(bool read, int64_t now_ns) noexcept override {
    events.push_back(read ? "Sr" : "Sw");
    have_ptr = read;  // a write starts with the register pointer
    written = 0;
    last_now = now_ns;
  }
  bool write_byte(uint8_t b) noexcept override {
    if (written++ == nack_after) return false;
    if (!have_ptr) {
      ptr = b;
      have_ptr = true;
    } else {
      regs[ptr++ % 16] = b;
    }
    return true;
  }
  uint8_t read_byte() noexcept override { return regs[ptr++ % 16]; }
  void stop() noexcept override { events.push_back("P"); }
};

// A bus whose transfers fail `fails` times, then succeed.
struct Flaky : I2cBus {
  I2cStatus failure;
  int fails;
  int calls = 0;
  Flaky(I2cStatus s, int n) : failure(s), fails(n) {}
  I2cStatus transfer(uint8_t, std::span<const I2cMsg>) noexcept override {
    return ++calls <= fails ? failure : I2cStatus::kOk;
  }
  const char* name() const noexcept override { return "flaky"; }
};

}  // namespace

TEST(absent_address_nacks) {
  EmulatedI2c bus;
  uint8_t b = 0;
  const I2cMsg m = I2cMsg::read_into({&b, 1});
  CHECK(bus.transfer(0x6A, {&m, 1}) == I2cStatus::kNack);
  CHECK(bus.transfer(0x80, {&m, 1}) == I2cStatus::kInvalid);  // not a 7-bit address
}

TEST(combined_write_then_read_with_repeated_start) {
  int64_t t = 1000;
  EmulatedI2c bus([&] { return t; });
  Recorder& dev = bus.attach_as(0x10, std::make_unique<Recorder>());
  const uint8_t data[] = {0xAA, 0xBB, 0xCC};
  CHECK(write_reg(bus, 0x10, 0x04, data).status == I2cStatus::kOk);
  uint8_t out[3] = {};
  t = 2000;
  CHECK(read_regs(bus, 0x10, 0x04, out).status == I2cStatus::kOk);
  CHECK_EQ(out[0], 0xAA);
  CHECK_EQ(out[2], 0xCC);
  CHECK_EQ(dev.last_now, 2000);
  // write: S, P; read: S(w) reg, Sr, data, P — one STOP per transaction
  const std::vector<std::string> expected = {"Sw", "P", "Sw", "Sr", "P"};
  CHECK(dev.events == expected);
  CHECK_EQ(bus.transactions(), 2u);
}

TEST(a_nacked_byte_ends_the_transaction) {
  EmulatedI2c bus;
  Recorder& dev = bus.attach_as(0x10, std::make_unique<Recorder>());
  dev.nack_after = 1;
  const uint8_t data[] = {1, 2};
  CHECK(write_reg(bus, 0x10, 0, data, {.attempts = 1}).status == I2cStatus::kNack);
  CHECK_EQ(dev.regs[0], 0);  // the NACKed byte was not taken
  CHECK(dev.events.back() == "P");
}

TEST(retry_is_bounded_and_only_for_transient_errors) {
  Flaky nack(I2cStatus::kNack, 2);
  uint8_t b = 0;
  const I2cMsg m = I2cMsg::read_into({&b, 1});
  TransferResult r = transfer_with_retry(nack, 0x10, {&m, 1}, {.attempts = 3, .backoff = std::chrono::microseconds(1)});
  CHECK(r.status == I2cStatus::kOk);
  CHECK_EQ(r.attempts, 3u);
  Flaky forever(I2cStatus::kTimeout, 100);
  r = transfer_with_retry(forever, 0x10, {&m, 1}, {.attempts = 4, .backoff = std::chrono::microseconds(1)});
  CHECK(r.status == I2cStatus::kTimeout);
  CHECK_EQ(r.attempts, 4u);
  CHECK_EQ(forever.calls, 4);
  Flaky invalid(I2cStatus::kInvalid, 100);
  r = transfer_with_retry(invalid, 0x10, {&m, 1});
  CHECK_EQ(r.attempts, 1u);  // not transient: no retry
}

TEST(detach_and_reattach) {
  EmulatedI2c bus;
  bus.attach(0x29, std::make_unique<Recorder>());
  CHECK(bus.present(0x29));
  bus.detach(0x29);
  uint8_t b = 0;
  CHECK(read_regs(bus, 0x29, 0, {&b, 1}, {.attempts = 1}).status == I2cStatus::kNack);
}


TEST(injected_nack_and_timeout_count_down_then_clear) {
  EmulatedI2c bus;
  Recorder& dev = bus.attach_as(0x10, std::make_unique<Recorder>());
  dev.regs[0] = 0x5A;
  bus.set_faults(0x10, {.nack_next = 2, .timeout_next = 1});
  uint8_t b = 0;
  CHECK(read_regs(bus, 0x10, 0, {&b, 1}, {.attempts = 1}).status == I2cStatus::kNack);
  CHECK(read_regs(bus, 0x10, 0, {&b, 1}, {.attempts = 1}).status == I2cStatus::kNack);
  CHECK(read_regs(bus, 0x10, 0, {&b, 1}, {.attempts = 1}).status == I2cStatus::kTimeout);
  CHECK(dev.events.empty());  // the device saw none of the failed transactions
  CHECK(read_regs(bus, 0x10, 0, {&b, 1}, {.attempts = 1}).status == I2cStatus::kOk);
  CHECK_EQ(b, 0x5A);
  // The retry helper rides through a short burst of faults.
  bus.set_faults(0x10, {.nack_next = 2});
  const TransferResult r = read_regs(bus, 0x10, 0, {&b, 1}, {.attempts = 3, .backoff = std::chrono::microseconds(1)});
  CHECK(r.status == I2cStatus::kOk);
  CHECK_EQ(r.attempts, 3u);
}

TEST(a_device_that_disappears_and_comes_back) {
  EmulatedI2c bus;
  Recorder& dev = bus.attach_as(0x10, std::make_unique<Recorder>());
  dev.regs[1] = 7;
  uint8_t b = 0;
  bus.set_faults(0x10, {.absent = true});
  for (int i = 0; i < 5; ++i) CHECK(read_regs(bus, 0x10, 1, {&b, 1}, {.attempts = 1}).status == I2cStatus::kNack);
  bus.clear_faults(0x10);
  CHECK(read_regs(bus, 0x10, 1, {&b, 1}, {.attempts = 1}).status == I2cStatus::kOk);
  CHECK_EQ(b, 7);  // the same chip, its registers kept
}

TEST(stuck_byte_and_bit_flips_corrupt_reads_only) {
  EmulatedI2c bus;
  Recorder& dev = bus.attach_as(0x10, std::make_unique<Recorder>());
  for (int i = 0; i < 16; ++i) dev.regs[i] = static_cast<uint8_t>(i);
  bus.set_faults(0x10, {.stuck_byte = 0xFF});
  uint8_t out[4] = {};
  CHECK(read_regs(bus, 0x10, 0, out).status == I2cStatus::kOk);  // the bus cannot tell
  for (uint8_t v : out) CHECK_EQ(v, 0xFF);
  const uint8_t w[] = {0x42};
  CHECK(write_reg(bus, 0x10, 3, w).status == I2cStatus::kOk);
  CHECK_EQ(dev.regs[3], 0x42);  // writes reach the chip intact
  // Bit flips at a rate of 0.25: about a quarter of the bits of many reads flip, reproducibly for a seed.
  auto flipped_bits = [&](uint64_t seed) {
    bus.set_faults(0x10, {.bit_flip_rate = 0.25, .seed = seed});
    int flips = 0;
    for (int n = 0; n < 200; ++n) {
      uint8_t o[4] = {};
      CHECK(read_regs(bus, 0x10, 8, o).status == I2cStatus::kOk);
      for (int i = 0; i < 4; ++i) flips += __builtin_popcount(static_cast<unsigned>(o[i] ^ (8 + i)));
    }
    return flips;
  };
  const int a = flipped_bits(3);
  CHECK(a > 0.20 * 6400 && a < 0.30 * 6400);
  CHECK_EQ(flipped_bits(3), a);
  bus.clear_faults(0x10);
  CHECK(read_regs(bus, 0x10, 8, out).status == I2cStatus::kOk);
  CHECK_EQ(out[0], 8);
}

TEST(transfer_time_at_100_and_400_khz) {
  EmulatedI2c bus;
  bus.attach(0x6A, std::make_unique<Recorder>());
  // A 14-byte burst read: address+register, repeated start address, 14 data bytes = 17 bytes on the wire.
  bus.set_timing({.clock_hz = 400'000, .sleep = false});
  CHECK_EQ(bus.wire_ns(17), (9 * 17 + 2) * 2500);  // 387.5 µs at 400 kHz
  uint8_t out[14] = {};
  CHECK(read_regs(bus, 0x6A, 0, out).status == I2cStatus::kOk);
  CHECK_EQ(bus.bus_busy_ns(), static_cast<uint64_t>(bus.wire_ns(17)));
  bus.set_timing({.clock_hz = 100'000, .sleep = true});
  CHECK_EQ(bus.wire_ns(17), (9 * 17 + 2) * 10000);  // 1.55 ms at 100 kHz
  const int64_t t0 = ballu::bus::monotonic_ns();
  CHECK(read_regs(bus, 0x6A, 0, out).status == I2cStatus::kOk);
  CHECK(ballu::bus::monotonic_ns() - t0 >= bus.wire_ns(17));  // the transfer really took that long
}

// The notifier: no syscall without waiters, wake-ups are not lost, timeouts are honoured.
#include <thread>

#include "ballu/bus/futex.hpp"
#include "check.hpp"

using namespace ballu::bus;

TEST(notify_without_waiters_only_advances_the_counter) {
  std::atomic<uint32_t> word{0};
  notify(word);
  notify(word);
  CHECK_EQ(word.load(), 4u);
}

TEST(timeout_without_data) {
  std::atomic<uint32_t> word{0};
  const int64_t t0 = monotonic_ns();
  const WaitStatus s = wait_until(word, [] { return false; }, t0 + 10'000'000);
  CHECK(s == WaitStatus::kTimeout);
  CHECK(monotonic_ns() >= t0 + 10'000'000);
  CHECK((word.load() & kWaiterBit) != 0);  // the waiter announced itself
  notify(word);
  CHECK((word.load() & kWaiterBit) == 0);  // and the next notify cleared it
}

TEST(no_lost_wakeups) {
  std::atomic<uint32_t> word{0};
  std::atomic<uint64_t> value{0};
  constexpr uint64_t kRounds = 20'000;
  std::atomic<uint64_t> acked{0};
  uint64_t overslept = 0;  // waits that only ended at their deadline: a lost wake-up
  std::thread waiter([&] {
    for (uint64_t want = 1; want <= kRounds; ++want) {
      const int64_t deadline = monotonic_ns() + 2'000'000'000;
      const WaitStatus s = wait_until(word, [&] { return value.load(std::memory_order_acquire) >= want; }, deadline);
      if (monotonic_ns() >= deadline) ++overslept;
      if (s != WaitStatus::kReady) break;
      acked.store(want, std::memory_order_release);
    }
  });
  for (uint64_t n = 1; n <= kRounds; ++n) {
    value.store(n, std::memory_order_release);
    notify(word);
    while (acked.load(std::memory_order_acquire) < n) std::this_thread::yield();
  }
  waiter.join();
  CHECK_EQ(acked.load(), kRounds);
  CHECK_EQ(overslept, 0u);
}

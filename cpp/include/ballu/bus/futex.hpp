// Wait for new data with a timeout, and wake waiters, on a 32-bit word in shared memory (Linux futex).
//
// The word is (publish counter << 1) | waiter bit. The writer's notify() advances the counter and clears the
// bit in one CAS, and only makes the FUTEX_WAKE system call when the bit was set: with nobody waiting, the
// write hot path stays free of system calls. A waiter sets the bit with a CAS on the very value it saw, then
// sleeps only if the word still has that value (the kernel re-checks it atomically with queueing the waiter).
// Both sides modify the same word, so their CASes are totally ordered: either the waiter's CAS comes first and
// the writer sees the bit and wakes it, or the writer's comes first and the waiter's CAS (or the kernel's
// check) fails and the waiter re-examines the data instead of sleeping. No wake-up is lost.
//
// A waiter killed while asleep leaves the bit set; the next notify() then makes one needless FUTEX_WAKE and
// clears it, so the cost of a crash is one system call, not a permanent slow path.
#pragma once

#include <linux/futex.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <climits>
#include <cstdint>
#include <ctime>

#include "ballu/bus/clock.hpp"

namespace ballu::bus {

static_assert(sizeof(std::atomic<uint32_t>) == sizeof(uint32_t) && std::atomic<uint32_t>::is_always_lock_free,
              "a futex word must be a plain lock-free 32-bit atomic");

inline constexpr uint32_t kWaiterBit = 1;
inline constexpr int64_t kForever = -1;

enum class WaitStatus { kReady, kTimeout, kInterrupted };

// Sleeps while *word == expected, until the absolute CLOCK_MONOTONIC deadline (kForever: no deadline).
// The futex is not FUTEX_PRIVATE: writer and waiters are different processes sharing the mapping.
inline WaitStatus futex_wait_until(std::atomic<uint32_t>* word, uint32_t expected, int64_t deadline_ns) {
  timespec ts{};
  timespec* tsp = nullptr;
  if (deadline_ns != kForever) {
    ts.tv_sec = static_cast<time_t>(deadline_ns / 1'000'000'000);
    ts.tv_nsec = static_cast<long>(deadline_ns % 1'000'000'000);
    tsp = &ts;
  }
  // FUTEX_WAIT_BITSET takes an absolute CLOCK_MONOTONIC deadline, so retries after EINTR don't drift.
  const long rc = syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), FUTEX_WAIT_BITSET, expected, tsp,
                          nullptr, FUTEX_BITSET_MATCH_ANY);
  if (rc == 0) return WaitStatus::kReady;
  if (errno == ETIMEDOUT) return WaitStatus::kTimeout;
  if (errno == EINTR) return WaitStatus::kInterrupted;
  return WaitStatus::kReady;  // EAGAIN: the word already changed; the caller re-checks its condition
}

inline void futex_wake_all(std::atomic<uint32_t>* word) {
  syscall(SYS_futex, reinterpret_cast<uint32_t*>(word), FUTEX_WAKE, INT_MAX, nullptr, nullptr, 0);
}

// Writer side: call after the data is published (after the release store that makes it visible).
inline void notify(std::atomic<uint32_t>& word) {
  uint32_t old = word.load(std::memory_order_relaxed);
  // release: a waiter whose acquire load sees the new counter also sees the data published before it.
  while (!word.compare_exchange_weak(old, (old + 2) & ~kWaiterBit, std::memory_order_acq_rel,
                                     std::memory_order_relaxed)) {
  }
  if (old & kWaiterBit) futex_wake_all(&word);
}

// Reader side: returns kReady as soon as ready() holds, kTimeout at the deadline, kInterrupted when a signal
// arrived (so that a caller, e.g. the Python binding, can run signal handlers and call again).
template <class Ready>
WaitStatus wait_until(std::atomic<uint32_t>& word, Ready&& ready, int64_t deadline_ns) {
  for (;;) {
    uint32_t seen = word.load(std::memory_order_acquire);  // before ready(): see the comment at the top
    if (ready()) return WaitStatus::kReady;
    if (deadline_ns != kForever && monotonic_ns() >= deadline_ns) return WaitStatus::kTimeout;
    if (!(seen & kWaiterBit)) {
      if (!word.compare_exchange_strong(seen, seen | kWaiterBit, std::memory_order_acq_rel,
                                        std::memory_order_acquire)) {
        continue;  // the writer published in between: look at the data again
      }
      seen |= kWaiterBit;
    }
    const WaitStatus status = futex_wait_until(&word, seen, deadline_ns);
    if (status == WaitStatus::kInterrupted) return ready() ? WaitStatus::kReady : status;
    // kReady (woken or word changed) and kTimeout both loop: ready() and the deadline are re-checked above.
  }
}

}  // namespace ballu::bus

// A `latest` channel: one writer, many readers, a reader always gets the newest whole record.
//
// A seqlock over two slots (a double buffer): record n goes to slot n % 2, and `head` is set to n only after
// the slot is whole. A reader reads `head` and then that slot. The writer's next write goes to the *other*
// slot, so a reader is only disturbed if the writer finishes a whole write and starts the one after while the
// reader copies; it then retries with the new head. A writer killed in the middle of writing record n + 1
// leaves head == n and slot n % 2 untouched: readers keep getting record n, whole, and never spin on an odd
// stamp. The next writer continues with n + 1 in the same slot; there is nothing to repair (see slot.hpp).
//
// Ordering: head.store(n, release) after slot_write(n) (whose stamp store is a release too); the reader's
// head.load(acquire) then sees stamp >= 2n in slot n % 2. A stamp > 2n means the writer lapped us: retry.
//
// Corruption: with a live writer a reader's retry always ends — being lapped means head moved on. A stamp that
// stays wrong while head stays put can only be a damaged control block or slot (a stray write into the
// segment): after kStuckAttempts tries and kStuckNs of it the read gives up and reports it (`corrupt`), and the
// caller raises an error. A head beyond kMaxSequence (layout.hpp) is reported at once.
#pragma once

#include <sched.h>

#include <cstddef>
#include <cstdint>

#include "ballu/bus/channel_control.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/bus/futex.hpp"
#include "ballu/bus/slot.hpp"

namespace ballu::bus {

struct ReadResult {
  uint64_t seq = 0;  // 0: never written (or corrupt)
  int64_t t_ns = 0;
  bool corrupt = false;  // the record can never become whole: `seq` is the head it claims, `stamp` its slot's
  uint64_t stamp = 0;
  uint64_t bad_head = 0;
};


class LatestSlot {
 public:
  static constexpr size_t kSlots = 2;

  LatestSlot(ChannelControl* control, std::byte* slots, size_t slot_size, size_t record_size) noexcept
      : control_(control), slots_(slots), slot_size_(slot_size), record_size_(record_size) {}

  // Writer only. Returns the record's sequence number; 0 (nothing written) when head is corrupt.
  uint64_t publish(const std::byte* record, int64_t t_ns) noexcept {
    const uint64_t n = control_->head.load(std::memory_order_relaxed) + 1;  // we are the only writer
    if (n >= kMaxSequence) return 0;
    slot_write(slot(n), n, t_ns, record, record_size_);
    control_->last_write_ns.store(t_ns, std::memory_order_relaxed);
    control_->head.store(n, std::memory_order_release);
    notify(control_->notify_word);
    return n;
  }

  // Writer only (mirror writes): the record keeps its sequence number `seq` and publish time from another bus.
  // A seq at or below head is dropped (returns head); a jump over numbers is fine (readers read only the
  // newest; the slot is chosen by the record's own number, written before head moves to it).
  uint64_t publish_at(const std::byte* record, uint64_t seq, int64_t t_ns) noexcept {
    const uint64_t n = control_->head.load(std::memory_order_relaxed);
    if (n >= kMaxSequence || seq >= kMaxSequence || seq == 0) return 0;
    if (seq <= n) return n;
    slot_write(slot(seq), seq, t_ns, record, record_size_);
    control_->last_write_ns.store(monotonic_ns(), std::memory_order_relaxed);
    control_->head.store(seq, std::memory_order_release);
    notify(control_->notify_word);
    return seq;
  }

  uint64_t head() const noexcept { return control_->head.load(std::memory_order_acquire); }

  // The newest whole record into `out` (record_size bytes); seq 0 if none was ever written.
  ReadResult read(std::byte* out) const noexcept {
    uint64_t stuck_head = 0;
    unsigned stuck = 0;
    int64_t stuck_since = 0;
    for (unsigned attempt = 0;; ++attempt) {
      const uint64_t n = control_->head.load(std::memory_order_acquire);
      if (n == 0) return {};
      if (n >= kMaxSequence) return corrupt(n, 0);
      ReadResult result{n, 0};
      if (slot_read(slot(n), n, out, record_size_, &result.t_ns) == SlotRead::kWhole) return result;
      if (n != stuck_head) {
        stuck_head = n;
        stuck = 0;
      } else if (++stuck == kStuckAttempts) {
        stuck_since = monotonic_ns();
      } else if (stuck > kStuckAttempts && stuck % kStuckAttempts == 0 && monotonic_ns() - stuck_since > kStuckNs) {
        return corrupt(n, slot_header(slot(n))->stamp.load(std::memory_order_relaxed));
      }
      // Lapped by a writer two records ahead. Yield now and then so a reader that keeps losing the race on a
      // shared core lets the writer finish instead of burning its time slice.
      if (attempt % 64 == 63) sched_yield();
    }
  }

  // Blocks until head > seen (or the deadline); kForever waits without a deadline.
  WaitStatus wait_newer(uint64_t seen, int64_t deadline_ns) const {
    return wait_until(control_->notify_word, [&] { return head() > seen; }, deadline_ns);
  }

 private:
  std::byte* slot(uint64_t n) const noexcept { return slots_ + (n % kSlots) * slot_size_; }

  static ReadResult corrupt(uint64_t head, uint64_t stamp) noexcept {
    ReadResult r;
    r.corrupt = true;
    r.bad_head = head;
    r.stamp = stamp;
    return r;
  }

  ChannelControl* control_;
  std::byte* slots_;
  size_t slot_size_;
  size_t record_size_;
};

}  // namespace ballu::bus

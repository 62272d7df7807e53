// A `stream` channel: one writer, many readers, each reader with its own cursor reads every record in order
// and is told exactly how many records it lost when the writer lapped it.
//
// Record n (n = 1, 2, ...) goes to slot (n - 1) % capacity; `head` is the newest whole record. A reader's
// cursor is the number of the next record it wants. It never reads past head, and reads a slot through its
// stamp (slot.hpp): a stamp other than 2 * cursor means record `cursor` was overwritten by record
// cursor + k * capacity (or is being overwritten), so it is gone. The reader then counts it lost and jumps to
// the oldest record that can still be whole. Every record number is therefore either delivered once, in order,
// or counted in `lost` once: delivered + lost == the records published since the cursor started, exactly.
//
// A writer killed while writing record n leaves head == n - 1 and the slot stamped 2n + 1. Readers never read
// record n (it is past head); a lapped reader that wanted record n - capacity from that slot correctly counts it
// lost. The next writer writes record n into the same slot, as the dead one would have.
//
// Losses are reported with the record they precede: a gap the reader skips at the end of a read, with no record
// after it yet, is counted in `lost` at once but reported (`lost_now`) with the next record delivered, so that a
// batch's lost count is exactly the gaps in front of its sequence numbers.
//
// Mirror writes (publish_at: the sync daemon copying another bus's stream) keep the other bus's sequence
// numbers and publish times. Records it never received (the other ring lapped it during a link outage) leave a
// gap: each missing record n is written as a gap mark (slot.hpp, kGapTime) — a whole slot, so "below head every
// slot is whole or overwritten" still holds — which readers count as lost instead of delivering. So a reader of
// the mirror sees the records and the exact gap, as a reader of the original would have.
//
// Corruption: below head every slot is whole or overwritten (stamp >= 2 * seq). A slot "not yet written" below
// an unchanging head, or a head beyond kMaxSequence, is a damaged segment: read() stops and reports it.
#pragma once

#include <sched.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>

#include "ballu/bus/channel_control.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/bus/futex.hpp"
#include "ballu/bus/slot.hpp"

namespace ballu::bus {

struct StreamCursor {
  uint64_t next = 1;     // number of the next record to deliver
  uint64_t lost = 0;     // records this reader lost so far
  uint64_t pending = 0;  // of those, lost after the last record delivered: reported with the next one
};

struct StreamRead {
  size_t count = 0;      // records copied
  uint64_t lost_now = 0;  // records lost in front of them
  bool corrupt = false;   // the channel's control block or a slot is damaged (seq, stamp: what was seen)
  uint64_t seq = 0;
  uint64_t stamp = 0;
};

class StreamRing {
 public:
  StreamRing(ChannelControl* control, std::byte* slots, size_t slot_size, size_t record_size,
             uint64_t capacity) noexcept
      : control_(control), slots_(slots), slot_size_(slot_size), record_size_(record_size), capacity_(capacity) {}

  // Writer only. `count` records, contiguous, record_size bytes each. Returns the last sequence number; 0
  // (nothing written) when head is corrupt. Readers are woken once, after the last record.
  uint64_t publish(const std::byte* records, size_t count, int64_t t_ns) noexcept {
    uint64_t n = control_->head.load(std::memory_order_relaxed);  // we are the only writer
    if (n >= kMaxSequence - count) return 0;
    for (size_t i = 0; i < count; ++i) {
      ++n;
      slot_write(slot(n), n, t_ns, records + i * record_size_, record_size_);
      control_->head.store(n, std::memory_order_release);
    }
    control_->last_write_ns.store(t_ns, std::memory_order_relaxed);
    notify(control_->notify_word);
    return n;
  }

  // Writer only (mirror writes). Records numbered first_seq, first_seq + 1, ... with their own publish times.
  // Records at or below head are dropped (a resend of what is already here); records between head and
  // first_seq are lost (gap marks, the newest `capacity` of them: older ones would be overwritten anyway).
  // Returns the new head (unchanged when everything was a duplicate); 0 when head is corrupt or the numbers
  // are out of range.
  uint64_t publish_at(const std::byte* records, size_t count, uint64_t first_seq, const int64_t* t_ns) noexcept {
    uint64_t n = control_->head.load(std::memory_order_relaxed);  // we are the only writer
    if (n >= kMaxSequence || first_seq == 0 || first_seq >= kMaxSequence - count) return 0;
    size_t skip = 0;
    if (first_seq <= n) {
      skip = static_cast<size_t>(std::min<uint64_t>(n - first_seq + 1, count));
      if (skip == count) return n;
    } else if (first_seq > n + 1) {
      const uint64_t from = std::max(n + 1, first_seq > capacity_ ? first_seq - capacity_ : 1);
      for (uint64_t g = from; g < first_seq; ++g) slot_write_gap(slot(g), g);
      n = first_seq - 1;
      control_->head.store(n, std::memory_order_release);
    }
    int64_t last_t = 0;
    for (size_t i = skip; i < count; ++i) {
      ++n;
      last_t = t_ns[i] == kGapTime ? kGapTime + 1 : t_ns[i];  // a real time is never the gap mark
      slot_write(slot(n), n, last_t, records + i * record_size_, record_size_);
      control_->head.store(n, std::memory_order_release);
    }
    control_->last_write_ns.store(monotonic_ns(), std::memory_order_relaxed);
    notify(control_->notify_word);
    return n;
  }

  uint64_t head() const noexcept { return control_->head.load(std::memory_order_acquire); }
  uint64_t capacity() const noexcept { return capacity_; }

  // A cursor that delivers records published from now on, or the oldest still in the ring.
  StreamCursor cursor_at_end() const noexcept { return StreamCursor{std::min(head(), kMaxSequence) + 1, 0, 0}; }
  StreamCursor cursor_at_oldest() const noexcept { return StreamCursor{oldest(std::min(head(), kMaxSequence)), 0, 0}; }

  uint64_t available(const StreamCursor& c) const noexcept {
    const uint64_t h = head();
    return h >= c.next ? h - c.next + 1 : 0;
  }

  // Copies up to `max` new records into out_records (record_size bytes each), their sequence numbers and
  // timestamps into seqs / t_ns (either may be null).
  StreamRead read(StreamCursor& c, std::byte* out_records, uint64_t* seqs, int64_t* t_ns, size_t max) noexcept {
    StreamRead result;
    uint64_t h = head();
    if (h >= kMaxSequence) return corrupt(result, h, 0);
    skip_to(c, std::max(c.next, oldest(h)));
    unsigned stuck = 0;
    int64_t stuck_since = 0;
    while (result.count < max && c.next <= h) {
      int64_t t = 0;
      const size_t k = result.count;
      const SlotRead r = slot_read(slot(c.next), c.next, out_records + k * record_size_, record_size_, &t);
      if (r == SlotRead::kWhole && t == kGapTime) {  // lost before it reached this bus: count it, deliver none
        skip_to(c, c.next + 1);
        stuck = 0;
      } else if (r == SlotRead::kWhole) {
        if (seqs != nullptr) seqs[k] = c.next;
        if (t_ns != nullptr) t_ns[k] = t;
        ++result.count;
        ++c.next;
        result.lost_now += c.pending;
        c.pending = 0;
        stuck = 0;
      } else if (r == SlotRead::kOverwritten) {
        h = head();
        if (h >= kMaxSequence) return corrupt(result, h, 0);
        skip_to(c, std::max(c.next + 1, oldest(h)));
        stuck = 0;
      } else if (++stuck == kStuckAttempts) {  // "not yet written" below head: see the header comment
        stuck_since = monotonic_ns();
      } else if (stuck > kStuckAttempts && stuck % kStuckAttempts == 0 && monotonic_ns() - stuck_since > kStuckNs) {
        return corrupt(result, c.next, slot_header(slot(c.next))->stamp.load(std::memory_order_relaxed));
      } else if (stuck % 64 == 63) {
        sched_yield();
        h = head();
      }
    }
    return result;
  }

  // Blocks until a record past the cursor is published (or the deadline).
  WaitStatus wait_new(const StreamCursor& c, int64_t deadline_ns) const {
    return wait_until(control_->notify_word, [&] { return head() >= c.next; }, deadline_ns);
  }

 private:
  // The oldest record that can still be whole when head is h.
  uint64_t oldest(uint64_t h) const noexcept { return h >= capacity_ ? h - capacity_ + 1 : 1; }

  void skip_to(StreamCursor& c, uint64_t next) noexcept {
    if (next > c.next) {
      const uint64_t lost = next - c.next;
      c.lost += lost;
      c.pending += lost;
      c.next = next;
      control_->lost_total.fetch_add(lost, std::memory_order_relaxed);
    }
  }

  static StreamRead corrupt(StreamRead r, uint64_t seq, uint64_t stamp) noexcept {
    r.corrupt = true;
    r.seq = seq;
    r.stamp = stamp;
    return r;
  }

  std::byte* slot(uint64_t n) const noexcept { return slots_ + ((n - 1) % capacity_) * slot_size_; }

  ChannelControl* control_;
  std::byte* slots_;
  size_t slot_size_;
  size_t record_size_;
  uint64_t capacity_;
};

}  // namespace ballu::bus

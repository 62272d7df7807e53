// One record slot in shared memory, guarded by a stamp that names the record it holds.
//
// stamp == 2n     : the slot holds record n, whole.
// stamp == 2n + 1 : the writer is writing record n (or died while doing so).
// Because the stamp names the record, a reader that expects record n can tell "not yet written", "whole" and
// "overwritten or being overwritten" apart with one comparison, and a slot a writer died in is simply a slot
// whose stamp never becomes 2n: nothing has to be repaired, the next write replaces it.
//
// Memory ordering (Boehm's seqlock, with relaxed atomic data words, see atomic_copy.hpp):
//   writer: stamp.store(2n+1, relaxed); fence(release); t_ns + data stores (relaxed); stamp.store(2n, release)
//   reader: s1 = stamp.load(acquire);  t_ns + data loads (relaxed);  fence(acquire); s2 = stamp.load(relaxed)
// If the reader's loads saw any store of a later write, its acquire fence synchronises with that write's
// release fence, so s2 sees that write's odd stamp (or later) and the copy is discarded. If s1 == s2 == 2n,
// every data load read record n's bytes: the acquire load of s1 saw the release store of 2n, and no later store
// to the slot was seen.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>

#include "ballu/bus/atomic_copy.hpp"

namespace ballu::bus {

struct SlotHeader {
  std::atomic<uint64_t> stamp{0};
  std::atomic<int64_t> t_ns{0};  // CLOCK_MONOTONIC at publish
};
static_assert(sizeof(SlotHeader) == 16);

// The largest sequence number a channel may reach: a stamp is 2n + 1, so n < 2^62 keeps every stamp exact. At a
// million records a second that is 146,000 years: a larger head is a damaged control block.
inline constexpr uint64_t kMaxSequence = 1ULL << 62;

// A reader that finds a slot not matching an unchanging head retries (a live writer always moves head on
// eventually); after this many attempts and this much time it reports the channel corrupt instead of spinning.
inline constexpr unsigned kStuckAttempts = 4096;
inline constexpr int64_t kStuckNs = 5'000'000;

// A slot that holds no record but the mark "record n was lost before it reached this bus" (a mirror write
// that skips sequence numbers, see StreamRing::publish_at): whole, with this publish time. No real publish time
// is negative (CLOCK_MONOTONIC counts from boot), so the mark cannot be mistaken for a record.
inline constexpr int64_t kGapTime = INT64_MIN;

inline constexpr uint64_t writing_stamp(uint64_t n) noexcept { return 2 * n + 1; }
inline constexpr uint64_t whole_stamp(uint64_t n) noexcept { return 2 * n; }

inline SlotHeader* slot_header(std::byte* slot) noexcept { return reinterpret_cast<SlotHeader*>(slot); }
inline uint64_t* slot_words(std::byte* slot) noexcept {
  return reinterpret_cast<uint64_t*>(slot + sizeof(SlotHeader));
}

inline void slot_write(std::byte* slot, uint64_t n, int64_t t_ns, const std::byte* record, size_t size) noexcept {
  SlotHeader* h = slot_header(slot);
  h->stamp.store(writing_stamp(n), std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  h->t_ns.store(t_ns, std::memory_order_relaxed);
  store_words(slot_words(slot), record, size);
  h->stamp.store(whole_stamp(n), std::memory_order_release);
}

// The gap mark of record n: written as a record is (odd stamp, fence, time, even stamp), without data.
inline void slot_write_gap(std::byte* slot, uint64_t n) noexcept {
  SlotHeader* h = slot_header(slot);
  h->stamp.store(writing_stamp(n), std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);
  h->t_ns.store(kGapTime, std::memory_order_relaxed);
  h->stamp.store(whole_stamp(n), std::memory_order_release);
}

enum class SlotRead { kWhole, kNotYet, kOverwritten };

// Copies record n out of the slot into `out` (size bytes). Only kWhole means `out` and `t_ns` are valid.
inline SlotRead slot_read(std::byte* slot, uint64_t n, std::byte* out, size_t size, int64_t* t_ns) noexcept {
  SlotHeader* h = slot_header(slot);
  const uint64_t s1 = h->stamp.load(std::memory_order_acquire);
  if (s1 < whole_stamp(n)) return SlotRead::kNotYet;
  if (s1 != whole_stamp(n)) return SlotRead::kOverwritten;
  const int64_t t = h->t_ns.load(std::memory_order_relaxed);
  load_words(out, slot_words(slot), size);
  std::atomic_thread_fence(std::memory_order_acquire);
  if (h->stamp.load(std::memory_order_relaxed) != s1) return SlotRead::kOverwritten;
  *t_ns = t;
  return SlotRead::kWhole;
}

}  // namespace ballu::bus

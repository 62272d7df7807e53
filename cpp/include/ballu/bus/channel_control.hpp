// The control block at the start of every channel in the segment; the record slots follow it.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>

#include "ballu/bus/writer_claim.hpp"

namespace ballu::bus {

inline constexpr size_t kCacheLine = 64;

struct ChannelControl {
  // The line readers poll: written once per publish by the writer.
  alignas(kCacheLine) std::atomic<uint64_t> head{0};  // sequence number of the newest whole record, 0: none
  std::atomic<int64_t> last_write_ns{0};              // CLOCK_MONOTONIC of that record
  std::atomic<uint32_t> notify_word{0};               // futex word, see futex.hpp
  uint32_t reserved0 = 0;
  // Touched when a writer opens or closes, never on the hot path.
  alignas(kCacheLine) WriterClaim claim;
  // Added to by readers that fell behind (relaxed: a statistic for `ballu-rt bus list`, ordering irrelevant).
  alignas(kCacheLine) std::atomic<uint64_t> lost_total{0};
  std::atomic<uint64_t> takeovers{0};  // how often a dead writer's claim was taken over
};
static_assert(sizeof(ChannelControl) == 3 * kCacheLine);
static_assert(std::atomic<int64_t>::is_always_lock_free && std::atomic<uint64_t>::is_always_lock_free);

}  // namespace ballu::bus

// Copying a record into and out of shared memory as relaxed atomic 64-bit words.
//
// A seqlock reader copies bytes the writer may be overwriting at that very moment; the stamps checked around
// the copy decide afterwards whether the copy is kept. With memcpy that copy would be a data race (undefined
// behaviour, and something the compiler may tear or reorder); with relaxed atomic loads it is a benign race
// by the language rules (Boehm, "Can Seqlocks Get Along With Programming Language Memory Models?", 2012).
// On x86-64 and AArch64 a relaxed 64-bit load or store is a plain mov/ldr/str, so this costs nothing extra.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace ballu::bus {

inline constexpr size_t kWordBytes = sizeof(uint64_t);

constexpr size_t words_for(size_t bytes) noexcept { return (bytes + kWordBytes - 1) / kWordBytes; }

// dst: 8-aligned shared memory of words_for(bytes) words; src: any alignment.
inline void store_words(uint64_t* dst, const std::byte* src, size_t bytes) noexcept {
  const size_t full = bytes / kWordBytes;
  for (size_t i = 0; i < full; ++i) {
    uint64_t w;
    std::memcpy(&w, src + i * kWordBytes, kWordBytes);
    std::atomic_ref<uint64_t>(dst[i]).store(w, std::memory_order_relaxed);
  }
  if (const size_t rest = bytes % kWordBytes; rest != 0) {
    uint64_t w = 0;
    std::memcpy(&w, src + full * kWordBytes, rest);
    std::atomic_ref<uint64_t>(dst[full]).store(w, std::memory_order_relaxed);
  }
}

// src: 8-aligned shared memory; dst: any alignment, exactly `bytes` are written.
inline void load_words(std::byte* dst, const uint64_t* src, size_t bytes) noexcept {
  auto* words = const_cast<uint64_t*>(src);  // atomic_ref<const T> is C++26; the loads do not write
  const size_t full = bytes / kWordBytes;
  for (size_t i = 0; i < full; ++i) {
    const uint64_t w = std::atomic_ref<uint64_t>(words[i]).load(std::memory_order_relaxed);
    std::memcpy(dst + i * kWordBytes, &w, kWordBytes);
  }
  if (const size_t rest = bytes % kWordBytes; rest != 0) {
    const uint64_t w = std::atomic_ref<uint64_t>(words[full]).load(std::memory_order_relaxed);
    std::memcpy(dst + full * kWordBytes, &w, rest);
  }
}

}  // namespace ballu::bus

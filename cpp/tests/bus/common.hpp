// Helpers shared by the bus unit tests.
#pragma once

#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "ballu/bus/layout.hpp"

namespace bus_test {

using namespace ballu::bus;

// A namespace no other test (or test binary running in parallel) uses.
inline std::string unique_ns(const char* what) {
  static std::atomic<int> counter{0};
  return std::string("ctest-") + what + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
}

inline FieldSpec field(const char* name, const char* type) { return parse_field(name, type); }

// A self-checking record of `words` 64-bit words: word i of record n is mix(n, i). A torn copy (words from two
// different records) fails verify().
inline uint64_t mix(uint64_t n, uint64_t i) { return (n * 0x9E37'79B9'7F4A'7C15ULL) ^ (i * 0xC2B2'AE3D'27D4'EB4FULL); }

inline void fill(std::vector<uint64_t>& rec, uint64_t n) {
  rec[0] = n;
  for (size_t i = 1; i < rec.size(); ++i) rec[i] = mix(n, i);
}

inline bool verify(const std::vector<uint64_t>& rec) {
  for (size_t i = 1; i < rec.size(); ++i) {
    if (rec[i] != mix(rec[0], i)) return false;
  }
  return true;
}

// A table with one latest and one stream channel of `words` uint64 words each.
inline Table payload_table(uint32_t words, uint32_t capacity) {
  const std::string type = "uint64[" + std::to_string(words) + "]";
  std::vector<ChannelSpec> specs;
  specs.push_back(ChannelSpec{"state", Kind::kLatest, 0, {field("w", type.c_str())}});
  specs.push_back(ChannelSpec{"imu", Kind::kStream, capacity, {field("w", type.c_str())}});
  return Table::from_specs(specs);
}

}  // namespace bus_test

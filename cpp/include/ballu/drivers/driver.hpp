// What every sensor driver's read returns, and the rule for a failed chip (one place, every driver).
//
//   kNew       a new sample was written to `out`
//   kNotReady  the chip answered but has no new data yet (not an error: the poller is early)
//   kError     the transfer failed after its retries, or the data is implausible; health() says why
//
// A driver whose health is kFailed re-probes the chip (ID check, then the init sequence) on every
// Health::kReprobeEvery-th read instead of reading; it is kOk again when the probe passes. After
// Health::kFailAfter consecutive errors the chip ID is re-verified before the next read: a chip that answers
// with the wrong ID (another device at that address, a reset chip, a bus stuck at 0xFF) is failed, not read.
#pragma once

#include <cstdint>

namespace ballu::drivers {

enum class ReadResult : uint8_t { kNew = 0, kNotReady = 1, kError = 2 };

inline const char* to_string(ReadResult r) noexcept {
  switch (r) {
    case ReadResult::kNew: return "new";
    case ReadResult::kNotReady: return "not ready";
    case ReadResult::kError: return "error";
  }
  return "?";
}

}  // namespace ballu::drivers

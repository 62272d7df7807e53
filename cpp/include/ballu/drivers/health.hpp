// How a driver is doing, for the poller's reports and the bus: every driver keeps one of these.
//
//   ok        the last read succeeded
//   degraded  reads fail now and then (retries, a stale sample), but the chip answers and is who it should be
//   failed    the chip does not answer, or is not the chip it should be, after `kFailAfter` failures in a row;
//             the driver re-probes it (ID check, init) every `kReprobeEvery` polls and is ok again when it
//             passes
#pragma once

#include <cstdint>

namespace ballu::drivers {

enum class HealthState : uint8_t { kOk = 0, kDegraded = 1, kFailed = 2 };

inline const char* to_string(HealthState s) noexcept {
  switch (s) {
    case HealthState::kOk: return "ok";
    case HealthState::kDegraded: return "degraded";
    case HealthState::kFailed: return "failed";
  }
  return "?";
}

struct Health {
  static constexpr unsigned kFailAfter = 5;      // consecutive failed reads: failed
  static constexpr unsigned kReprobeEvery = 20;  // polls between two re-probes of a failed chip

  HealthState state = HealthState::kFailed;  // until init succeeds
  uint64_t reads = 0;            // read attempts (each may include retries)
  uint64_t errors = 0;           // transfers that failed after their retries
  uint64_t retries = 0;          // extra attempts inside transfers
  uint64_t reinits = 0;          // successful re-probes after a failure
  unsigned consecutive_errors = 0;
  int64_t last_good_ns = 0;      // time of the last good sample (0: never)
  const char* last_error = "";   // static text of the last problem

  void good(int64_t now_ns, unsigned extra_attempts) noexcept {
    ++reads;
    retries += extra_attempts;
    consecutive_errors = 0;
    last_good_ns = now_ns;
    state = extra_attempts > 0 ? HealthState::kDegraded : HealthState::kOk;
  }
  void bad(const char* why, unsigned extra_attempts) noexcept {
    ++reads;
    ++errors;
    retries += extra_attempts;
    last_error = why;
    if (++consecutive_errors >= kFailAfter) {
      state = HealthState::kFailed;
    } else if (state == HealthState::kOk) {
      state = HealthState::kDegraded;
    }
  }
};

}  // namespace ballu::drivers

namespace ballu::drivers {

// The failed-chip rule of driver.hpp, written once for the drivers that probe a chip (ID check, then the init
// sequence): what a probe's outcome does to the health, and when a failed chip's next probe is due. `why` is
// the probe's failure (nullptr: it passed), `extra` its retries.
class Reprobe {
 public:
  // After init's probe: true when the chip is ok.
  bool after_init(Health& h, const char* why, unsigned extra) noexcept {
    h.retries += extra;
    if (why) {
      ++h.errors;
      h.state = HealthState::kFailed;
      h.last_error = why;
      reprobe_in_ = Health::kReprobeEvery - 1;
      return false;
    }
    h.state = HealthState::kOk;
    h.consecutive_errors = 0;
    reprobe_in_ = 0;
    return true;
  }
  // A failed chip's read: whether to probe now (else no I/O: every kReprobeEvery-th read only).
  bool due() noexcept {
    if (reprobe_in_ == 0) return true;
    --reprobe_in_;
    return false;
  }
  // After a failed chip's probe: true when it is ok again (a re-init).
  bool after_reprobe(Health& h, const char* why, unsigned extra) noexcept {
    if (why) {
      h.bad(why, extra);
      reprobe_in_ = Health::kReprobeEvery - 1;
      return false;
    }
    ++h.reads;
    ++h.reinits;
    h.retries += extra;
    h.state = HealthState::kOk;
    h.consecutive_errors = 0;
    return true;
  }
  // A failed read of a working chip; once it makes the chip failed, the ID is re-verified at the next read.
  void on_error(Health& h, const char* why, unsigned extra) noexcept {
    h.bad(why, extra);
    if (h.state == HealthState::kFailed) reprobe_in_ = 0;
  }

 private:
  unsigned reprobe_in_ = 0;  // failed: reads until the next probe
};

}  // namespace ballu::drivers

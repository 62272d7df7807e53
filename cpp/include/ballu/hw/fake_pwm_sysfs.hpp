// An in-memory /sys/class/pwm that enforces the kernel's rules, for tests and hardware-in-the-loop: SysfsPwm
// (ballu/hw/sysfs_pwm.hpp) cannot tell it from the real tree.
//
// The tree: `<root>/pwmchipN/{npwm,export,unexport}` for chips 0..chips-1, and for each exported channel
// `<root>/pwmchipN/pwmM/{period,duty_cycle,polarity,enable}`. Rules (the kernel's drivers/pwm/sysfs.c and
// pwm_apply_state as I know them; hardware.md):
//   export of an exported channel            EBUSY
//   export/unexport of a channel >= npwm     EINVAL (the brief's choice; the kernel returns ENODEV, unverified)
//   unexport of a channel not exported       EINVAL (the kernel: ENODEV, unverified)
//   duty_cycle > period, or period < duty    EINVAL (the state must keep duty <= period)
//   a value that is not a decimal number     EINVAL (trailing newline accepted, like `echo`; the kernel parses
//                                            with kstrtou64 base 0, so it would also take 0x.., unverified)
//   enable other than 0/1                    EINVAL
//   enable=1 while period is 0               EINVAL (unverified: most chip drivers refuse a zero period)
//   polarity other than normal/inversed      EINVAL; changed while enabled: EBUSY (unverified for newer
//                                            kernels, where some chips accept it)
//   writes to a channel's attributes within `permission_delay_ns` of its export   EACCES (udev has not yet
//                                            given the files to the pwm group); reads are allowed (mode 0644)
//   npwm written, or an unknown path         EACCES / ENOENT
// A freshly exported channel has period 0, duty 0, polarity normal, disabled; unexport resets it.
//
// Every accepted change is recorded with its time (`history()`), so that a test can rebuild the pulse train
// a servo saw; `channel_state` is the current state. `fail_writes` injects an errno (EIO, ...) into the next
// writes to a channel's attributes, for the servo driver's error path.
//
// Hardware-in-the-loop from another process: `mirror_to(dir)` writes the state through to real files,
// `<dir>/pwmchipN/pwmM/{period,duty_cycle,polarity,enable}` (and removes the directory on unexport), after
// every accepted change, so that a simulator can read what the servos are commanded. Files are replaced by
// rename, so a reader never sees a half-written value.
//
// Thread-safe (one mutex): the servo driver's thread writes while a test reads the history.
#pragma once

#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <vector>

#include "ballu/hw/sysfs_pwm.hpp"

namespace ballu::hw {

struct FakePwmOptions {
  std::string root = "/sys/class/pwm";
  int chips = 1;                    // pwmchip0 .. pwmchip(chips-1)
  int npwm = 2;                     // channels per chip (the Pi's two hardware PWM channels)
  int64_t permission_delay_ns = 0;  // EACCES on a channel's attributes for this long after its export
};

struct FakePwmChannel {
  bool exported = false;
  uint64_t period_ns = 0;
  uint64_t duty_ns = 0;
  bool enabled = false;
  bool inversed = false;
  int64_t exported_at_ns = 0;
};

struct FakePwmEvent {
  enum Kind : uint8_t { kExport, kUnexport, kPeriod, kDuty, kPolarity, kEnable };
  int64_t t_ns;
  int chip;
  int channel;
  Kind kind;
  uint64_t value;  // ns for kPeriod/kDuty, 0/1 for kEnable and kPolarity (1 = inversed), else 0
};

const char* to_string(FakePwmEvent::Kind k) noexcept;

class FakePwmSysfs : public SysfsFiles {
 public:
  using Clock = std::function<int64_t()>;
  explicit FakePwmSysfs(FakePwmOptions options = {}, Clock clock = {});  // empty clock: CLOCK_MONOTONIC

  int write(const std::string& path, std::string_view text) override;
  int read(const std::string& path, std::string& out) override;
  bool exists(const std::string& path) override;

  FakePwmChannel channel_state(int chip, int channel) const;
  std::vector<FakePwmEvent> history() const;
  // Only chip/channel's events of one kind (e.g. every duty change of pwmchip0/pwm1).
  std::vector<FakePwmEvent> history(int chip, int channel, FakePwmEvent::Kind kind) const;
  void clear_history();
  // The next `count` writes to chip/channel's attributes fail with `err` (and change nothing).
  void fail_writes(int chip, int channel, int err, unsigned count);
  // Write-through of the state to real files under `dir` (created); "" stops. Returns 0 or an errno.
  int mirror_to(const std::string& dir);
  uint64_t writes() const;  // every write call, accepted or not

 private:
  struct Chan {
    FakePwmChannel state;
    int fail_err = 0;
    unsigned fail_count = 0;
  };
  struct Parsed {
    enum What { kNone, kRootDir, kChipDir, kNpwm, kExport, kUnexport, kChanDir, kPeriod, kDuty, kPolarity, kEnable };
    What what = kNone;
    int chip = -1;
    int channel = -1;
  };
  Parsed parse(const std::string& path) const;
  Chan* chan(int chip, int channel);
  const Chan* chan(int chip, int channel) const;
  int64_t now() const;
  void record(int chip, int channel, FakePwmEvent::Kind kind, uint64_t value, int64_t t);
  void mirror_channel(int chip, int channel);  // under the lock

  FakePwmOptions opt_;
  Clock clock_;
  mutable std::mutex mutex_;
  std::vector<Chan> chans_;  // chip * npwm + channel
  std::vector<FakePwmEvent> history_;
  std::string mirror_dir_;
  uint64_t writes_ = 0;
};

}  // namespace ballu::hw

// Linux sysfs PWM (Documentation/driver-api/pwm.rst, "Using PWMs with the sysfs interface"), as a PwmOutput.
//
//   <root>/pwmchipN/npwm                         how many channels the chip has (read only)
//   <root>/pwmchipN/export, unexport             write a channel number M: pwmchipN/pwmM appears / goes
//   <root>/pwmchipN/pwmM/period, duty_cycle      decimal nanoseconds
//   <root>/pwmchipN/pwmM/polarity                "normal" or "inversed"
//   <root>/pwmchipN/pwmM/enable                  0 or 1
//
// The kernel's rules that a driver must respect (hardware.md, the kernel's pwm documentation):
//   - exporting an exported channel fails with EBUSY (also when another kernel user holds the channel: then
//     no pwmM directory exists);
//   - the state must always satisfy duty_cycle <= period, else the write is refused with EINVAL. So when the
//     period shrinks, write duty_cycle first; when it grows, write period first (`SysfsPwm::configure`);
//   - a freshly exported channel's files exist before udev has given them to the pwm group: until then
//     opening them fails with EACCES (or ENOENT while the device is being added). SysfsPwm retries those
//     two errors for a bounded time (`SysfsPwmTiming`, 1 s by default, 10 ms between attempts), nothing else.
//
// All file access goes through `SysfsFiles`, so that tests (and hardware-in-the-loop) run against
// `FakePwmSysfs` (ballu/hw/fake_pwm_sysfs.hpp), an in-memory tree that enforces the same rules.
//
// Ownership (two SysfsPwm for one channel): sysfs cannot say who exported a channel. A channel that is already
// exported when `open` runs (EBUSY and the pwmM directory exists) is adopted: it is a leftover of a run that
// died without unexporting (the servo process is the only user of these channels on the robot). Inside one
// process, a registry of open channels (keyed by root, chip and channel) makes a second SysfsPwm's `open` of
// an open channel fail with EBUSY, so two drivers never both think they own it. Between processes there is
// no such lock: the service runs one servo process (systemd), which is what keeps them exclusive.
//
// Failures are statuses (PwmStatus: the errno and the file), never exceptions; set_pulse does not allocate
// (paths are built once, numbers formatted into a stack buffer).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "ballu/hw/pwm.hpp"

namespace ballu::hw {

// The file operations SysfsPwm needs. Each returns 0 or an errno.
class SysfsFiles {
 public:
  virtual ~SysfsFiles() = default;
  // Write `text` to the file in one write (sysfs attributes take one write; the file is truncated).
  virtual int write(const std::string& path, std::string_view text) = 0;
  // Read the whole file into `out`.
  virtual int read(const std::string& path, std::string& out) = 0;
  // Whether the path (file or directory) exists.
  virtual bool exists(const std::string& path) = 0;
};

// The real thing: open/write/close with the errno of the call that failed; EINTR retried.
class PosixSysfsFiles : public SysfsFiles {
 public:
  int write(const std::string& path, std::string_view text) override;
  int read(const std::string& path, std::string& out) override;
  bool exists(const std::string& path) override;
};

// How long `open` waits for a freshly exported channel's files, and the clock and sleep it uses (tests inject
// a fake clock whose sleep advances it).
struct SysfsPwmTiming {
  int64_t permission_timeout_ns = 1'000'000'000;  // give up on EACCES/ENOENT after this long
  int64_t retry_sleep_ns = 10'000'000;            // between two attempts
  std::function<int64_t()> clock;                 // empty: CLOCK_MONOTONIC
  std::function<void(int64_t)> sleep;             // empty: nanosleep
};

class SysfsPwm : public PwmOutput {
 public:
  SysfsPwm(SysfsFiles& files, std::string root, int chip, int channel, SysfsPwmTiming timing = {});
  ~SysfsPwm() override;  // close() if open
  SysfsPwm(const SysfsPwm&) = delete;
  SysfsPwm& operator=(const SysfsPwm&) = delete;

  // Export (or adopt) the channel, wait for its files, set the period with a zero pulse, polarity normal.
  // The output is left as it was (disabled on a fresh export); call enable(true) after the first pulse.
  PwmStatus open(uint64_t period_ns) override;
  // duty_cycle = pulse_ns. A pulse longer than the period is EINVAL (not written, never clamped).
  PwmStatus set_pulse(uint64_t pulse_ns) override;
  PwmStatus enable(bool on) override;
  std::string name() const override;  // "pwmchipN/pwmM"

  // Period and pulse together, written in the order the kernel accepts (shrinking: duty first; growing:
  // period first). pulse_ns > period_ns is EINVAL.
  PwmStatus configure(uint64_t period_ns, uint64_t pulse_ns);
  // Disable and unexport (errors reported; the channel is released from the registry in any case).
  PwmStatus close();

  bool is_open() const noexcept { return open_; }
  uint64_t period_ns() const noexcept { return period_ns_; }
  uint64_t pulse_ns() const noexcept { return pulse_ns_; }
  const std::string& channel_dir() const noexcept { return dir_; }

 private:
  PwmStatus write_value(const std::string& path, uint64_t value);
  PwmStatus write_text(const std::string& path, std::string_view text);
  int64_t now() const;

  SysfsFiles& files_;
  std::string root_;
  int chip_;
  int channel_;
  SysfsPwmTiming timing_;
  std::string chip_dir_;  // <root>/pwmchipN
  std::string dir_;       // <root>/pwmchipN/pwmM
  std::string period_path_, duty_path_, polarity_path_, enable_path_;  // built once: no allocation per pulse
  bool open_ = false;
  bool claimed_ = false;
  int64_t retry_deadline_ns_ = 0;  // while > now: EACCES/ENOENT are retried (set by open)
  uint64_t period_ns_ = 0;
  uint64_t pulse_ns_ = 0;
};

}  // namespace ballu::hw

#include "ballu/hw/sysfs_pwm.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <ctime>
#include <mutex>
#include <set>

#include "ballu/bus/clock.hpp"

namespace ballu::hw {

// ---- PosixSysfsFiles ----

int PosixSysfsFiles::write(const std::string& path, std::string_view text) {
  int fd;
  do {
    fd = ::open(path.c_str(), O_WRONLY | O_TRUNC | O_CLOEXEC);
  } while (fd < 0 && errno == EINTR);
  if (fd < 0) return errno;
  int err = 0;
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      err = errno;
      break;
    }
    if (n == 0) {
      err = EIO;
      break;
    }
    done += static_cast<size_t>(n);
  }
  // close() on Linux releases the descriptor even when it fails; do not retry it.
  if (::close(fd) != 0 && err == 0 && errno != EINTR) err = errno;
  return err;
}

int PosixSysfsFiles::read(const std::string& path, std::string& out) {
  out.clear();
  int fd;
  do {
    fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  } while (fd < 0 && errno == EINTR);
  if (fd < 0) return errno;
  int err = 0;
  char buf[256];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      err = errno;
      break;
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  return err;
}

bool PosixSysfsFiles::exists(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0;
}

// ---- the in-process registry of open channels ----

namespace {

std::mutex& registry_mutex() {
  static std::mutex m;
  return m;
}
std::set<std::string>& registry() {
  static std::set<std::string> open_channels;
  return open_channels;
}

bool claim(const std::string& key) {
  std::lock_guard lock(registry_mutex());
  return registry().insert(key).second;
}
void release(const std::string& key) {
  std::lock_guard lock(registry_mutex());
  registry().erase(key);
}

int64_t monotonic() { return bus::monotonic_ns(); }

void sleep_ns(int64_t ns) {
  if (ns <= 0) return;
  timespec ts{static_cast<time_t>(ns / 1'000'000'000), static_cast<long>(ns % 1'000'000'000)};
  while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
  }
}

// A number as sysfs wants it: decimal, no newline needed (the kernel accepts one; `echo` sends one).
struct Decimal {
  char buf[24];
  size_t len;
  explicit Decimal(uint64_t v) {
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    len = static_cast<size_t>(r.ptr - buf);
  }
  std::string_view view() const { return {buf, len}; }
};

PwmStatus failure(int err, const std::string& what) { return {err, what}; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  return s;
}

bool parse_u64(std::string_view s, uint64_t& v) {
  s = trim(s);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

}  // namespace

// ---- SysfsPwm ----

SysfsPwm::SysfsPwm(SysfsFiles& files, std::string root, int chip, int channel, SysfsPwmTiming timing)
    : files_(files), root_(std::move(root)), chip_(chip), channel_(channel), timing_(std::move(timing)) {
  while (root_.size() > 1 && root_.back() == '/') root_.pop_back();
  chip_dir_ = root_ + "/pwmchip" + std::to_string(chip_);
  dir_ = chip_dir_ + "/pwm" + std::to_string(channel_);
  period_path_ = dir_ + "/period";
  duty_path_ = dir_ + "/duty_cycle";
  polarity_path_ = dir_ + "/polarity";
  enable_path_ = dir_ + "/enable";
}

SysfsPwm::~SysfsPwm() {
  if (open_ || claimed_) (void)close();
}

std::string SysfsPwm::name() const {
  return "pwmchip" + std::to_string(chip_) + "/pwm" + std::to_string(channel_);
}

int64_t SysfsPwm::now() const { return timing_.clock ? timing_.clock() : monotonic(); }

PwmStatus SysfsPwm::write_text(const std::string& path, std::string_view text) {
  for (;;) {
    const int err = files_.write(path, text);
    if (err == 0) return {};
    // Only while open() waits for udev: EACCES/ENOENT on a channel's attribute are the permission race.
    if ((err == EACCES || err == ENOENT) && now() < retry_deadline_ns_) {
      if (timing_.sleep) {
        timing_.sleep(timing_.retry_sleep_ns);
      } else {
        sleep_ns(timing_.retry_sleep_ns);
      }
      continue;
    }
    return failure(err, "write " + path);
  }
}

PwmStatus SysfsPwm::write_value(const std::string& path, uint64_t value) {
  const Decimal d(value);
  return write_text(path, d.view());
}

PwmStatus SysfsPwm::open(uint64_t period_ns) {
  if (open_) return configure(period_ns, 0);
  if (period_ns == 0) return failure(EINVAL, "open " + name() + ": period 0");
  if (!claimed_) {
    if (!claim(dir_)) return failure(EBUSY, "open " + dir_ + ": already open by another SysfsPwm in this process");
    claimed_ = true;
  }
  const int err = files_.write(chip_dir_ + "/export", Decimal(static_cast<uint64_t>(channel_)).view());
  if (err == EBUSY && files_.exists(dir_)) {
    // Already exported (a previous run that died): adopt it.
  } else if (err != 0) {
    release(dir_);
    claimed_ = false;
    return failure(err, "write " + chip_dir_ + "/export");
  }
  retry_deadline_ns_ = now() + timing_.permission_timeout_ns;

  // What the channel holds now (an adopted channel may have any period and duty); unknown: order as if the
  // period shrinks (duty 0 first is always valid).
  std::string text;
  uint64_t cur_period = 0, cur_duty = 0;
  bool known = files_.read(period_path_, text) == 0 && parse_u64(text, cur_period) &&
               files_.read(duty_path_, text) == 0 && parse_u64(text, cur_duty);
  period_ns_ = known ? cur_period : UINT64_MAX;
  pulse_ns_ = known ? cur_duty : UINT64_MAX;
  open_ = true;  // configure() and close() work from here on
  PwmStatus st = configure(period_ns, 0);
  if (st) {
    // Polarity: skip the write when it is already normal (some chips refuse polarity writes altogether;
    // the kernel refuses them while enabled, unverified for every kernel version).
    if (files_.read(polarity_path_, text) != 0 || trim(text) != "normal") {
      st = write_text(enable_path_, "0");
      if (st) st = write_text(polarity_path_, "normal");
    }
  }
  retry_deadline_ns_ = 0;
  if (!st) {
    open_ = false;
    release(dir_);
    claimed_ = false;
  }
  return st;
}

PwmStatus SysfsPwm::configure(uint64_t period_ns, uint64_t pulse_ns) {
  if (!open_) return failure(EINVAL, "configure " + name() + ": not open");
  if (pulse_ns > period_ns) return failure(EINVAL, "configure " + name() + ": pulse longer than the period");
  PwmStatus st;
  if (period_ns_ != UINT64_MAX && period_ns >= period_ns_) {
    // Growing (or equal): the old duty is <= the old period <= the new period.
    if (period_ns != period_ns_) st = write_value(period_path_, period_ns);
    if (st) period_ns_ = period_ns;
    if (st && pulse_ns != pulse_ns_) st = write_value(duty_path_, pulse_ns);
    if (st) pulse_ns_ = pulse_ns;
  } else {
    // Shrinking (or unknown): the new duty is <= the new period < the old period.
    if (pulse_ns != pulse_ns_) st = write_value(duty_path_, pulse_ns);
    if (st) pulse_ns_ = pulse_ns;
    if (st) st = write_value(period_path_, period_ns);
    if (st) period_ns_ = period_ns;
  }
  return st;
}

PwmStatus SysfsPwm::set_pulse(uint64_t pulse_ns) {
  if (!open_) return failure(EINVAL, "set_pulse " + name() + ": not open");
  if (pulse_ns > period_ns_) return failure(EINVAL, "set_pulse " + name() + ": pulse longer than the period");
  PwmStatus st = write_value(duty_path_, pulse_ns);
  if (st) pulse_ns_ = pulse_ns;
  return st;
}

PwmStatus SysfsPwm::enable(bool on) {
  if (!open_) return failure(EINVAL, "enable " + name() + ": not open");
  return write_text(enable_path_, on ? "1" : "0");
}

PwmStatus SysfsPwm::close() {
  PwmStatus st;
  if (open_) {
    st = write_text(enable_path_, "0");
    PwmStatus un = {files_.write(chip_dir_ + "/unexport", Decimal(static_cast<uint64_t>(channel_)).view()), ""};
    if (un.error != 0) un.what = "write " + chip_dir_ + "/unexport";
    if (st) st = un;
    open_ = false;
  }
  if (claimed_) {
    release(dir_);
    claimed_ = false;
  }
  return st;
}

}  // namespace ballu::hw

// The real I²C bus: Linux i2c-dev (/dev/i2c-N), one combined transaction per I2C_RDWR ioctl.
//
// `transfer` turns the messages into `struct i2c_msg[]` (I2C_M_RD for reads) and hands them to the kernel in
// one `ioctl(fd, I2C_RDWR, &i2c_rdwr_ioctl_data)`: START, msg, repeated START, ..., STOP, as I2cBus promises
// (1..42 messages, I2C_RDWR_IOCTL_MAX_MSGS). The kernel's answer is an errno; `status_from_errno` maps it to
// the bus statuses the drivers retry on (hardware.md, "Linux interfaces": on the Pi a NACK is EREMOTEIO, a
// timeout ETIMEDOUT, a clock-stretch timeout EIO):
//
//   EREMOTEIO, ENXIO      kNack      (no ACK of the address or a byte)
//   ETIMEDOUT, EIO        kTimeout   (the controller gave up; clock stretching on the Pi)
//   EAGAIN, EBUSY         kBusError  (arbitration lost, adapter busy)
//   EINVAL, EOPNOTSUPP, … kInvalid   (the request is wrong or unsupported: retrying cannot help)
//
// EINTR (a signal during the ioctl) is retried inside `transfer` (bounded), never reported. The last errno is
// kept (`last_errno()`) for reports. No exception and no allocation on the transfer path.
//
// Not tested on hardware here (no bus on the build machine): the tests cover the errno mapping and opening a
// path that does not exist. The i2c-stub kernel module cannot stand in, it does not implement I2C_RDWR.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "ballu/hw/i2c.hpp"

namespace ballu::hw {

// errno of a failed I2C_RDWR → bus status (0 → kOk).
I2cStatus status_from_errno(int err) noexcept;

class LinuxI2c : public I2cBus {
 public:
  // Open `path` (e.g. "/dev/i2c-1") O_RDWR|O_CLOEXEC. nullptr on failure, with `*error` (if given) saying
  // what and why ("open /dev/i2c-7: No such file or directory").
  static std::unique_ptr<LinuxI2c> open(const std::string& path, std::string* error);
  ~LinuxI2c() override;
  LinuxI2c(const LinuxI2c&) = delete;
  LinuxI2c& operator=(const LinuxI2c&) = delete;

  I2cStatus transfer(uint8_t addr, std::span<const I2cMsg> msgs) noexcept override;
  const char* name() const noexcept override { return path_.c_str(); }

  int last_errno() const noexcept { return last_errno_.load(std::memory_order_relaxed); }
  int fd() const noexcept { return fd_; }

 private:
  LinuxI2c(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  int fd_ = -1;
  std::string path_;
  std::atomic<int> last_errno_{0};
};

}  // namespace ballu::hw

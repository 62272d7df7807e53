#include "ballu/hw/linux_i2c.hpp"

#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <linux/i2c.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace ballu::hw {

I2cStatus status_from_errno(int err) noexcept {
  switch (err) {
    case 0: return I2cStatus::kOk;
    case EREMOTEIO:
    case ENXIO: return I2cStatus::kNack;
    case ETIMEDOUT:
    case EIO: return I2cStatus::kTimeout;
    case EAGAIN:
    case EBUSY: return I2cStatus::kBusError;
    default: return I2cStatus::kInvalid;  // EINVAL, EOPNOTSUPP, ENODEV, EBADF, ...
  }
}

std::unique_ptr<LinuxI2c> LinuxI2c::open(const std::string& path, std::string* error) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (error) *error = "open " + path + ": " + std::strerror(err);
    return nullptr;
  }
  if (error) error->clear();
  return std::unique_ptr<LinuxI2c>(new LinuxI2c(fd, path));
}

LinuxI2c::~LinuxI2c() {
  if (fd_ >= 0) ::close(fd_);
}

I2cStatus LinuxI2c::transfer(uint8_t addr, std::span<const I2cMsg> msgs) noexcept {
  if (addr > 0x7F || msgs.empty() || msgs.size() > kMaxMsgs) {
    last_errno_.store(EINVAL, std::memory_order_relaxed);
    return I2cStatus::kInvalid;
  }
  i2c_msg kmsgs[kMaxMsgs];
  for (size_t i = 0; i < msgs.size(); ++i) {
    if (msgs[i].len > 0xFFFF || (msgs[i].len > 0 && msgs[i].data == nullptr)) {
      last_errno_.store(EINVAL, std::memory_order_relaxed);
      return I2cStatus::kInvalid;
    }
    kmsgs[i].addr = addr;
    kmsgs[i].flags = msgs[i].read ? I2C_M_RD : 0;
    kmsgs[i].len = static_cast<__u16>(msgs[i].len);
    kmsgs[i].buf = msgs[i].data;
  }
  i2c_rdwr_ioctl_data data{};
  data.msgs = kmsgs;
  data.nmsgs = static_cast<__u32>(msgs.size());
  int err = 0;
  for (int tries = 0; tries < 8; ++tries) {  // EINTR: a signal, not a bus problem; bounded anyway
    if (::ioctl(fd_, I2C_RDWR, &data) >= 0) {
      err = 0;
      break;
    }
    err = errno;
    if (err != EINTR) break;
  }
  last_errno_.store(err, std::memory_order_relaxed);
  return status_from_errno(err);
}

}  // namespace ballu::hw

// LinuxI2c without a bus: the errno → status mapping the drivers' retry policy depends on, and a clear error
// for a device node that does not exist. (No /dev/i2c-N on the build machine; i2c-stub lacks I2C_RDWR.)
#include <cerrno>
#include <string>

#include "ballu/hw/linux_i2c.hpp"
#include "check.hpp"

using namespace ballu::hw;

TEST(errno_mapping) {
  CHECK(status_from_errno(0) == I2cStatus::kOk);
  CHECK(status_from_errno(EREMOTEIO) == I2cStatus::kNack);
  CHECK(status_from_errno(ENXIO) == I2cStatus::kNack);
  CHECK(status_from_errno(ETIMEDOUT) == I2cStatus::kTimeout);
  CHECK(status_from_errno(EIO) == I2cStatus::kTimeout);
  CHECK(status_from_errno(EAGAIN) == I2cStatus::kBusError);
  CHECK(status_from_errno(EBUSY) == I2cStatus::kBusError);
  CHECK(status_from_errno(EINVAL) == I2cStatus::kInvalid);
  CHECK(status_from_errno(EOPNOTSUPP) == I2cStatus::kInvalid);
  CHECK(status_from_errno(ENODEV) == I2cStatus::kInvalid);
  // The transient ones are exactly those the retry helper retries.
  CHECK(transient(status_from_errno(EREMOTEIO)));
  CHECK(transient(status_from_errno(EIO)));
  CHECK(transient(status_from_errno(EBUSY)));
  CHECK(!transient(status_from_errno(EINVAL)));
}

TEST(opening_a_missing_bus_says_why) {
  std::string error;
  auto bus = LinuxI2c::open("/dev/i2c-does-not-exist-42", &error);
  CHECK(bus == nullptr);
  CHECK(error.find("/dev/i2c-does-not-exist-42") != std::string::npos);
  CHECK(error.find("No such file") != std::string::npos);
  CHECK(LinuxI2c::open("/dev/i2c-does-not-exist-42", nullptr) == nullptr);  // no error out: no crash
}

TEST(a_file_that_is_not_an_i2c_adapter_gives_a_status_not_a_crash) {
  std::string error;
  auto bus = LinuxI2c::open("/dev/null", &error);
  CHECK(bus != nullptr);
  CHECK(error.empty());
  uint8_t b = 0;
  const I2cMsg m = I2cMsg::read_into({&b, 1});
  const I2cStatus s = bus->transfer(0x6A, {&m, 1});
  CHECK(s != I2cStatus::kOk);  // ENOTTY: not an i2c adapter
  CHECK(bus->last_errno() != 0);
  CHECK(bus->transfer(0x80, {&m, 1}) == I2cStatus::kInvalid);  // not a 7-bit address
  CHECK_EQ(bus->last_errno(), EINVAL);
  CHECK(std::string(bus->name()) == "/dev/null");
}

#include "ballu/onboard/hil_feeder.hpp"

#include <pthread.h>

#include <algorithm>

#include "ballu/bus/clock.hpp"
#include "ballu/emulated/am4096.hpp"
#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/emulated/vl53l0x.hpp"

namespace ballu::onboard {

HilFeeder::HilFeeder(hw::EmulatedI2c& i2c, const bus::Bus& shm, const std::string& channel, HilFeederConfig config)
    : i2c_(i2c), cfg_(std::move(config)), reader_(shm.latest_reader(channel, bus::Start::kOldest)) {
  using bus::DType;
  const auto& c = reader_.channel();
  const uint32_t n_tof = static_cast<uint32_t>(cfg_.tof_addresses.size());
  f_ = {bus::field(c, "sim_time_ns", DType::kInt64, 1),
        bus::field(c, "specific_force_m_per_s2", DType::kFloat64, 3),
        bus::field(c, "angular_rate_rad_per_s", DType::kFloat64, 3),
        bus::field(c, "temp_c", DType::kFloat64, 1),
        bus::field(c, "tof_range_m", DType::kFloat64, n_tof),
        bus::field(c, "tof_status", DType::kUInt8, n_tof),
        bus::field(c, "joint_angle_rad", DType::kFloat64, 4),
        bus::field(c, "magnet_too_far", DType::kBool, 4),
        bus::field(c, "magnet_too_close", DType::kBool, 4)};
  rec_.resize(c.record_size);
}

HilFeeder::~HilFeeder() { stop(); }

void HilFeeder::feed(const std::byte* r) {
  double force[3], rate[3], range[8], angle[4];
  uint8_t status[8];
  bool far[4], close[4];
  bus::get(r, f_.force, force);
  bus::get(r, f_.rate, rate);
  const double temp = bus::get_one<double>(r, f_.temp);
  bus::get(r, f_.range, range);
  bus::get(r, f_.status, status);
  bus::get(r, f_.angle, angle);
  bus::get(r, f_.far, far);
  bus::get(r, f_.close, close);
  i2c_.with_device(cfg_.imu_address, [&](hw::I2cDevice& d) {
    if (auto* imu = dynamic_cast<emulated::Ism330dhcx*>(&d)) imu->set_physical(force, rate, temp);
  });
  for (size_t i = 0; i < cfg_.tof_addresses.size() && i < 8; ++i) {
    i2c_.with_device(cfg_.tof_addresses[i], [&](hw::I2cDevice& d) {
      if (auto* tof = dynamic_cast<emulated::Vl53l0x*>(&d)) tof->set_range(range[i], status[i]);
    });
  }
  for (size_t i = 0; i < 4; ++i) {
    i2c_.with_device(cfg_.encoder_addresses[i], [&](hw::I2cDevice& d) {
      if (auto* enc = dynamic_cast<emulated::Am4096*>(&d)) {
        enc->set_angle(angle[i]);
        enc->set_magnet(far[i], close[i]);
      }
    });
  }
  updates_.fetch_add(1, std::memory_order_relaxed);
  last_t_.store(bus::get_one<int64_t>(r, f_.t), std::memory_order_relaxed);
}

void HilFeeder::start() {
  if (thread_.joinable()) return;
  stop_.store(false);
  running_.store(true, std::memory_order_release);
  // The newest values already there (a restarted poller), then every new one.
  if (const bus::ReadResult r = reader_.read(rec_.data(), rec_.size()); r.seq != 0 && !r.corrupt) feed(rec_.data());
  thread_ = std::thread([this] { loop(); });
  pthread_setname_np(thread_.native_handle(), "ballu-hil-feed");
}

void HilFeeder::stop() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  running_.store(false, std::memory_order_release);
}

void HilFeeder::loop() {
  try {
    while (!stop_.load(std::memory_order_relaxed)) {
      const bus::ReadResult r = reader_.wait(rec_.data(), rec_.size(), bus::monotonic_ns() + 20'000'000);
      if (r.seq != 0 && !r.corrupt) feed(rec_.data());
    }
  } catch (const std::exception& e) {
    std::lock_guard lock(mutex_);
    error_ = e.what();
  }
  running_.store(false, std::memory_order_release);
}

HilFeederReport HilFeeder::report() const {
  HilFeederReport rep;
  rep.running = running_.load(std::memory_order_acquire);
  rep.updates = updates_.load(std::memory_order_relaxed);
  rep.last_sim_time_ns = last_t_.load(std::memory_order_relaxed);
  std::lock_guard lock(mutex_);
  rep.error = error_;
  return rep;
}

}  // namespace ballu::onboard

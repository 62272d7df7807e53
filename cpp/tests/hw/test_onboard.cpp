// The on-board loops against a real bus segment and emulated chips: the sensor poller publishes every sensor at
// its rate and keeps going when one chip fails (and recovers); the HIL feeder puts physics into the chips; the
// servo bridge turns knee_cmd into pulses on the fake sysfs tree and trips its watchdog when commands stop.
#include <chrono>
#include <cmath>
#include <thread>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/bus/record_view.hpp"
#include "ballu/emulated/am4096.hpp"
#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/emulated/vl53l0x.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "ballu/hw/fake_pwm_sysfs.hpp"
#include "ballu/hw/sysfs_pwm.hpp"
#include "ballu/onboard/hil_feeder.hpp"
#include "ballu/onboard/sensor_poller.hpp"
#include "ballu/onboard/servo_bridge.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace ballu;
using bus_test::field;
using bus_test::unique_ns;

namespace {

constexpr double kG = 9.80665;

bus::Table robot_table() {
  using bus::ChannelSpec;
  using bus::Kind;
  std::vector<ChannelSpec> specs;
  specs.push_back({"imu", Kind::kStream, 1024,
                   {field("t_ns", "int64"), field("accel_m_per_s2", "float32[3]"), field("gyro_rad_per_s", "float32[3]"),
                    field("temp_c", "float32"), field("status", "uint8")}});
  specs.push_back({"tof", Kind::kStream, 256,
                   {field("t_ns", "int64"), field("sensor", "uint8"), field("range_status", "uint8"),
                    field("range_m", "float32")}});
  specs.push_back({"joint_enc", Kind::kStream, 1024,
                   {field("t_ns", "int64"), field("angle_rad", "float64[4]"), field("valid", "bool[4]")}});
  specs.push_back({"knee_cmd", Kind::kLatest, 0,
                   {field("t_ns", "int64"), field("knee_target_rad", "float64[2]"), field("enable", "bool")}});
  specs.push_back({"servo_cmd", Kind::kLatest, 0,
                   {field("t_ns", "int64"), field("pulse_us", "float64[2]"), field("knee_cmd_seq", "uint64"),
                    field("enabled", "bool"), field("watchdog_tripped", "bool")}});
  specs.push_back({"hil_sensors", Kind::kLatest, 0,
                   {field("sim_time_ns", "int64"), field("specific_force_m_per_s2", "float64[3]"),
                    field("angular_rate_rad_per_s", "float64[3]"), field("temp_c", "float64"),
                    field("tof_range_m", "float64[2]"), field("tof_status", "uint8[2]"),
                    field("joint_angle_rad", "float64[4]"), field("magnet_too_far", "bool[4]"),
                    field("magnet_too_close", "bool[4]")}});
  specs.push_back({"wrong_imu", Kind::kStream, 16, {field("t_ns", "int64"), field("accel_m_per_s2", "float64[3]")}});
  return bus::Table::from_specs(specs);
}

struct Robot {
  std::string ns = unique_ns("onboard");
  bus::Bus shm = bus::Bus::create(ns, robot_table());
  hw::EmulatedI2c i2c;
  Robot() {
    i2c.attach(0x6A, std::make_unique<emulated::Ism330dhcx>());
    i2c.attach(0x29, std::make_unique<emulated::Vl53l0x>());
    i2c.attach(0x30, std::make_unique<emulated::Vl53l0x>());
    for (uint8_t a = 0x10; a < 0x14; ++a) i2c.attach(a, std::make_unique<emulated::Am4096>(a));
    i2c.set_timing({400'000, true});
  }
  ~Robot() { bus::Bus::remove(ns); }
  onboard::PollerConfig config() const {
    onboard::PollerConfig c;
    c.imu_config.odr_hz = 208;
    c.tof.resize(2);
    c.tof[0].address = 0x29;
    c.tof[1].address = 0x30;
    for (auto& t : c.tof) t.timing_budget_us = 20000;
    for (size_t i = 0; i < 4; ++i) c.encoder_config[i].address = static_cast<uint8_t>(0x10 + i);
    c.encoder_rate_hz = 200;
    return c;
  }
};

size_t drain(bus::StreamReader& r, size_t record_size, std::vector<std::byte>& out) {
  std::vector<std::byte> buf(record_size * 256);
  uint64_t seqs[256];
  int64_t t[256];
  size_t total = 0;
  for (;;) {
    const size_t n = r.read(buf.data(), seqs, t, 256);
    if (n == 0) return total;
    out.insert(out.end(), buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n * record_size));
    total += n;
  }
}

}  // namespace

TEST(poller_publishes_every_sensor_at_its_rate) {
  Robot r;
  const double accel[3] = {0, 0, kG}, gyro[3] = {0.1, 0, 0};
  r.i2c.with_device(0x6A, [&](hw::I2cDevice& d) { static_cast<emulated::Ism330dhcx&>(d).set_physical(accel, gyro, 30); });
  r.i2c.with_device(0x29, [&](hw::I2cDevice& d) { static_cast<emulated::Vl53l0x&>(d).set_range(0.456, 11); });
  r.i2c.with_device(0x12, [&](hw::I2cDevice& d) { static_cast<emulated::Am4096&>(d).set_angle(1.0); });
  auto imu_r = r.shm.stream_reader("imu", bus::Start::kOldest);
  auto tof_r = r.shm.stream_reader("tof", bus::Start::kOldest);
  auto enc_r = r.shm.stream_reader("joint_enc", bus::Start::kOldest);
  onboard::SensorPoller poller(r.i2c, r.shm, r.config());
  CHECK_EQ(poller.init(), 7u);
  poller.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  poller.stop();
  const onboard::PollerReport rep = poller.report();
  CHECK(rep.error.empty());
  CHECK_EQ(rep.sensors.size(), 7u);
  std::vector<std::byte> imu, tof, enc;
  const size_t n_imu = drain(imu_r, imu_r.channel().record_size, imu);
  const size_t n_tof = drain(tof_r, tof_r.channel().record_size, tof);
  const size_t n_enc = drain(enc_r, enc_r.channel().record_size, enc);
  // 0.5 s: ≈ 104 IMU samples at 208 Hz, ≈ 25 per ToF at 20 ms, ≈ 100 encoder records at 200 Hz (a loaded CI
  // machine may lose a few periods: generous bounds, rates are in the benchmark).
  CHECK(n_imu > 60 && n_imu <= 106);
  CHECK(n_tof > 25 && n_tof <= 52);
  CHECK(n_enc > 60 && n_enc <= 102);
  const auto& ich = imu_r.channel();
  const auto af = bus::field(ich, "accel_m_per_s2", bus::DType::kFloat32, 3);
  float a[3];
  bus::get(imu.data(), af, a);
  CHECK(std::fabs(a[2] - kG) < 0.01);
  const auto& ech = enc_r.channel();
  double ang[4];
  bus::get(enc.data(), bus::field(ech, "angle_rad", bus::DType::kFloat64, 4), ang);
  CHECK(std::fabs(ang[2] - 1.0) < 2 * 3.14159265 / 4096 + 1e-9);
  const auto& tch = tof_r.channel();
  bool saw_left = false;
  for (size_t i = 0; i < n_tof; ++i) {
    const std::byte* rec = tof.data() + i * tch.record_size;
    if (bus::get_one<uint8_t>(rec, bus::field(tch, "sensor", bus::DType::kUInt8, 1)) == 0) {
      saw_left = true;
      CHECK(std::fabs(bus::get_one<float>(rec, bus::field(tch, "range_m", bus::DType::kFloat32, 1)) - 0.456f) < 0.0011f);
    }
  }
  CHECK(saw_left);
  for (const auto& s : rep.sensors) CHECK(s.state != drivers::HealthState::kFailed);
}

TEST(a_failed_chip_does_not_stop_the_others_and_recovers) {
  Robot r;
  auto enc_r = r.shm.stream_reader("joint_enc", bus::Start::kOldest);
  auto imu_r = r.shm.stream_reader("imu", bus::Start::kOldest);
  onboard::SensorPoller poller(r.i2c, r.shm, r.config());
  poller.init();
  poller.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  r.i2c.set_faults(0x13, {.absent = true});  // the right knee's encoder unplugged
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  onboard::PollerReport rep = poller.report();
  bool failed = false;
  for (const auto& s : rep.sensors) {
    if (s.name == "enc_right_knee") failed = s.state == drivers::HealthState::kFailed;
    if (s.name == "imu") CHECK(s.state != drivers::HealthState::kFailed);
  }
  CHECK(failed);
  std::vector<std::byte> enc;
  const size_t n = drain(enc_r, enc_r.channel().record_size, enc);
  const auto& ech = enc_r.channel();
  const auto vf = bus::field(ech, "valid", bus::DType::kBool, 4);
  bool last_valid[4];
  bus::get(enc.data() + (n - 1) * ech.record_size, vf, last_valid);
  CHECK(last_valid[0] && last_valid[1] && last_valid[2] && !last_valid[3]);  // marked, not stopped
  r.i2c.clear_faults(0x13);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  rep = poller.report();
  for (const auto& s : rep.sensors) {
    if (s.name == "enc_right_knee") CHECK(s.state != drivers::HealthState::kFailed);
  }
  enc.clear();
  const size_t m = drain(enc_r, enc_r.channel().record_size, enc);
  bus::get(enc.data() + (m - 1) * ech.record_size, vf, last_valid);
  CHECK(last_valid[3]);
  poller.stop();
  std::vector<std::byte> imu;
  CHECK(drain(imu_r, imu_r.channel().record_size, imu) > 50);  // the IMU never stopped
}

TEST(a_channel_with_other_fields_is_refused_at_start) {
  Robot r;
  onboard::PollerConfig c = r.config();
  c.imu_channel = "wrong_imu";
  CHECK_THROWS_CODE(onboard::SensorPoller(r.i2c, r.shm, c), bus::ErrorCode::kInvalidArgument);
}

TEST(hil_feeder_writes_physics_into_the_chips) {
  Robot r;
  onboard::HilFeeder feeder(r.i2c, r.shm, "hil_sensors", {});
  auto w = r.shm.writer("hil_sensors");
  const auto& ch = w.channel();
  std::vector<std::byte> rec(ch.record_size);
  const double force[3] = {1, 2, kG}, rate[3] = {0, 0.5, 0}, range[2] = {0.61, 0.62}, angle[4] = {0.1, -0.1, 0.5, 0.6};
  const uint8_t status[2] = {11, 6};
  bus::put(rec.data(), bus::field(ch, "specific_force_m_per_s2", bus::DType::kFloat64, 3), force);
  bus::put(rec.data(), bus::field(ch, "angular_rate_rad_per_s", bus::DType::kFloat64, 3), rate);
  bus::put(rec.data(), bus::field(ch, "tof_range_m", bus::DType::kFloat64, 2), range);
  bus::put(rec.data(), bus::field(ch, "tof_status", bus::DType::kUInt8, 2), status);
  bus::put(rec.data(), bus::field(ch, "joint_angle_rad", bus::DType::kFloat64, 4), angle);
  feeder.start();
  w.write(rec.data(), rec.size());
  for (int i = 0; i < 200 && feeder.report().updates == 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  feeder.stop();
  CHECK_EQ(feeder.report().updates, 1u);
  drivers::Am4096 enc(r.i2c, {.address = 0x12});
  CHECK(enc.init(bus::monotonic_ns()));
  drivers::EncoderSample s;
  CHECK(enc.read(bus::monotonic_ns(), s) == drivers::ReadResult::kNew);
  CHECK(std::fabs(s.angle_rad - 0.5) < 2 * 3.14159265 / 4096);
}

TEST(servo_bridge_drives_the_pwm_and_trips_when_commands_stop) {
  Robot r;
  hw::FakePwmSysfs fs;
  hw::SysfsPwm left(fs, "/sys/class/pwm", 0, 0), right(fs, "/sys/class/pwm", 0, 1);
  drivers::ServoConfig cfg;
  for (int i = 0; i < 2; ++i) {
    cfg.calibration[i] = {0.0, 500, 3.14159265358979, 2500, 500, 2500};
    cfg.limits[i] = {0.0, 3.14159265358979, 100.0};
  }
  cfg.safe = {drivers::SafeState::kAngle, 0.0};
  drivers::ServoDriver driver({&left, &right}, cfg);
  CHECK(static_cast<bool>(driver.open()));
  driver.start();
  onboard::ServoBridgeConfig bc;
  bc.knee_table_rad = {0.0, 1.0};
  bc.servo_table_rad = {0.0, 1.0};  // knee = servo, to check the pulse directly
  onboard::ServoBridge bridge(driver, r.shm, bc);
  bridge.start();
  auto cmd = r.shm.writer("knee_cmd");
  const auto& kc = cmd.channel();
  std::vector<std::byte> rec(kc.record_size);
  const double target[2] = {0.5, 0.25};
  bus::put(rec.data(), bus::field(kc, "knee_target_rad", bus::DType::kFloat64, 2), target);
  bus::put_one(rec.data(), bus::field(kc, "enable", bus::DType::kBool, 1), true);
  auto servo_r = r.shm.latest_reader("servo_cmd");
  const auto& sc = servo_r.channel();
  std::vector<std::byte> out(sc.record_size);
  // Command at 100 Hz for 0.3 s: the watchdog stays quiet, the pulses follow the calibration.
  for (int i = 0; i < 30; ++i) {
    cmd.write(rec.data(), rec.size());
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  servo_r.read(out.data(), out.size());
  double pulse[2];
  bus::get(out.data(), bus::field(sc, "pulse_us", bus::DType::kFloat64, 2), pulse);
  CHECK(std::fabs(pulse[0] - (500 + 0.5 / 3.14159265358979 * 2000)) < 1.0);
  CHECK(std::fabs(pulse[1] - (500 + 0.25 / 3.14159265358979 * 2000)) < 1.0);
  CHECK(!bus::get_one<bool>(out.data(), bus::field(sc, "watchdog_tripped", bus::DType::kBool, 1)));
  // The controller dies: within the timeout (+ a tick and a publish period) servo_cmd says tripped, safe pulse.
  const int64_t last = bus::monotonic_ns();
  bool tripped = false;
  int64_t seen = 0;
  while (bus::monotonic_ns() - last < 1'000'000'000 && !tripped) {
    servo_r.read(out.data(), out.size());
    tripped = bus::get_one<bool>(out.data(), bus::field(sc, "watchdog_tripped", bus::DType::kBool, 1));
    seen = bus::monotonic_ns() - last;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  CHECK(tripped);
  CHECK(seen < 400'000'000);  // 100 ms + 2 ms tick + 10 ms publish; generous for a loaded machine
  // The knees go to the safe state at the slew limit (0.5 rad at 100 rad/s: 5 ms): look a little later.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  servo_r.read(out.data(), out.size());
  bus::get(out.data(), bus::field(sc, "pulse_us", bus::DType::kFloat64, 2), pulse);
  CHECK(std::fabs(pulse[0] - 500) < 1.0);
  bridge.stop();
  driver.stop();
  CHECK(bridge.report().error.empty());
  CHECK(bridge.report().commands >= 25u);
}

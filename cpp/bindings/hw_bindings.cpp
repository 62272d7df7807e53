// ballu_rt._core.hw: the hardware layer for Python — I²C buses (Linux, emulated with its chips and faults),
// the chips' drivers (for `ballu-rt hw` and tests), PWM outputs (sysfs, the fake sysfs tree, PCA9685), the servo
// core, and the on-board loops (sensor poller, servo bridge, HIL feeder) that run on their own C++ threads.
//
// Python owns every object; an object that refers to another keeps it alive (py::keep_alive), so a poller
// never outlives its bus. Calls that may block (init sequences, joining a thread) release the GIL. Statuses
// of the I/O path come back as strings ("ok", "nack", ...) or health dicts; setup failures (a PWM output that
// cannot be opened, a bad configuration) raise.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <chrono>
#include <thread>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/bus/clock.hpp"
#include "ballu/drivers/am4096.hpp"
#include "ballu/drivers/ism330dhcx.hpp"
#include "ballu/drivers/pca9685.hpp"
#include "ballu/drivers/servo.hpp"
#include "ballu/drivers/vl53l0x.hpp"
#include "ballu/emulated/am4096.hpp"
#include "ballu/emulated/ism330dhcx.hpp"
#include "ballu/emulated/pca9685.hpp"
#include "ballu/emulated/vl53l0x.hpp"
#include "ballu/hw/emulated_i2c.hpp"
#include "ballu/hw/fake_pwm_sysfs.hpp"
#include "ballu/hw/linux_i2c.hpp"
#include "ballu/hw/sysfs_pwm.hpp"
#include "ballu/onboard/hil_feeder.hpp"
#include "ballu/onboard/sensor_poller.hpp"
#include "ballu/onboard/servo_bridge.hpp"

namespace py = pybind11;
using namespace ballu;

namespace {

template <class T>
T get(const py::dict& d, const char* key, T fallback) {
  return d.contains(key) ? d[key].cast<T>() : fallback;
}

[[noreturn]] void raise_os_error(int err, const std::string& what) {
  py::object exc = py::module_::import("builtins").attr("OSError")(err, what);
  PyErr_SetObject(reinterpret_cast<PyObject*>(Py_TYPE(exc.ptr())), exc.ptr());  // FileNotFoundError, ...
  throw py::error_already_set();
}

void check_pwm(const hw::PwmStatus& s) {
  if (!s) raise_os_error(s.error, s.what + ": " + std::strerror(s.error));
}

py::dict health_dict(const drivers::Health& h) {
  py::dict d;
  d["state"] = drivers::to_string(h.state);
  d["reads"] = h.reads;
  d["errors"] = h.errors;
  d["retries"] = h.retries;
  d["reinits"] = h.reinits;
  d["consecutive_errors"] = h.consecutive_errors;
  d["last_good_ns"] = h.last_good_ns;
  d["last_error"] = std::string(h.last_error ? h.last_error : "");
  return d;
}

py::dict summary_dict(const onboard::IntervalSummary& s) {
  py::dict d;
  d["count"] = s.count;
  d["p50_ns"] = s.p50_ns;
  d["p99_ns"] = s.p99_ns;
  d["max_ns"] = s.max_ns;
  d["mean_ns"] = s.mean_ns;
  return d;
}

py::tuple read_regs_py(hw::I2cBus& bus, uint8_t addr, uint8_t reg, size_t n, unsigned attempts) {
  if (n == 0 || n > 256) throw py::value_error("read 1..256 bytes");
  std::string buf(n, '\0');
  hw::TransferResult r;
  {
    py::gil_scoped_release nogil;
    r = hw::read_regs(bus, addr, reg, {reinterpret_cast<uint8_t*>(buf.data()), n}, {.attempts = attempts});
  }
  return py::make_tuple(hw::to_string(r.status), py::bytes(buf));
}

template <class Chip>
Chip* chip_at(hw::EmulatedI2c& bus, uint8_t addr, const char* kind) {
  Chip* found = nullptr;
  bus.with_device(addr, [&](hw::I2cDevice& d) { found = dynamic_cast<Chip*>(&d); });
  if (!found) throw py::value_error(std::string("no emulated ") + kind + " at address " + std::to_string(addr));
  return found;
}

template <class Chip, class F>
void with_chip(hw::EmulatedI2c& bus, uint8_t addr, const char* kind, F&& f) {
  bool ok = false;
  bus.with_device(addr, [&](hw::I2cDevice& d) {
    if (auto* c = dynamic_cast<Chip*>(&d)) {
      f(*c);
      ok = true;
    }
  });
  if (!ok) throw py::value_error(std::string("no emulated ") + kind + " at address " + std::to_string(addr));
}

std::array<double, 3> vec3(const py::sequence& s, const char* what) {
  if (py::len(s) != 3) throw py::value_error(std::string(what) + ": expected 3 values");
  return {s[0].cast<double>(), s[1].cast<double>(), s[2].cast<double>()};
}

onboard::PollerConfig poller_config(const py::dict& d) {
  onboard::PollerConfig c;
  c.imu = get(d, "imu", true);
  c.imu_config.address = get<uint8_t>(d, "imu_address", 0x6A);
  c.imu_config.odr_hz = get(d, "imu_odr_hz", 104.0);
  c.imu_config.accel_full_scale_g = get(d, "imu_accel_full_scale_g", 4);
  c.imu_config.gyro_full_scale_dps = get(d, "imu_gyro_full_scale_dps", 250);
  if (const std::string e = drivers::Ism330dhcx::check(c.imu_config); c.imu && !e.empty()) throw py::value_error("imu: " + e);
  c.imu_divisor = get(d, "imu_divisor", 1u);
  const auto budget = get<uint32_t>(d, "tof_timing_budget_us", 33000);
  for (auto a : get(d, "tof_addresses", std::vector<uint8_t>{})) {
    drivers::TofConfig t;
    t.address = a;
    t.timing_budget_us = budget;
    c.tof.push_back(t);
  }
  c.encoders = get(d, "encoders", true);
  const auto enc = get(d, "encoder_addresses", std::vector<uint8_t>{0x10, 0x11, 0x12, 0x13});
  if (enc.size() != 4) throw py::value_error("encoder_addresses: expected 4");
  for (size_t i = 0; i < 4; ++i) c.encoder_config[i].address = enc[i];
  c.encoder_rate_hz = get(d, "encoder_rate_hz", 200.0);
  if (!(c.encoder_rate_hz > 0)) throw py::value_error("encoder_rate_hz must be > 0");
  const auto zero = get(d, "encoder_zero_rad", std::vector<double>{0, 0, 0, 0});
  if (zero.size() != 4) throw py::value_error("encoder_zero_rad: expected 4");
  for (size_t i = 0; i < 4; ++i) c.encoder_zero_rad[i] = zero[i];
  c.rt_priority = get(d, "rt_priority", 0);
  c.imu_channel = get<std::string>(d, "imu_channel", "imu");
  c.tof_channel = get<std::string>(d, "tof_channel", "tof");
  c.joint_enc_channel = get<std::string>(d, "joint_enc_channel", "joint_enc");
  if (c.imu_channel.empty()) c.imu = false;
  if (c.joint_enc_channel.empty()) c.encoders = false;
  if (c.tof_channel.empty()) c.tof.clear();
  return c;
}

drivers::ServoConfig servo_config(const py::dict& d) {
  drivers::ServoConfig c;
  c.period_us = get(d, "period_us", 20000.0);
  const auto cal = d["calibration"].cast<std::vector<std::tuple<double, double, double, double, double, double>>>();
  const auto lim = d["limits"].cast<std::vector<std::tuple<double, double, double>>>();
  if (cal.size() != 2 || lim.size() != 2) throw py::value_error("calibration and limits: one per servo (2)");
  for (size_t i = 0; i < 2; ++i) {
    auto [aa, pa, ab, pb, lo, hi] = cal[i];
    c.calibration[i] = {aa, pa, ab, pb, lo, hi};
    auto [amin, amax, rate] = lim[i];
    c.limits[i] = {amin, amax, rate};
  }
  const auto safe = get<std::string>(d, "safe_state", "relaxed");
  if (safe == "relaxed" || safe == "angle") {
    c.safe.kind = drivers::SafeState::kAngle;
  } else if (safe == "hold") {
    c.safe.kind = drivers::SafeState::kHold;
  } else if (safe == "limp") {
    c.safe.kind = drivers::SafeState::kLimp;
  } else {
    throw py::value_error("safe_state: relaxed, hold or limp, not '" + safe + "'");
  }
  c.safe.angle_rad = get(d, "safe_angle_rad", 0.0);
  c.watchdog_timeout_ns = get<int64_t>(d, "watchdog_timeout_ns", 100'000'000);
  c.tick_ns = get<int64_t>(d, "tick_ns", 2'000'000);
  if (const std::string e = c.check(); !e.empty()) throw py::value_error("servo configuration: " + e);
  return c;
}

py::dict servo_status_dict(const drivers::ServoStatus& s) {
  py::dict d;
  d["t_ns"] = s.t_ns;
  d["angle_rad"] = py::make_tuple(s.angle_rad[0], s.angle_rad[1]);
  d["pulse_us"] = py::make_tuple(s.pulse_us[0], s.pulse_us[1]);
  d["enabled"] = s.enabled;
  d["watchdog_tripped"] = s.watchdog_tripped;
  d["trips"] = s.trips;
  d["command_seq"] = s.command_seq;
  d["pwm_error"] = s.pwm_error;
  d["pwm_error_what"] = s.pwm_error_what;
  d["pwm_errors"] = s.pwm_errors;
  d["steps"] = s.steps;
  d["rejected"] = s.rejected;
  return d;
}

// A servo driver sent to its safe state on purpose (a node stopping): a command as old as twice the
// watchdog's timeout trips it, exactly as a dead controller would; then the knees are stepped (at the slew
// limit) until they are there, for at most `timeout_s`. Returns whether they got there.
bool go_safe(drivers::ServoDriver& d, double timeout_s) {
  const drivers::ServoConfig& cfg = d.config();
  drivers::ServoStatus st = d.status();
  const int64_t start = bus::monotonic_ns();
  d.command(st.angle_rad, st.enabled, start - 2 * cfg.watchdog_timeout_ns - 1, st.command_seq);
  const int64_t deadline = start + static_cast<int64_t>(timeout_s * 1e9);
  for (;;) {
    const int64_t now = bus::monotonic_ns();
    d.step(now);
    st = d.status();
    bool there = true;
    if (cfg.safe.kind == drivers::SafeState::kAngle) {
      for (int i = 0; i < 2; ++i) {
        const auto& l = cfg.limits[i];
        there &= st.angle_rad[i] == std::clamp(cfg.safe.angle_rad, l.min_angle_rad, l.max_angle_rad);
      }
    } else if (cfg.safe.kind == drivers::SafeState::kLimp) {
      there = !st.enabled;
    }
    if (there && st.pwm_error == 0) return true;
    if (now >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::nanoseconds(cfg.tick_ns));
  }
}

}  // namespace

void bind_hw(py::module_& m) {
  py::class_<hw::I2cBus>(m, "I2cBus", "An I²C bus (combined transactions; statuses, not exceptions)")
      .def("name", [](const hw::I2cBus& b) { return std::string(b.name()); })
      .def("read_regs", &read_regs_py, py::arg("address"), py::arg("register"), py::arg("count"),
           py::arg("attempts") = 1, "write the register, repeated start, read count bytes: (status, bytes)")
      .def("write_regs", [](hw::I2cBus& b, uint8_t addr, uint8_t reg, const py::bytes& data, unsigned attempts) {
            const std::string s = data;
            hw::TransferResult r;
            {
              py::gil_scoped_release nogil;
              r = hw::write_reg(b, addr, reg, {reinterpret_cast<const uint8_t*>(s.data()), s.size()},
                                {.attempts = attempts});
            }
            return std::string(hw::to_string(r.status));
          }, py::arg("address"), py::arg("register"), py::arg("data"), py::arg("attempts") = 1)
      .def("read", [](hw::I2cBus& b, uint8_t addr, size_t n) {
            if (n == 0 || n > 256) throw py::value_error("read 1..256 bytes");
            std::string buf(n, '\0');
            const hw::I2cMsg msg = hw::I2cMsg::read_into({reinterpret_cast<uint8_t*>(buf.data()), n});
            hw::I2cStatus st;
            {
              py::gil_scoped_release nogil;
              st = b.transfer(addr, {&msg, 1});
            }
            return py::make_tuple(hw::to_string(st), py::bytes(buf));
          }, py::arg("address"), py::arg("count"), "a plain read (no register): (status, bytes)");

  py::class_<hw::EmulatedI2c, hw::I2cBus>(m, "EmulatedI2c", "An I²C bus of register-level emulated chips")
      .def(py::init([](uint32_t clock_hz, bool sleep) {
             auto b = std::make_unique<hw::EmulatedI2c>();
             b->set_timing({clock_hz, sleep});
             return b;
           }), py::arg("clock_hz") = 0, py::arg("sleep") = true)
      .def("attach", [](hw::EmulatedI2c& b, const std::string& chip, uint8_t addr) {
            if (addr > 0x7F) throw py::value_error("a 7-bit address, 0..0x7f");
            if (chip == "ism330dhcx") {
              b.attach(addr, std::make_unique<emulated::Ism330dhcx>());
            } else if (chip == "vl53l0x") {
              b.attach(addr, std::make_unique<emulated::Vl53l0x>());
            } else if (chip == "am4096") {
              b.attach(addr, std::make_unique<emulated::Am4096>(addr));
            } else if (chip == "pca9685") {
              b.attach(addr, std::make_unique<emulated::Pca9685>());
            } else {
              throw py::value_error("unknown chip '" + chip + "' (ism330dhcx, vl53l0x, am4096, pca9685)");
            }
          }, py::arg("chip"), py::arg("address"))
      .def("detach", &hw::EmulatedI2c::detach, py::arg("address"))
      .def("present", &hw::EmulatedI2c::present, py::arg("address"))
      .def("set_faults", [](hw::EmulatedI2c& b, uint8_t addr, unsigned nack_next, unsigned timeout_next, bool absent,
                            int stuck_byte, double bit_flip_rate, uint64_t seed) {
            if (stuck_byte < -1 || stuck_byte > 255) throw py::value_error("stuck_byte: -1 (off) or 0..255");
            if (!(bit_flip_rate >= 0 && bit_flip_rate <= 1)) throw py::value_error("bit_flip_rate: 0..1");
            b.set_faults(addr, {nack_next, timeout_next, absent, stuck_byte, bit_flip_rate, seed});
          }, py::arg("address"), py::kw_only(), py::arg("nack_next") = 0, py::arg("timeout_next") = 0,
          py::arg("absent") = false, py::arg("stuck_byte") = -1, py::arg("bit_flip_rate") = 0.0, py::arg("seed") = 1)
      .def("clear_faults", &hw::EmulatedI2c::clear_faults, py::arg("address"))
      .def("feed_imu", [](hw::EmulatedI2c& b, uint8_t addr, const py::sequence& accel, const py::sequence& gyro,
                          double temp_c) {
            const auto a = vec3(accel, "accel"), g = vec3(gyro, "gyro");
            with_chip<emulated::Ism330dhcx>(b, addr, "ISM330DHCX", [&](auto& c) { c.set_physical(a.data(), g.data(), temp_c); });
          }, py::arg("address"), py::arg("specific_force_m_per_s2"), py::arg("angular_rate_rad_per_s"),
          py::arg("temp_c") = 25.0)
      .def("feed_tof", [](hw::EmulatedI2c& b, uint8_t addr, double range_m, uint8_t status) {
            with_chip<emulated::Vl53l0x>(b, addr, "VL53L0X", [&](auto& c) { c.set_range(range_m, status); });
          }, py::arg("address"), py::arg("range_m"), py::arg("device_status") = 11)
      .def("feed_encoder", [](hw::EmulatedI2c& b, uint8_t addr, double angle, bool far, bool close, bool searching) {
            with_chip<emulated::Am4096>(b, addr, "AM4096", [&](auto& c) {
              c.set_angle(angle);
              c.set_magnet(far, close);
              c.set_searching(searching);
            });
          }, py::arg("address"), py::arg("angle_rad"), py::arg("magnet_too_far") = false,
          py::arg("magnet_too_close") = false, py::arg("searching") = false)
      .def("pca9685_pulse_ns", [](hw::EmulatedI2c& b, uint8_t addr, int ch) {
            double v = 0;
            with_chip<emulated::Pca9685>(b, addr, "PCA9685", [&](auto& c) { v = c.pulse_ns(ch); });
            return v;
          }, py::arg("address"), py::arg("channel"))
      .def("pca9685_frequency_hz", [](hw::EmulatedI2c& b, uint8_t addr) {
            double v = 0;
            with_chip<emulated::Pca9685>(b, addr, "PCA9685", [&](auto& c) { v = c.frequency_hz(); });
            return v;
          }, py::arg("address"))
      .def("imu_registers", [](hw::EmulatedI2c& b, uint8_t addr) {
            std::string out;
            with_chip<emulated::Ism330dhcx>(b, addr, "ISM330DHCX", [&](auto& c) {
              out.assign(reinterpret_cast<const char*>(c.registers()), 128);
            });
            return py::bytes(out);
          }, py::arg("address"))
      .def_property_readonly("transactions", &hw::EmulatedI2c::transactions)
      .def_property_readonly("bus_busy_ns", &hw::EmulatedI2c::bus_busy_ns)
      .def("wire_ns", &hw::EmulatedI2c::wire_ns, py::arg("bytes"));

  py::class_<hw::LinuxI2c, hw::I2cBus>(m, "LinuxI2c", "/dev/i2c-N (I2C_RDWR)")
      .def(py::init([](const std::string& path) {
             std::string error;
             auto b = hw::LinuxI2c::open(path, &error);
             if (!b) raise_os_error(errno ? errno : ENODEV, error);
             return b;
           }), py::arg("path"))
      .def_property_readonly("last_errno", &hw::LinuxI2c::last_errno);
  m.def("status_from_errno", [](int e) { return std::string(hw::to_string(hw::status_from_errno(e))); });

  // -- drivers (tools and tests; the poller owns its own) -------------------------------------------------
  py::class_<drivers::Ism330dhcx>(m, "Ism330dhcx")
      .def(py::init([](hw::I2cBus& b, uint8_t address, double odr_hz, int accel_fs, int gyro_fs) {
             drivers::ImuConfig c;
             c.address = address;
             c.odr_hz = odr_hz;
             c.accel_full_scale_g = accel_fs;
             c.gyro_full_scale_dps = gyro_fs;
             if (const std::string e = drivers::Ism330dhcx::check(c); !e.empty()) throw py::value_error(e);
             return std::make_unique<drivers::Ism330dhcx>(b, c);
           }), py::arg("bus"), py::kw_only(), py::arg("address") = 0x6A, py::arg("odr_hz") = 104.0,
           py::arg("accel_full_scale_g") = 4, py::arg("gyro_full_scale_dps") = 250, py::keep_alive<1, 2>())
      .def("init", [](drivers::Ism330dhcx& d) { py::gil_scoped_release nogil; return d.init(bus::monotonic_ns()); })
      .def("read", [](drivers::Ism330dhcx& d) -> py::object {
            drivers::ImuSample s;
            drivers::ReadResult r;
            {
              py::gil_scoped_release nogil;
              r = d.read(bus::monotonic_ns(), s);
            }
            if (r != drivers::ReadResult::kNew) return py::none();
            py::dict o;
            o["t_ns"] = s.t_ns;
            o["accel_m_per_s2"] = py::make_tuple(s.accel_m_per_s2[0], s.accel_m_per_s2[1], s.accel_m_per_s2[2]);
            o["gyro_rad_per_s"] = py::make_tuple(s.gyro_rad_per_s[0], s.gyro_rad_per_s[1], s.gyro_rad_per_s[2]);
            o["temp_c"] = s.temp_c;
            o["status"] = s.status;
            return o;
          }, "one sample, or None (no new data, or an error: see health())")
      .def("health", [](const drivers::Ism330dhcx& d) { return health_dict(d.health()); });

  py::class_<drivers::Vl53l0x>(m, "Vl53l0x")
      .def(py::init([](hw::I2cBus& b, uint8_t address, uint32_t budget_us) {
             drivers::TofConfig c;
             c.address = address;
             c.timing_budget_us = budget_us;
             return std::make_unique<drivers::Vl53l0x>(b, c);
           }), py::arg("bus"), py::kw_only(), py::arg("address") = 0x29, py::arg("timing_budget_us") = 33000,
           py::keep_alive<1, 2>())
      .def("init", [](drivers::Vl53l0x& d) { py::gil_scoped_release nogil; return d.init(bus::monotonic_ns()); })
      .def("read", [](drivers::Vl53l0x& d) -> py::object {
            drivers::TofSample s;
            drivers::ReadResult r;
            {
              py::gil_scoped_release nogil;
              r = d.read(bus::monotonic_ns(), s);
            }
            if (r != drivers::ReadResult::kNew) return py::none();
            py::dict o;
            o["t_ns"] = s.t_ns;
            o["range_status"] = s.range_status;
            o["range_m"] = s.range_m;
            return o;
          })
      .def("health", [](const drivers::Vl53l0x& d) { return health_dict(d.health()); });

  py::class_<drivers::Am4096>(m, "Am4096")
      .def(py::init([](hw::I2cBus& b, uint8_t address) {
             drivers::EncoderConfig c;
             c.address = address;
             return std::make_unique<drivers::Am4096>(b, c);
           }), py::arg("bus"), py::kw_only(), py::arg("address") = 0x10, py::keep_alive<1, 2>())
      .def("init", [](drivers::Am4096& d) { py::gil_scoped_release nogil; return d.init(bus::monotonic_ns()); })
      .def("read", [](drivers::Am4096& d) -> py::object {
            drivers::EncoderSample s;
            drivers::ReadResult r;
            {
              py::gil_scoped_release nogil;
              r = d.read(bus::monotonic_ns(), s);
            }
            if (r != drivers::ReadResult::kNew) return py::none();
            py::dict o;
            o["t_ns"] = s.t_ns;
            o["counts"] = s.counts;
            o["angle_rad"] = s.angle_rad;
            o["valid"] = s.valid;
            o["srch"] = s.srch;
            o["magnet_too_far"] = s.magnet_too_far;
            o["magnet_too_close"] = s.magnet_too_close;
            return o;
          })
      .def("health", [](const drivers::Am4096& d) { return health_dict(d.health()); });

  // -- PWM --------------------------------------------------------------------------------------------------
  py::class_<hw::PwmOutput>(m, "PwmOutput", "One servo's PWM output")
      .def("name", &hw::PwmOutput::name)
      .def("open", [](hw::PwmOutput& o, uint64_t period_ns) { check_pwm(o.open(period_ns)); }, py::arg("period_ns"))
      .def("set_pulse", [](hw::PwmOutput& o, uint64_t ns) { check_pwm(o.set_pulse(ns)); }, py::arg("pulse_ns"))
      .def("enable", [](hw::PwmOutput& o, bool on) { check_pwm(o.enable(on)); }, py::arg("on"));
  py::class_<hw::SysfsFiles>(m, "SysfsFiles");
  py::class_<hw::PosixSysfsFiles, hw::SysfsFiles>(m, "PosixSysfsFiles").def(py::init<>());
  py::class_<hw::FakePwmSysfs, hw::SysfsFiles>(m, "FakePwmSysfs", "An in-memory /sys/class/pwm with the kernel's rules")
      .def(py::init([](int chips, int npwm, double permission_delay_s, const std::string& root) {
             hw::FakePwmOptions o;
             o.chips = chips;
             o.npwm = npwm;
             o.permission_delay_ns = static_cast<int64_t>(permission_delay_s * 1e9);
             o.root = root;
             return std::make_unique<hw::FakePwmSysfs>(o);
           }), py::kw_only(), py::arg("chips") = 1, py::arg("npwm") = 2, py::arg("permission_delay_s") = 0.0,
           py::arg("root") = "/sys/class/pwm")
      .def("write", [](hw::FakePwmSysfs& f, const std::string& path, const std::string& text) { return f.write(path, text); },
           "write a file as a process would: 0 or the errno")
      .def("read", [](hw::FakePwmSysfs& f, const std::string& path) -> py::object {
            std::string out;
            const int e = f.read(path, out);
            if (e) raise_os_error(e, path + ": " + std::strerror(e));
            return py::str(out);
          })
      .def("exists", &hw::FakePwmSysfs::exists)
      .def("channel_state", [](const hw::FakePwmSysfs& f, int chip, int ch) {
            const hw::FakePwmChannel c = f.channel_state(chip, ch);
            py::dict d;
            d["exported"] = c.exported;
            d["period_ns"] = c.period_ns;
            d["duty_ns"] = c.duty_ns;
            d["enabled"] = c.enabled;
            d["inversed"] = c.inversed;
            return d;
          }, py::arg("chip"), py::arg("channel"))
      .def("history", [](const hw::FakePwmSysfs& f) {
            py::list out;
            for (const auto& e : f.history()) {
              out.append(py::make_tuple(e.t_ns, e.chip, e.channel, hw::to_string(e.kind), e.value));
            }
            return out;
          }, "(t_ns, chip, channel, kind, value) of every accepted change")
      .def("clear_history", &hw::FakePwmSysfs::clear_history)
      .def("fail_writes", &hw::FakePwmSysfs::fail_writes, py::arg("chip"), py::arg("channel"), py::arg("errno"),
           py::arg("count"))
      .def("mirror_to", &hw::FakePwmSysfs::mirror_to, py::arg("dir"))
      .def_property_readonly("writes", &hw::FakePwmSysfs::writes);
  py::class_<hw::SysfsPwm, hw::PwmOutput>(m, "SysfsPwm", "A Linux sysfs PWM channel")
      .def(py::init([](hw::SysfsFiles& files, const std::string& root, int chip, int channel) {
             return std::make_unique<hw::SysfsPwm>(files, root, chip, channel);
           }), py::arg("files"), py::arg("root"), py::arg("chip"), py::arg("channel"), py::keep_alive<1, 2>())
      .def("close", [](hw::SysfsPwm& p) { check_pwm(p.close()); })
      .def_property_readonly("is_open", &hw::SysfsPwm::is_open)
      .def_property_readonly("pulse_ns", &hw::SysfsPwm::pulse_ns)
      .def_property_readonly("period_ns", &hw::SysfsPwm::period_ns);
  py::class_<drivers::Pca9685>(m, "Pca9685")
      .def(py::init([](hw::I2cBus& b, uint8_t address) {
             drivers::Pca9685Config c;
             c.address = address;
             return std::make_unique<drivers::Pca9685>(b, c);
           }), py::arg("bus"), py::arg("address") = 0x40, py::keep_alive<1, 2>())
      .def("init", [](drivers::Pca9685& p, double hz) { check_pwm(p.init(hz)); }, py::arg("frequency_hz"))
      .def("frequency_hz", &drivers::Pca9685::frequency_hz)
      .def("health", [](const drivers::Pca9685& p) { return health_dict(p.health()); });
  py::class_<drivers::Pca9685Channel, hw::PwmOutput>(m, "Pca9685Pwm", "One PCA9685 channel as a PWM output")
      .def(py::init<drivers::Pca9685&, int>(), py::arg("chip"), py::arg("channel"), py::keep_alive<1, 2>());

  // -- the servo core ---------------------------------------------------------------------------------------
  py::class_<drivers::ServoCalibration>(m, "ServoCalibration", "Servo angle ↔ pulse width, from two points")
      .def(py::init([](double aa, double pa, double ab, double pb, double lo, double hi) {
             drivers::ServoCalibration c{aa, pa, ab, pb, lo, hi};
             if (const std::string e = c.check(); !e.empty()) throw py::value_error(e);
             return c;
           }), py::arg("angle_a_rad"), py::arg("pulse_a_us"), py::arg("angle_b_rad"), py::arg("pulse_b_us"),
           py::arg("min_pulse_us") = 500.0, py::arg("max_pulse_us") = 2500.0)
      .def("pulse_us", &drivers::ServoCalibration::pulse_us, py::arg("angle_rad"))
      .def("angle_rad", &drivers::ServoCalibration::angle_rad, py::arg("pulse_us"));
  py::class_<drivers::ServoDriver>(m, "ServoDriver", "Two servos: calibration, limits, watchdog, its own thread")
      .def(py::init([](const std::vector<hw::PwmOutput*>& outs, const py::dict& cfg) {
             if (outs.size() != 2 || !outs[0] || !outs[1]) throw py::value_error("two PWM outputs (left, right)");
             return std::make_unique<drivers::ServoDriver>(std::array<hw::PwmOutput*, 2>{outs[0], outs[1]},
                                                           servo_config(cfg));
           }), py::arg("outputs"), py::arg("config"), py::keep_alive<1, 2>())
      .def("open", [](drivers::ServoDriver& d) {
            hw::PwmStatus s;
            {
              py::gil_scoped_release nogil;
              s = d.open();
            }
            check_pwm(s);
          })
      .def("start", &drivers::ServoDriver::start, py::call_guard<py::gil_scoped_release>())
      .def("stop", &drivers::ServoDriver::stop, py::call_guard<py::gil_scoped_release>())
      .def("command", [](drivers::ServoDriver& d, std::array<double, 2> target, bool enable, int64_t t_ns, uint64_t seq) {
            d.command(target.data(), enable, t_ns, seq);
          }, py::arg("target_rad"), py::arg("enable"), py::arg("command_t_ns"), py::arg("seq"))
      .def("step", &drivers::ServoDriver::step, py::arg("now_ns"), py::call_guard<py::gil_scoped_release>())
      .def("status", [](const drivers::ServoDriver& d) { return servo_status_dict(d.status()); })
      .def("go_safe", &go_safe, py::arg("timeout_s") = 1.0, py::call_guard<py::gil_scoped_release>(),
           "trip the watchdog now (a node stopping) and step until the knees are in the safe state (at the "
           "slew limit), at most timeout_s; True when they got there");

  // -- the on-board loops -----------------------------------------------------------------------------------
  py::class_<onboard::SensorPoller>(m, "SensorPoller", "The sensor poller's thread (sensor_poller.hpp)")
      .def(py::init([](hw::I2cBus& i2c, const bus::Bus& b, const py::dict& cfg) {
             return std::make_unique<onboard::SensorPoller>(i2c, b, poller_config(cfg));
           }), py::arg("i2c"), py::arg("bus"), py::arg("config"), py::keep_alive<1, 2>(), py::keep_alive<1, 3>())
      .def("init", &onboard::SensorPoller::init, py::call_guard<py::gil_scoped_release>())
      .def("start", &onboard::SensorPoller::start)
      .def("stop", &onboard::SensorPoller::stop, py::call_guard<py::gil_scoped_release>())
      .def_property_readonly("running", &onboard::SensorPoller::running)
      .def("report", [](const onboard::SensorPoller& p) {
            const onboard::PollerReport r = p.report();
            py::dict d;
            d["running"] = r.running;
            d["error"] = r.error;
            d["realtime"] = r.realtime;
            d["realtime_note"] = r.realtime_note;
            d["loops"] = r.loops;
            py::list sensors;
            for (const auto& s : r.sensors) {
              py::dict o;
              o["name"] = s.name;
              o["state"] = drivers::to_string(s.state);
              o["reads"] = s.reads;
              o["errors"] = s.errors;
              o["retries"] = s.retries;
              o["reinits"] = s.reinits;
              o["samples"] = s.samples;
              o["not_ready"] = s.not_ready;
              o["last_good_ns"] = s.last_good_ns;
              o["last_error"] = s.last_error;
              o["rate_hz"] = s.rate_hz;
              o["period"] = summary_dict(s.period);
              sensors.append(o);
            }
            d["sensors"] = sensors;
            return d;
          });
  py::class_<onboard::HilFeeder>(m, "HilFeeder", "Feeds hil_sensors records into the emulated chips")
      .def(py::init([](hw::EmulatedI2c& i2c, const bus::Bus& b, const std::string& channel, const py::dict& cfg) {
             onboard::HilFeederConfig c;
             c.imu_address = get<uint8_t>(cfg, "imu_address", 0x6A);
             c.tof_addresses = get(cfg, "tof_addresses", std::vector<uint8_t>{0x29, 0x30});
             const auto enc = get(cfg, "encoder_addresses", std::vector<uint8_t>{0x10, 0x11, 0x12, 0x13});
             if (enc.size() != 4) throw py::value_error("encoder_addresses: expected 4");
             for (size_t i = 0; i < 4; ++i) c.encoder_addresses[i] = enc[i];
             return std::make_unique<onboard::HilFeeder>(i2c, b, channel, c);
           }), py::arg("i2c"), py::arg("bus"), py::arg("channel"), py::arg("config"), py::keep_alive<1, 2>(),
           py::keep_alive<1, 3>())
      .def("start", &onboard::HilFeeder::start, py::call_guard<py::gil_scoped_release>())
      .def("stop", &onboard::HilFeeder::stop, py::call_guard<py::gil_scoped_release>())
      .def("report", [](const onboard::HilFeeder& f) {
            const onboard::HilFeederReport r = f.report();
            py::dict d;
            d["running"] = r.running;
            d["error"] = r.error;
            d["updates"] = r.updates;
            d["last_sim_time_ns"] = r.last_sim_time_ns;
            return d;
          });
  py::class_<onboard::ServoBridge>(m, "ServoBridge", "knee_cmd → the servo driver → servo_cmd, on its own thread")
      .def(py::init([](drivers::ServoDriver& d, const bus::Bus& b, const py::dict& cfg) {
             onboard::ServoBridgeConfig c;
             c.knee_cmd_channel = get<std::string>(cfg, "knee_cmd_channel", "knee_cmd");
             c.servo_cmd_channel = get<std::string>(cfg, "servo_cmd_channel", "servo_cmd");
             c.knee_table_rad = get(cfg, "knee_table_rad", std::vector<double>{});
             c.servo_table_rad = get(cfg, "servo_table_rad", std::vector<double>{});
             c.publish_every_ns = get<int64_t>(cfg, "publish_every_ns", 10'000'000);
             c.rt_priority = get(cfg, "rt_priority", 0);
             return std::make_unique<onboard::ServoBridge>(d, b, c);
           }), py::arg("driver"), py::arg("bus"), py::arg("config"), py::keep_alive<1, 2>(), py::keep_alive<1, 3>())
      .def("start", &onboard::ServoBridge::start)
      .def("stop", &onboard::ServoBridge::stop, py::call_guard<py::gil_scoped_release>())
      .def("servo_angle", &onboard::ServoBridge::servo_angle, py::arg("knee_rad"))
      .def("report", [](const onboard::ServoBridge& s) {
            const onboard::ServoBridgeReport r = s.report();
            py::dict d;
            d["running"] = r.running;
            d["error"] = r.error;
            d["realtime"] = r.realtime;
            d["realtime_note"] = r.realtime_note;
            d["commands"] = r.commands;
            d["published"] = r.published;
            d["last_command_ns"] = r.last_command_ns;
            d["command_to_publish"] = summary_dict(r.command_to_publish);
            return d;
          });
}

// sysfs PWM: the fake tree's kernel rules (export/unexport, duty <= period, parsing, enable, polarity, the
// udev permission delay), SysfsPwm's write order and retries against it, ownership of a channel between two
// SysfsPwm, PosixSysfsFiles against regular files, and the fake's write-through mirror.
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "ballu/hw/fake_pwm_sysfs.hpp"
#include "ballu/hw/sysfs_pwm.hpp"
#include "check.hpp"

using namespace ballu::hw;

namespace {

const std::string R = "/sys/class/pwm";
const std::string C0 = R + "/pwmchip0";
const std::string P0 = C0 + "/pwm0";
constexpr int64_t kMs = 1'000'000;

// A fake clock shared by the tree and the driver: the driver's sleep advances it.
struct FakeTime {
  int64_t t = 1'000 * kMs;
  int sleeps = 0;
  SysfsPwmTiming timing() {
    SysfsPwmTiming tm;
    tm.clock = [this] { return t; };
    tm.sleep = [this](int64_t ns) {
      t += ns;
      ++sleeps;
    };
    return tm;
  }
  FakePwmSysfs::Clock clock() {
    return [this] { return t; };
  }
};

std::string read_str(SysfsFiles& f, const std::string& path) {
  std::string s;
  return f.read(path, s) == 0 ? s : "<err>";
}

std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p);
  std::string s;
  std::getline(f, s);
  return s;
}

}  // namespace

TEST(fake_export_unexport_rules) {
  FakePwmSysfs fs;
  CHECK(fs.exists(C0 + "/export"));
  CHECK(!fs.exists(P0));
  CHECK_EQ(read_str(fs, C0 + "/npwm"), std::string("2\n"));
  CHECK_EQ(fs.write(P0 + "/period", "100"), ENOENT);  // not exported
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK(fs.exists(P0));
  CHECK(fs.exists(P0 + "/duty_cycle"));
  CHECK_EQ(fs.write(C0 + "/export", "0\n"), EBUSY);  // exported twice
  CHECK_EQ(fs.write(C0 + "/export", "2"), EINVAL);   // npwm = 2
  CHECK_EQ(fs.write(C0 + "/export", "-1"), EINVAL);
  CHECK_EQ(fs.write(C0 + "/export", "zero"), EINVAL);
  CHECK_EQ(fs.write(R + "/pwmchip1/export", "0"), ENOENT);  // one chip
  CHECK_EQ(fs.write(C0 + "/unexport", "1"), EINVAL);        // not exported
  CHECK_EQ(fs.write(C0 + "/npwm", "4"), EACCES);
  const FakePwmChannel s = fs.channel_state(0, 0);
  CHECK(s.exported);
  CHECK_EQ(s.period_ns, 0u);
  CHECK_EQ(s.duty_ns, 0u);
  CHECK(!s.enabled);
  CHECK_EQ(read_str(fs, P0 + "/polarity"), std::string("normal\n"));
  CHECK_EQ(fs.write(C0 + "/unexport", "0"), 0);
  CHECK(!fs.exists(P0));
  CHECK_EQ(fs.write(C0 + "/unexport", "0"), EINVAL);
}

TEST(fake_duty_period_rules) {
  FakePwmSysfs fs;
  CHECK_EQ(fs.write(C0 + "/export", "1"), 0);
  const std::string P1 = C0 + "/pwm1";
  CHECK_EQ(fs.write(P1 + "/duty_cycle", "1"), EINVAL);  // > period 0
  CHECK_EQ(fs.write(P1 + "/period", "20000000"), 0);
  CHECK_EQ(fs.write(P1 + "/duty_cycle", "20000001"), EINVAL);
  CHECK_EQ(fs.write(P1 + "/duty_cycle", "20000000\n"), 0);  // duty == period is fine
  CHECK_EQ(fs.write(P1 + "/duty_cycle", "1500000"), 0);
  CHECK_EQ(fs.write(P1 + "/period", "1000000"), EINVAL);  // below the duty: write duty first
  CHECK_EQ(fs.channel_state(0, 1).period_ns, 20000000u);
  CHECK_EQ(fs.write(P1 + "/period", "1500000"), 0);
  // Not numbers.
  CHECK_EQ(fs.write(P1 + "/period", ""), EINVAL);
  CHECK_EQ(fs.write(P1 + "/period", "12ms"), EINVAL);
  CHECK_EQ(fs.write(P1 + "/period", "-5"), EINVAL);
  CHECK_EQ(fs.write(P1 + "/duty_cycle", " 1"), EINVAL);
  CHECK_EQ(fs.write(P1 + "/duty_cycle", "1.5"), EINVAL);
  const FakePwmChannel s = fs.channel_state(0, 1);
  CHECK_EQ(s.period_ns, 1500000u);
  CHECK_EQ(s.duty_ns, 1500000u);
}

TEST(fake_enable_and_polarity_rules) {
  FakePwmSysfs fs;
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/enable", "1"), EINVAL);  // no period yet (unverified kernel behaviour)
  CHECK_EQ(fs.write(P0 + "/enable", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), 0);
  CHECK_EQ(fs.write(P0 + "/enable", "2"), EINVAL);
  CHECK_EQ(fs.write(P0 + "/enable", "on"), EINVAL);
  CHECK_EQ(fs.write(P0 + "/polarity", "upside-down"), EINVAL);
  CHECK_EQ(fs.write(P0 + "/polarity", "inversed\n"), 0);
  CHECK_EQ(fs.write(P0 + "/enable", "1\n"), 0);
  CHECK(fs.channel_state(0, 0).enabled);
  CHECK_EQ(fs.write(P0 + "/polarity", "normal"), EBUSY);  // while enabled
  CHECK_EQ(fs.write(P0 + "/polarity", "inversed"), 0);    // no change: fine
  CHECK_EQ(read_str(fs, P0 + "/enable"), std::string("1\n"));
  CHECK_EQ(fs.write(P0 + "/enable", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/polarity", "normal"), 0);
  CHECK(!fs.channel_state(0, 0).inversed);
}

TEST(fake_permission_delay_after_export) {
  FakeTime ft;
  FakePwmOptions o;
  o.permission_delay_ns = 50 * kMs;
  FakePwmSysfs fs(o, ft.clock());
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), EACCES);
  CHECK_EQ(read_str(fs, P0 + "/period"), std::string("0\n"));  // reading is allowed (0644)
  ft.t += 49 * kMs;
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), EACCES);
  ft.t += 1 * kMs;
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), 0);
}

TEST(fake_history_records_times) {
  FakeTime ft;
  FakePwmSysfs fs({}, ft.clock());
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), 0);
  ft.t += 5 * kMs;
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "1500000"), 0);
  ft.t += 5 * kMs;
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "3000000000"), EINVAL);  // refused: not recorded
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "1000000"), 0);
  const auto d = fs.history(0, 0, FakePwmEvent::kDuty);
  CHECK_EQ(d.size(), 2u);
  CHECK_EQ(d[0].value, 1500000u);
  CHECK_EQ(d[0].t_ns, 1'005 * kMs);
  CHECK_EQ(d[1].value, 1000000u);
  CHECK_EQ(d[1].t_ns, 1'010 * kMs);
  CHECK_EQ(fs.history().size(), 4u);  // export, period, 2 duties
  CHECK_EQ(std::string(to_string(fs.history()[0].kind)), std::string("export"));
}

TEST(fake_injected_write_errors) {
  FakePwmSysfs fs;
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/period", "20000000"), 0);
  fs.fail_writes(0, 0, EIO, 2);
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "1000"), EIO);
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "1000"), EIO);
  CHECK_EQ(fs.channel_state(0, 0).duty_ns, 0u);
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "1000"), 0);
}

TEST(driver_open_fresh_channel) {
  FakeTime ft;
  FakePwmSysfs fs({}, ft.clock());
  SysfsPwm pwm(fs, R, 0, 1, ft.timing());
  CHECK_EQ(pwm.name(), std::string("pwmchip0/pwm1"));
  CHECK_EQ(pwm.set_pulse(1000).error, EINVAL);  // not open
  const PwmStatus st = pwm.open(20'000'000);
  CHECK(bool(st));
  CHECK(pwm.is_open());
  FakePwmChannel s = fs.channel_state(0, 1);
  CHECK(s.exported);
  CHECK_EQ(s.period_ns, 20'000'000u);
  CHECK_EQ(s.duty_ns, 0u);
  CHECK(!s.enabled);
  CHECK(!s.inversed);
  CHECK(bool(pwm.set_pulse(1'500'000)));
  CHECK(bool(pwm.enable(true)));
  s = fs.channel_state(0, 1);
  CHECK_EQ(s.duty_ns, 1'500'000u);
  CHECK(s.enabled);
  // A pulse longer than the period: EINVAL, nothing written, nothing clamped.
  const uint64_t writes = fs.writes();
  const PwmStatus bad = pwm.set_pulse(20'000'001);
  CHECK_EQ(bad.error, EINVAL);
  CHECK(!bad.what.empty());
  CHECK_EQ(fs.writes(), writes);
  CHECK_EQ(fs.channel_state(0, 1).duty_ns, 1'500'000u);
  CHECK(bool(pwm.close()));
  s = fs.channel_state(0, 1);
  CHECK(!s.exported);
  CHECK(!pwm.is_open());
  // The recorded sequence: export, period, duty, enable 1, enable 0, unexport.
  const auto h = fs.history();
  std::vector<FakePwmEvent::Kind> kinds;
  for (const auto& e : h) kinds.push_back(e.kind);
  const std::vector<FakePwmEvent::Kind> want = {FakePwmEvent::kExport, FakePwmEvent::kPeriod, FakePwmEvent::kDuty,
                                                FakePwmEvent::kEnable, FakePwmEvent::kEnable,
                                                FakePwmEvent::kUnexport};
  CHECK(kinds == want);
}

TEST(driver_write_order_growing_and_shrinking) {
  FakePwmSysfs fs;
  SysfsPwm pwm(fs, R, 0, 0);
  CHECK(bool(pwm.open(20'000'000)));
  CHECK(bool(pwm.configure(20'000'000, 3'000'000)));
  // Shrinking below the current duty: a period-first write would be refused.
  CHECK_EQ(fs.write(P0 + "/period", "2000000"), EINVAL);
  fs.clear_history();
  CHECK(bool(pwm.configure(2'000'000, 1'000'000)));
  auto h = fs.history();
  CHECK_EQ(h.size(), 2u);
  if (h.size() == 2) {
    CHECK_EQ(int(h[0].kind), int(FakePwmEvent::kDuty));
    CHECK_EQ(h[0].value, 1'000'000u);
    CHECK_EQ(int(h[1].kind), int(FakePwmEvent::kPeriod));
    CHECK_EQ(h[1].value, 2'000'000u);
  }
  // Growing with a duty above the old period: a duty-first write would be refused.
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "5000000"), EINVAL);
  fs.clear_history();
  CHECK(bool(pwm.configure(40'000'000, 5'000'000)));
  h = fs.history();
  CHECK_EQ(h.size(), 2u);
  if (h.size() == 2) {
    CHECK_EQ(int(h[0].kind), int(FakePwmEvent::kPeriod));
    CHECK_EQ(h[0].value, 40'000'000u);
    CHECK_EQ(int(h[1].kind), int(FakePwmEvent::kDuty));
    CHECK_EQ(h[1].value, 5'000'000u);
  }
  CHECK_EQ(pwm.period_ns(), 40'000'000u);
  CHECK_EQ(pwm.pulse_ns(), 5'000'000u);
  CHECK_EQ(pwm.configure(1000, 1001).error, EINVAL);
  const FakePwmChannel s = fs.channel_state(0, 0);
  CHECK_EQ(s.period_ns, 40'000'000u);
  CHECK_EQ(s.duty_ns, 5'000'000u);
}

TEST(driver_adopts_an_exported_channel) {
  // A run that died left pwm0 exported, enabled, inversed, with a 10 ms period and a 5 ms duty.
  FakePwmSysfs fs;
  CHECK_EQ(fs.write(C0 + "/export", "0"), 0);
  CHECK_EQ(fs.write(P0 + "/period", "10000000"), 0);
  CHECK_EQ(fs.write(P0 + "/duty_cycle", "5000000"), 0);
  CHECK_EQ(fs.write(P0 + "/polarity", "inversed"), 0);
  CHECK_EQ(fs.write(P0 + "/enable", "1"), 0);
  SysfsPwm pwm(fs, R, 0, 0);
  const PwmStatus st = pwm.open(2'000'000);  // shrinks below the old duty
  CHECK(bool(st));
  const FakePwmChannel s = fs.channel_state(0, 0);
  CHECK_EQ(s.period_ns, 2'000'000u);
  CHECK_EQ(s.duty_ns, 0u);
  CHECK(!s.inversed);
  CHECK(!s.enabled);  // disabled to change the polarity
}

TEST(driver_waits_for_udev_permissions) {
  FakeTime ft;
  FakePwmOptions o;
  o.permission_delay_ns = 300 * kMs;
  FakePwmSysfs fs(o, ft.clock());
  SysfsPwm pwm(fs, R, 0, 0, ft.timing());
  const int64_t t0 = ft.t;
  CHECK(bool(pwm.open(20'000'000)));
  CHECK(ft.t - t0 >= 300 * kMs);
  CHECK(ft.t - t0 <= 320 * kMs);
  CHECK_EQ(ft.sleeps, 30);
  const auto p = fs.history(0, 0, FakePwmEvent::kPeriod);
  CHECK_EQ(p.size(), 1u);
  if (!p.empty()) CHECK(p[0].t_ns - t0 >= 300 * kMs);
  // After open, EACCES is an error, not retried.
  fs.fail_writes(0, 0, EACCES, 1);
  const int sleeps = ft.sleeps;
  CHECK_EQ(pwm.set_pulse(1000).error, EACCES);
  CHECK_EQ(ft.sleeps, sleeps);
}

TEST(driver_permission_wait_is_bounded) {
  FakeTime ft;
  FakePwmOptions o;
  o.permission_delay_ns = 5'000 * kMs;  // udev never comes (within the 1 s budget)
  FakePwmSysfs fs(o, ft.clock());
  SysfsPwm pwm(fs, R, 0, 0, ft.timing());
  const int64_t t0 = ft.t;
  const PwmStatus st = pwm.open(20'000'000);
  CHECK_EQ(st.error, EACCES);
  CHECK(st.what.find("pwm0/") != std::string::npos);
  CHECK(ft.t - t0 >= 1'000 * kMs);
  CHECK(ft.t - t0 <= 1'020 * kMs);
  CHECK(!pwm.is_open());
  // Later (udev done), open again: export says EBUSY, the directory exists: adopted.
  ft.t += 5'000 * kMs;
  CHECK(bool(pwm.open(20'000'000)));
  CHECK_EQ(fs.channel_state(0, 0).period_ns, 20'000'000u);
}

TEST(driver_export_errors_are_reported) {
  FakePwmSysfs fs;
  SysfsPwm bad_channel(fs, R, 0, 7);
  const PwmStatus st = bad_channel.open(20'000'000);
  CHECK_EQ(st.error, EINVAL);
  CHECK_EQ(st.what, "write " + C0 + "/export");
  CHECK_EQ(st.what.substr(0, 6), std::string("write "));
  SysfsPwm bad_chip(fs, R, 3, 0);
  CHECK_EQ(bad_chip.open(20'000'000).error, ENOENT);
  SysfsPwm zero(fs, R, 0, 0);
  CHECK_EQ(zero.open(0).error, EINVAL);
}

// A channel another kernel user holds (pwm-backlight, ...): export says EBUSY but no pwmM directory exists.
struct HeldByKernel : SysfsFiles {
  FakePwmSysfs inner;
  int write(const std::string& path, std::string_view text) override {
    if (path == C0 + "/export") return EBUSY;
    return inner.write(path, text);
  }
  int read(const std::string& path, std::string& out) override { return inner.read(path, out); }
  bool exists(const std::string& path) override { return inner.exists(path); }
};

TEST(export_ebusy_without_directory_is_an_error) {
  HeldByKernel f;
  SysfsPwm pwm(f, R, 0, 0);
  const PwmStatus st = pwm.open(20'000'000);
  CHECK_EQ(st.error, EBUSY);
  CHECK_EQ(st.what, "write " + C0 + "/export");
  CHECK(!pwm.is_open());
  FakePwmSysfs fs;  // released from the registry: another tree's pwm0 at the same path can be opened
  SysfsPwm other(fs, R, 0, 0);
  CHECK(bool(other.open(20'000'000)));
}

TEST(two_drivers_for_one_channel) {
  FakePwmSysfs fs;
  SysfsPwm a(fs, R, 0, 0);
  SysfsPwm b(fs, R + "/", 0, 0);  // the same channel, spelled with a trailing slash
  SysfsPwm other(fs, R, 0, 1);
  CHECK(bool(a.open(20'000'000)));
  const PwmStatus st = b.open(20'000'000);
  CHECK_EQ(st.error, EBUSY);
  CHECK(!b.is_open());
  CHECK(bool(other.open(20'000'000)));  // the other channel is free
  CHECK(bool(a.set_pulse(1'000'000)));
  CHECK_EQ(fs.channel_state(0, 0).duty_ns, 1'000'000u);  // b did not touch it
  CHECK(bool(a.close()));
  CHECK(bool(b.open(20'000'000)));  // released: b may have it now
  CHECK(b.is_open());
}

TEST(destructor_closes) {
  FakePwmSysfs fs;
  {
    SysfsPwm pwm(fs, R, 0, 0);
    CHECK(bool(pwm.open(20'000'000)));
    CHECK(bool(pwm.set_pulse(1'000'000)));
    CHECK(bool(pwm.enable(true)));
  }
  CHECK(!fs.channel_state(0, 0).exported);
  SysfsPwm again(fs, R, 0, 0);
  CHECK(bool(again.open(20'000'000)));
}

TEST(posix_files_on_regular_files) {
  namespace fsys = std::filesystem;
  char tmpl[] = "/tmp/ballu-sysfs-XXXXXX";
  const char* d = mkdtemp(tmpl);
  CHECK(d != nullptr);
  if (d == nullptr) return;
  const fsys::path dir(d);
  PosixSysfsFiles f;
  const std::string file = (dir / "period").string();
  { std::ofstream(file) << "20000000\n"; }
  CHECK(f.exists(file));
  CHECK(f.exists(dir.string()));
  CHECK(!f.exists((dir / "nope").string()));
  std::string s;
  CHECK_EQ(f.read(file, s), 0);
  CHECK_EQ(s, std::string("20000000\n"));
  CHECK_EQ(f.write(file, "100"), 0);  // truncated, not "10000000\n"
  CHECK_EQ(f.read(file, s), 0);
  CHECK_EQ(s, std::string("100"));
  CHECK_EQ(f.write((dir / "nope").string(), "1"), ENOENT);  // sysfs attributes are never created
  CHECK_EQ(f.read((dir / "nope").string(), s), ENOENT);
  CHECK_EQ(f.write(dir.string(), "1"), EISDIR);
  CHECK_EQ(f.write((dir / "nope" / "x").string(), "1"), ENOENT);
  // SysfsPwm over a tree of regular files (no kernel rules, but the paths and the text written).
  fsys::create_directories(dir / "pwmchip0" / "pwm1");
  for (const char* a : {"export", "unexport", "pwm1/period", "pwm1/duty_cycle", "pwm1/enable"})
    std::ofstream(dir / "pwmchip0" / a) << "0\n";
  std::ofstream(dir / "pwmchip0" / "pwm1" / "polarity") << "normal\n";
  {
    SysfsPwm pwm(f, dir.string(), 0, 1);
    CHECK(bool(pwm.open(20'000'000)));
    CHECK(bool(pwm.set_pulse(1'250'000)));
    CHECK(bool(pwm.enable(true)));
    CHECK_EQ(slurp(dir / "pwmchip0" / "export"), std::string("1"));
    CHECK_EQ(slurp(dir / "pwmchip0" / "pwm1" / "period"), std::string("20000000"));
    CHECK_EQ(slurp(dir / "pwmchip0" / "pwm1" / "duty_cycle"), std::string("1250000"));
    CHECK_EQ(slurp(dir / "pwmchip0" / "pwm1" / "enable"), std::string("1"));
    CHECK(bool(pwm.close()));
    CHECK_EQ(slurp(dir / "pwmchip0" / "unexport"), std::string("1"));
    CHECK_EQ(slurp(dir / "pwmchip0" / "pwm1" / "enable"), std::string("0"));
  }
  std::error_code ec;
  fsys::remove_all(dir, ec);
}

TEST(fake_mirror_write_through) {
  namespace fsys = std::filesystem;
  char tmpl[] = "/tmp/ballu-pwm-mirror-XXXXXX";
  const char* d = mkdtemp(tmpl);
  CHECK(d != nullptr);
  if (d == nullptr) return;
  const fsys::path dir(d);
  FakePwmSysfs fs;
  CHECK_EQ(fs.mirror_to(dir.string()), 0);
  const fsys::path ch = dir / "pwmchip0" / "pwm1";
  CHECK(!fsys::exists(ch));
  SysfsPwm pwm(fs, R, 0, 1);
  CHECK(bool(pwm.open(20'000'000)));
  CHECK(bool(pwm.set_pulse(1'700'000)));
  CHECK(bool(pwm.enable(true)));
  CHECK_EQ(slurp(ch / "period"), std::string("20000000"));
  CHECK_EQ(slurp(ch / "duty_cycle"), std::string("1700000"));
  CHECK_EQ(slurp(ch / "enable"), std::string("1"));
  CHECK_EQ(slurp(ch / "polarity"), std::string("normal"));
  CHECK(bool(pwm.close()));
  CHECK(!fsys::exists(ch));
  CHECK_EQ(fs.mirror_to(""), 0);
  std::error_code ec;
  fsys::remove_all(dir, ec);
}

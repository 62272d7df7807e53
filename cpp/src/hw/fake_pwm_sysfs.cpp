#include "ballu/hw/fake_pwm_sysfs.hpp"

#include <cerrno>
#include <charconv>
#include <filesystem>
#include <fstream>
#include <system_error>

#include "ballu/bus/clock.hpp"

namespace ballu::hw {

namespace {

std::string_view trim_newline(std::string_view s) {
  if (!s.empty() && s.back() == '\n') s.remove_suffix(1);
  return s;
}

// Decimal only (see the header about the kernel's base 0); one trailing newline accepted.
bool parse_u64(std::string_view s, uint64_t& v) {
  s = trim_newline(s);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool parse_int(std::string_view s, long& v) {
  s = trim_newline(s);
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

// "pwmchip12" -> 12 (prefix must match, digits only).
bool numbered(std::string_view s, std::string_view prefix, int& n) {
  if (s.size() <= prefix.size() || s.substr(0, prefix.size()) != prefix) return false;
  s.remove_prefix(prefix.size());
  const auto r = std::from_chars(s.data(), s.data() + s.size(), n);
  return r.ec == std::errc() && r.ptr == s.data() + s.size() && n >= 0;
}

}  // namespace

const char* to_string(FakePwmEvent::Kind k) noexcept {
  switch (k) {
    case FakePwmEvent::kExport: return "export";
    case FakePwmEvent::kUnexport: return "unexport";
    case FakePwmEvent::kPeriod: return "period";
    case FakePwmEvent::kDuty: return "duty_cycle";
    case FakePwmEvent::kPolarity: return "polarity";
    case FakePwmEvent::kEnable: return "enable";
  }
  return "?";
}

FakePwmSysfs::FakePwmSysfs(FakePwmOptions options, Clock clock)
    : opt_(std::move(options)), clock_(std::move(clock)) {
  while (opt_.root.size() > 1 && opt_.root.back() == '/') opt_.root.pop_back();
  if (opt_.chips < 0) opt_.chips = 0;
  if (opt_.npwm < 0) opt_.npwm = 0;
  chans_.resize(static_cast<size_t>(opt_.chips) * static_cast<size_t>(opt_.npwm));
}

int64_t FakePwmSysfs::now() const { return clock_ ? clock_() : bus::monotonic_ns(); }

FakePwmSysfs::Chan* FakePwmSysfs::chan(int chip, int channel) {
  if (chip < 0 || chip >= opt_.chips || channel < 0 || channel >= opt_.npwm) return nullptr;
  return &chans_[static_cast<size_t>(chip) * static_cast<size_t>(opt_.npwm) + static_cast<size_t>(channel)];
}
const FakePwmSysfs::Chan* FakePwmSysfs::chan(int chip, int channel) const {
  return const_cast<FakePwmSysfs*>(this)->chan(chip, channel);
}

FakePwmSysfs::Parsed FakePwmSysfs::parse(const std::string& path) const {
  Parsed p;
  std::string_view s(path);
  while (s.size() > 1 && s.back() == '/') s.remove_suffix(1);
  if (s == opt_.root) {
    p.what = Parsed::kRootDir;
    return p;
  }
  if (s.size() <= opt_.root.size() + 1 || s.substr(0, opt_.root.size()) != opt_.root || s[opt_.root.size()] != '/')
    return p;
  s.remove_prefix(opt_.root.size() + 1);
  std::string_view parts[4];
  size_t n = 0;
  while (!s.empty()) {
    if (n == 4) return p;
    const size_t slash = s.find('/');
    parts[n++] = s.substr(0, slash);
    if (slash == std::string_view::npos) break;
    s.remove_prefix(slash + 1);
  }
  int chip = -1;
  if (n == 0 || !numbered(parts[0], "pwmchip", chip) || chip >= opt_.chips) return p;
  p.chip = chip;
  if (n == 1) {
    p.what = Parsed::kChipDir;
    return p;
  }
  if (n == 2) {
    if (parts[1] == "npwm") p.what = Parsed::kNpwm;
    else if (parts[1] == "export") p.what = Parsed::kExport;
    else if (parts[1] == "unexport") p.what = Parsed::kUnexport;
    else if (int ch = -1; numbered(parts[1], "pwm", ch)) {
      p.channel = ch;
      p.what = Parsed::kChanDir;
    }
    return p;
  }
  if (n != 3) return p;
  int ch = -1;
  if (!numbered(parts[1], "pwm", ch)) return p;
  p.channel = ch;
  if (parts[2] == "period") p.what = Parsed::kPeriod;
  else if (parts[2] == "duty_cycle") p.what = Parsed::kDuty;
  else if (parts[2] == "polarity") p.what = Parsed::kPolarity;
  else if (parts[2] == "enable") p.what = Parsed::kEnable;
  return p;
}

void FakePwmSysfs::record(int chip, int channel, FakePwmEvent::Kind kind, uint64_t value, int64_t t) {
  history_.push_back({t, chip, channel, kind, value});
  mirror_channel(chip, channel);
}

int FakePwmSysfs::write(const std::string& path, std::string_view text) {
  std::lock_guard lock(mutex_);
  ++writes_;
  const int64_t t = now();
  const Parsed p = parse(path);
  switch (p.what) {
    case Parsed::kNone: return ENOENT;
    case Parsed::kRootDir:
    case Parsed::kChipDir: return EISDIR;
    case Parsed::kNpwm: return EACCES;  // 0444
    case Parsed::kExport:
    case Parsed::kUnexport: {
      long ch = -1;
      if (!parse_int(text, ch)) return EINVAL;
      Chan* c = ch >= 0 && ch < opt_.npwm ? chan(p.chip, static_cast<int>(ch)) : nullptr;
      if (c == nullptr) return EINVAL;
      if (p.what == Parsed::kExport) {
        if (c->state.exported) return EBUSY;
        c->state = FakePwmChannel{};
        c->state.exported = true;
        c->state.exported_at_ns = t;
        record(p.chip, static_cast<int>(ch), FakePwmEvent::kExport, 0, t);
      } else {
        if (!c->state.exported) return EINVAL;
        c->state = FakePwmChannel{};
        c->fail_count = 0;
        record(p.chip, static_cast<int>(ch), FakePwmEvent::kUnexport, 0, t);
      }
      return 0;
    }
    case Parsed::kChanDir: return EISDIR;
    default: break;
  }
  // A channel's attribute.
  Chan* c = chan(p.chip, p.channel);
  if (c == nullptr || !c->state.exported) return ENOENT;
  FakePwmChannel& s = c->state;
  if (t - s.exported_at_ns < opt_.permission_delay_ns) return EACCES;
  if (c->fail_count > 0) {
    --c->fail_count;
    return c->fail_err;
  }
  switch (p.what) {
    case Parsed::kPeriod: {
      uint64_t v = 0;
      if (!parse_u64(text, v)) return EINVAL;
      if (v < s.duty_ns) return EINVAL;
      s.period_ns = v;
      record(p.chip, p.channel, FakePwmEvent::kPeriod, v, t);
      return 0;
    }
    case Parsed::kDuty: {
      uint64_t v = 0;
      if (!parse_u64(text, v)) return EINVAL;
      if (v > s.period_ns) return EINVAL;
      s.duty_ns = v;
      record(p.chip, p.channel, FakePwmEvent::kDuty, v, t);
      return 0;
    }
    case Parsed::kPolarity: {
      const std::string_view v = trim_newline(text);
      bool inversed;
      if (v == "normal") inversed = false;
      else if (v == "inversed") inversed = true;
      else return EINVAL;
      if (s.enabled && inversed != s.inversed) return EBUSY;
      s.inversed = inversed;
      record(p.chip, p.channel, FakePwmEvent::kPolarity, inversed ? 1 : 0, t);
      return 0;
    }
    case Parsed::kEnable: {
      long v = -1;
      if (!parse_int(text, v) || (v != 0 && v != 1)) return EINVAL;
      if (v == 1 && s.period_ns == 0) return EINVAL;
      s.enabled = v == 1;
      record(p.chip, p.channel, FakePwmEvent::kEnable, static_cast<uint64_t>(v), t);
      return 0;
    }
    default: return ENOENT;
  }
}

int FakePwmSysfs::read(const std::string& path, std::string& out) {
  std::lock_guard lock(mutex_);
  out.clear();
  const Parsed p = parse(path);
  switch (p.what) {
    case Parsed::kNone: return ENOENT;
    case Parsed::kRootDir:
    case Parsed::kChipDir:
    case Parsed::kChanDir: return EISDIR;
    case Parsed::kNpwm: out = std::to_string(opt_.npwm) + "\n"; return 0;
    case Parsed::kExport:
    case Parsed::kUnexport: return EACCES;  // 0200
    default: break;
  }
  const Chan* c = chan(p.chip, p.channel);
  if (c == nullptr || !c->state.exported) return ENOENT;
  const FakePwmChannel& s = c->state;
  switch (p.what) {
    case Parsed::kPeriod: out = std::to_string(s.period_ns) + "\n"; return 0;
    case Parsed::kDuty: out = std::to_string(s.duty_ns) + "\n"; return 0;
    case Parsed::kPolarity: out = s.inversed ? "inversed\n" : "normal\n"; return 0;
    case Parsed::kEnable: out = s.enabled ? "1\n" : "0\n"; return 0;
    default: return ENOENT;
  }
}

bool FakePwmSysfs::exists(const std::string& path) {
  std::lock_guard lock(mutex_);
  const Parsed p = parse(path);
  switch (p.what) {
    case Parsed::kNone: return false;
    case Parsed::kRootDir:
    case Parsed::kChipDir:
    case Parsed::kNpwm:
    case Parsed::kExport:
    case Parsed::kUnexport: return true;
    default: {
      const Chan* c = chan(p.chip, p.channel);
      return c != nullptr && c->state.exported;
    }
  }
}

FakePwmChannel FakePwmSysfs::channel_state(int chip, int channel) const {
  std::lock_guard lock(mutex_);
  const Chan* c = chan(chip, channel);
  return c ? c->state : FakePwmChannel{};
}

std::vector<FakePwmEvent> FakePwmSysfs::history() const {
  std::lock_guard lock(mutex_);
  return history_;
}

std::vector<FakePwmEvent> FakePwmSysfs::history(int chip, int channel, FakePwmEvent::Kind kind) const {
  std::lock_guard lock(mutex_);
  std::vector<FakePwmEvent> out;
  for (const auto& e : history_)
    if (e.chip == chip && e.channel == channel && e.kind == kind) out.push_back(e);
  return out;
}

void FakePwmSysfs::clear_history() {
  std::lock_guard lock(mutex_);
  history_.clear();
}

void FakePwmSysfs::fail_writes(int chip, int channel, int err, unsigned count) {
  std::lock_guard lock(mutex_);
  if (Chan* c = chan(chip, channel)) {
    c->fail_err = err;
    c->fail_count = count;
  }
}

uint64_t FakePwmSysfs::writes() const {
  std::lock_guard lock(mutex_);
  return writes_;
}

int FakePwmSysfs::mirror_to(const std::string& dir) {
  std::lock_guard lock(mutex_);
  mirror_dir_.clear();
  if (dir.empty()) return 0;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return ec.value();
  mirror_dir_ = dir;
  for (int chip = 0; chip < opt_.chips; ++chip)
    for (int ch = 0; ch < opt_.npwm; ++ch) mirror_channel(chip, ch);
  return 0;
}

void FakePwmSysfs::mirror_channel(int chip, int channel) {
  if (mirror_dir_.empty()) return;
  namespace fs = std::filesystem;
  const Chan* c = chan(chip, channel);
  if (c == nullptr) return;
  const fs::path d = fs::path(mirror_dir_) / ("pwmchip" + std::to_string(chip)) / ("pwm" + std::to_string(channel));
  std::error_code ec;
  if (!c->state.exported) {
    fs::remove_all(d, ec);
    return;
  }
  fs::create_directories(d, ec);
  if (ec) return;
  const auto put = [&](const char* name, const std::string& value) {
    const fs::path tmp = d / (std::string(".") + name + ".tmp");
    {
      std::ofstream f(tmp, std::ios::trunc);
      if (!f) return;
      f << value << '\n';
    }
    fs::rename(tmp, d / name, ec);
  };
  put("period", std::to_string(c->state.period_ns));
  put("duty_cycle", std::to_string(c->state.duty_ns));
  put("polarity", c->state.inversed ? "inversed" : "normal");
  put("enable", c->state.enabled ? "1" : "0");
}

}  // namespace ballu::hw

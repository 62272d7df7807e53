// Period statistics of a periodic activity (a sensor's samples, a servo's ticks): the last N intervals
// between events, their percentiles on demand. Written by one thread (the loop), read by another (reports):
// a mutex, because reports are rare (a few per second) and the loop's critical section is a store.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <mutex>
#include <vector>

namespace ballu::onboard {

struct IntervalSummary {
  uint64_t count = 0;      // intervals seen since start (the percentiles cover the last kWindow)
  int64_t p50_ns = 0;
  int64_t p99_ns = 0;
  int64_t max_ns = 0;      // over the window
  int64_t mean_ns = 0;
};

class IntervalStats {
 public:
  static constexpr size_t kWindow = 4096;

  void event(int64_t t_ns) {
    std::lock_guard lock(mutex_);
    if (last_ns_ != 0) {
      window_[count_ % kWindow] = t_ns - last_ns_;
      ++count_;
    }
    last_ns_ = t_ns;
  }

  IntervalSummary summary() const {
    std::vector<int64_t> v;
    IntervalSummary s;
    {
      std::lock_guard lock(mutex_);
      s.count = count_;
      const size_t n = std::min<uint64_t>(count_, kWindow);
      v.assign(window_.begin(), window_.begin() + static_cast<std::ptrdiff_t>(n));
    }
    if (v.empty()) return s;
    std::sort(v.begin(), v.end());
    auto at = [&](double q) { return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))]; };
    s.p50_ns = at(0.50);
    s.p99_ns = at(0.99);
    s.max_ns = v.back();
    int64_t sum = 0;
    for (int64_t x : v) sum += x;
    s.mean_ns = sum / static_cast<int64_t>(v.size());
    return s;
  }

 private:
  mutable std::mutex mutex_;
  std::array<int64_t, kWindow> window_{};
  uint64_t count_ = 0;
  int64_t last_ns_ = 0;
};

}  // namespace ballu::onboard

// ballu_bench_bus: one-way latency and throughput of the bus between two processes (C++ <-> C++).
//
// Latency: a ping-pong over two latest channels. The pinger writes a record of the given size on `ping`; the
// ponger reads it and computes now - (the record's publish timestamp, CLOCK_MONOTONIC taken inside write()),
// then acknowledges on `pong`; the pinger waits for the acknowledgement before the next ping, so every sample
// is an unloaded one-way latency. "poll" spins on the sequence number; "block" sleeps in the futex.
// Throughput: the writer publishes N records into a stream as fast as it can without overrunning the reader
// (the reader acknowledges its progress on `pong`, the writer stays within half a ring of it), so the figure
// is the sustainable lossless rate; `lost` counts what was overwritten anyway (should be 0). The two processes are pinned to CPUs 0 and 1 when there are two.
//
//   ballu_bench_bus [--quick]      prints one JSON object on stdout
#include <sched.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "ballu/bus/bus.hpp"

using namespace ballu::bus;

namespace {

bool pin(size_t cpu) {
  if (sysconf(_SC_NPROCESSORS_ONLN) < 2) return false;
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  return sched_setaffinity(0, sizeof(set), &set) == 0;
}

Table bench_table(size_t bytes, uint32_t capacity) {
  const std::string type = "uint8[" + std::to_string(bytes - 8) + "]";
  return Table::from_specs({
      ChannelSpec{"ping", Kind::kLatest, 0, {parse_field("i", "uint64"), parse_field("pad", type)}},
      ChannelSpec{"pong", Kind::kLatest, 0, {parse_field("i", "uint64")}},
      ChannelSpec{"flow", Kind::kStream, capacity, {parse_field("i", "uint64"), parse_field("pad", type)}},
  });
}

std::string ns_for(const char* what) { return std::string("bench-") + what + "-" + std::to_string(getpid()); }

double pct(std::vector<int64_t>& v, double p) {
  const auto k = static_cast<size_t>(p / 100.0 * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return static_cast<double>(v[k]);
}

// Runs the ponger in a child; returns the JSON fragment with its percentiles (read back through a pipe).
std::string latency(size_t bytes, bool block, uint64_t iterations, uint64_t warmup) {
  const std::string ns = ns_for("lat");
  Bus bus = Bus::create(ns, bench_table(bytes, 64));
  int fds[2];
  if (pipe(fds) != 0) return "{}";
  const pid_t child = fork();
  if (child == 0) {
    close(fds[0]);
    pin(1);
    Bus b = Bus::attach(ns);
    LatestReader ping = b.latest_reader("ping");
    Writer pong = b.writer("pong");
    std::vector<uint8_t> rec(bytes);
    std::vector<int64_t> lat;
    lat.reserve(iterations);
    uint64_t ack = 0;
    for (uint64_t i = 1; i <= iterations + warmup; ++i) {
      ReadResult r{};
      if (block) {
        r = ping.wait(rec.data(), bytes, monotonic_ns() + 5'000'000'000);
      } else {
        while (!ping.has_new()) {
        }
        r = ping.read(rec.data(), bytes);
      }
      const int64_t now = monotonic_ns();
      if (r.seq == 0) break;
      if (i > warmup) lat.push_back(now - r.t_ns);
      ack = r.seq;
      pong.write(&ack, sizeof ack);
    }
    char buf[256];
    const int n = std::snprintf(buf, sizeof buf, "{\"p50_ns\": %.0f, \"p99_ns\": %.0f, \"p999_ns\": %.0f, \"samples\": %zu}",
                                pct(lat, 50), pct(lat, 99), pct(lat, 99.9), lat.size());
    (void)!write(fds[1], buf, static_cast<size_t>(n));
    close(fds[1]);
    _exit(0);
  }
  close(fds[1]);
  const bool pinned = pin(0);
  Writer ping = bus.writer("ping");
  LatestReader pong = bus.latest_reader("pong");
  std::vector<uint8_t> rec(bytes, 0xab);
  uint64_t ack = 0;
  // Wait until the child holds the pong claim (it writes nothing until the first ping).
  while (bus.info()[1].writer_pid == 0) sched_yield();
  for (uint64_t i = 1; i <= iterations + warmup; ++i) {
    std::memcpy(rec.data(), &i, sizeof i);
    ping.write(rec.data(), bytes);
    if (block) {
      while (pong.last_seq() < i) pong.wait(&ack, sizeof ack, monotonic_ns() + 5'000'000'000);
    } else {
      while (!pong.has_new()) {
      }
      pong.read(&ack, sizeof ack);
    }
  }
  std::string out(256, '\0');
  const ssize_t n = read(fds[0], out.data(), out.size());
  out.resize(n > 0 ? static_cast<size_t>(n) : 0);
  close(fds[0]);
  int status = 0;
  waitpid(child, &status, 0);
  Bus::remove(ns);
  out.insert(out.size() - 1, std::string(", \"pinned\": ") + (pinned ? "true" : "false"));
  return out;
}

std::string throughput(size_t bytes, uint64_t records) {
  const std::string ns = ns_for("tp");
  Bus bus = Bus::create(ns, bench_table(bytes, 4096));
  int fds[2];
  if (pipe(fds) != 0) return "{}";
  int ready[2];
  if (pipe(ready) != 0) return "{}";
  const pid_t child = fork();
  if (child == 0) {
    close(fds[0]);
    close(ready[0]);
    pin(1);
    Bus b = Bus::attach(ns);
    StreamReader r = b.stream_reader("flow");
    Writer ack = b.writer("pong");
    std::vector<uint8_t> out(bytes * 4096);
    char one = 1;
    (void)!write(ready[1], &one, 1);
    uint64_t got = 0, lost = 0;
    int64_t t_first = 0, t_last = 0;
    while (got + lost < records) {
      // Spin (a reader keeping up with a fast writer), sleep in the futex only after ~1 ms without data.
      for (int spin = 0; r.available() == 0 && spin < 100'000; ++spin) {
      }
      if (r.available() == 0 && r.wait(monotonic_ns() + 2'000'000'000) != WaitStatus::kReady) break;
      uint64_t lost_now = 0;
      const size_t k = r.read(out.data(), nullptr, nullptr, 4096, &lost_now);
      const int64_t now = monotonic_ns();
      if (t_first == 0) t_first = now;
      t_last = now;
      got += k;
      lost += lost_now;
      const uint64_t progress = got + lost;
      ack.write(&progress, sizeof progress);
    }
    char buf[256];
    const double s = static_cast<double>(t_last - t_first) / 1e9;
    const int n = std::snprintf(buf, sizeof buf,
                                "{\"received\": %llu, \"lost\": %llu, \"msgs_per_s\": %.0f, \"MB_per_s\": %.1f}",
                                static_cast<unsigned long long>(got), static_cast<unsigned long long>(lost),
                                s > 0 ? static_cast<double>(got) / s : 0.0,
                                s > 0 ? static_cast<double>(got * bytes) / s / 1e6 : 0.0);
    (void)!write(fds[1], buf, static_cast<size_t>(n));
    _exit(0);
  }
  close(fds[1]);
  close(ready[1]);
  pin(0);
  char one = 0;
  (void)!read(ready[0], &one, 1);
  Writer w = bus.writer("flow");
  LatestReader acked = bus.latest_reader("pong");
  std::vector<uint8_t> rec(bytes, 0xcd);
  uint64_t progress = 0;
  const uint64_t window = 4096 / 2;
  const int64_t t0 = monotonic_ns();
  for (uint64_t i = 0; i < records; ++i) {
    while (i - progress >= window) {  // flow control: stay within half a ring of the reader
      if (acked.has_new()) acked.read(&progress, sizeof progress);
    }
    w.write(rec.data(), bytes);
  }
  const double write_s = static_cast<double>(monotonic_ns() - t0) / 1e9;
  std::string out(256, '\0');
  const ssize_t n = read(fds[0], out.data(), out.size());
  out.resize(n > 0 ? static_cast<size_t>(n) : 0);
  int status = 0;
  waitpid(child, &status, 0);
  Bus::remove(ns);
  char extra[96];
  std::snprintf(extra, sizeof extra, ", \"writes_per_s\": %.0f", static_cast<double>(records) / write_s);
  out.insert(out.size() - 1, extra);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  const bool quick = argc > 1 && std::string(argv[1]) == "--quick";
  const uint64_t poll_n = quick ? 20'000 : 200'000;
  const uint64_t block_n = quick ? 5'000 : 50'000;
  const uint64_t tp_n = quick ? 200'000 : 2'000'000;
  std::string json = "{\"peer\": \"ballu-rt C++\", \"latency\": [";
  bool first = true;
  for (const size_t bytes : {size_t{64}, size_t{4096}}) {
    for (const bool block : {false, true}) {
      const std::string r = latency(bytes, block, block ? block_n : poll_n, 1000);
      json += std::string(first ? "" : ", ") + "{\"bytes\": " + std::to_string(bytes) + ", \"mode\": \"" +
              (block ? "block" : "poll") + "\", " + r.substr(1);
      first = false;
    }
  }
  json += "], \"throughput\": [";
  first = true;
  for (const size_t bytes : {size_t{64}, size_t{4096}}) {
    const std::string r = throughput(bytes, bytes > 64 ? tp_n / 4 : tp_n);
    json += std::string(first ? "" : ", ") + "{\"bytes\": " + std::to_string(bytes) + ", " + r.substr(1);
    first = false;
  }
  json += "]}";
  std::printf("%s\n", json.c_str());
  return 0;
}

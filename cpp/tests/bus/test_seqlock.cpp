// The latest slot under concurrency (threads, so that TSan sees both sides): a fast writer of self-checking
// records and several readers; no reader ever sees a torn record, and sequence numbers never go backwards.
#include <thread>

#include "ballu/bus/bus.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace bus_test;

namespace {

void stress(uint32_t words, uint64_t records, int readers) {
  const std::string ns = unique_ns("seqlock");
  Bus bus = Bus::create(ns, payload_table(words, 16));
  std::atomic<bool> done{false};
  std::atomic<uint64_t> torn{0}, backwards{0}, reads{0};
  std::vector<std::thread> threads;
  for (int r = 0; r < readers; ++r) {
    threads.emplace_back([&] {
      LatestReader reader = bus.latest_reader("state");
      std::vector<uint64_t> rec(words);
      uint64_t last = 0, n = 0;
      while (!done.load(std::memory_order_acquire)) {
        const ReadResult res = reader.read(rec.data(), rec.size() * 8);
        ++n;
        if (res.seq == 0) continue;
        if (rec[0] != res.seq || !verify(rec)) torn.fetch_add(1);
        if (res.seq < last) backwards.fetch_add(1);
        last = res.seq;
      }
      reads.fetch_add(n);
    });
  }
  {
    Writer writer = bus.writer("state");
    std::vector<uint64_t> rec(words);
    for (uint64_t n = 1; n <= records; ++n) {
      fill(rec, n);
      CHECK_EQ(writer.write(rec.data(), rec.size() * 8), n);
    }
  }
  done.store(true, std::memory_order_release);
  for (auto& t : threads) t.join();
  CHECK_EQ(torn.load(), 0u);
  CHECK_EQ(backwards.load(), 0u);
  CHECK(reads.load() > 0);
  LatestReader reader = bus.latest_reader("state");
  std::vector<uint64_t> rec(words);
  CHECK_EQ(reader.read(rec.data(), rec.size() * 8).seq, records);
  CHECK(verify(rec));
  Bus::remove(ns);
}

}  // namespace

TEST(small_records_never_torn) { stress(8, 200'000, 2); }
TEST(large_records_never_torn) { stress(512, 20'000, 2); }

TEST(wait_wakes_on_publish_and_times_out) {
  const std::string ns = unique_ns("seqlock-wait");
  Bus bus = Bus::create(ns, payload_table(8, 16));
  LatestReader reader = bus.latest_reader("state");
  std::vector<uint64_t> rec(8);
  WaitStatus status{};
  const ReadResult none = reader.wait(rec.data(), 64, monotonic_ns() + 20'000'000, &status);
  CHECK_EQ(none.seq, 0u);
  CHECK(status == WaitStatus::kTimeout);
  std::thread writer_thread([&] {
    Writer w = bus.writer("state");
    std::vector<uint64_t> out(8);
    for (uint64_t n = 1; n <= 1000; ++n) {
      fill(out, n);
      w.write(out.data(), 64);
      if (n % 100 == 0) std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  });
  uint64_t last = 0;
  while (last < 1000) {
    const ReadResult r = reader.wait(rec.data(), 64, monotonic_ns() + 5'000'000'000, &status);
    CHECK(status == WaitStatus::kReady);
    CHECK(r.seq > last);
    CHECK(verify(rec) && rec[0] == r.seq);
    if (r.seq <= last) break;
    last = r.seq;
  }
  writer_thread.join();
  CHECK_THROWS_CODE(reader.read(rec.data(), 63), ErrorCode::kInvalidArgument);
  CHECK_THROWS_CODE(bus.stream_reader("state"), ErrorCode::kInvalidArgument);
  Bus::remove(ns);
}

// The stream ring: every record in order or counted lost, exactly; concurrent writer and lapped readers.
#include <thread>

#include "ballu/bus/bus.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace bus_test;

TEST(overrun_reports_exact_loss) {
  const std::string ns = unique_ns("ring-overrun");
  constexpr uint32_t kCap = 64;
  Bus bus = Bus::create(ns, payload_table(4, kCap));
  Writer w = bus.writer("imu");
  StreamReader r = bus.stream_reader("imu");
  std::vector<uint64_t> rec(4);
  for (uint64_t n = 1; n <= kCap + 37; ++n) {
    fill(rec, n);
    w.write(rec.data(), 32);
  }
  std::vector<uint64_t> out(4 * 2 * kCap);
  std::vector<uint64_t> seqs(2 * kCap);
  uint64_t lost = 0;
  const size_t k = r.read(out.data(), seqs.data(), nullptr, 2 * kCap, &lost);
  CHECK_EQ(lost, 37u);
  CHECK_EQ(k, size_t{kCap});
  CHECK_EQ(seqs[0], 38u);
  for (size_t i = 0; i < k; ++i) {
    CHECK_EQ(out[4 * i], seqs[i]);
    CHECK_EQ(seqs[i], 38u + i);
  }
  CHECK_EQ(r.read(out.data(), nullptr, nullptr, 1, &lost), 0u);
  CHECK_EQ(lost, 0u);
  CHECK_EQ(bus.info()[1].lost_total, 37u);
  // A reader starting at the oldest record gets the whole ring.
  StreamReader oldest = bus.stream_reader("imu", StreamReader::Start::kOldest);
  CHECK_EQ(oldest.read(out.data(), seqs.data(), nullptr, 2 * kCap, &lost), size_t{kCap});
  CHECK_EQ(lost, 0u);
  CHECK_EQ(seqs[0], 38u);
  // write_many: one batch, in order.
  std::vector<uint64_t> batch(4 * 10);
  for (uint64_t i = 0; i < 10; ++i) batch[4 * i] = 1000 + i;
  CHECK_EQ(w.write_many(batch.data(), 10, 32), kCap + 47u);
  CHECK_EQ(r.read(out.data(), seqs.data(), nullptr, 100, &lost), 10u);
  CHECK_EQ(out[4 * 9], 1009u);
  Bus::remove(ns);
}

TEST(concurrent_readers_account_for_every_record) {
  const std::string ns = unique_ns("ring-stress");
  constexpr uint64_t kRecords = 200'000;
  Bus bus = Bus::create(ns, payload_table(16, 256));
  std::atomic<bool> done{false};
  std::atomic<int> started{0};
  struct Result {
    uint64_t delivered = 0, lost = 0, torn = 0, disorder = 0, miscounted = 0;
  };
  std::vector<Result> results(3);
  std::vector<std::thread> threads;
  for (size_t t = 0; t < results.size(); ++t) {
    threads.emplace_back([&, t] {
      StreamReader r = bus.stream_reader("imu", StreamReader::Start::kOldest);
      started.fetch_add(1);
      std::vector<uint64_t> out(16 * 64);
      std::vector<uint64_t> seqs(64);
      std::vector<uint64_t> rec(16);
      Result& res = results[t];
      for (;;) {
        const bool finished = done.load(std::memory_order_acquire);
        uint64_t lost = 0;
        uint64_t prev = r.next_seq() - 1;
        const size_t k = r.read(out.data(), seqs.data(), nullptr, 64, &lost);
        res.lost += lost;
        uint64_t gaps = 0;  // losses can sit anywhere in the batch: they must add up to `lost`
        for (size_t i = 0; i < k; ++i) {
          std::copy(out.begin() + static_cast<long>(16 * i), out.begin() + static_cast<long>(16 * (i + 1)), rec.begin());
          if (!verify(rec) || rec[0] != seqs[i]) ++res.torn;
          if (seqs[i] <= prev) ++res.disorder;
          else gaps += seqs[i] - prev - 1;
          prev = seqs[i];
          ++res.delivered;
        }
        gaps += r.next_seq() - 1 - prev;
        if (gaps != lost) ++res.miscounted;
        if (t == 2 && k > 0) std::this_thread::yield();  // a slow reader: gets lapped
        if (finished && k == 0 && r.available() == 0) break;
      }
    });
  }
  while (started.load() < 3) std::this_thread::yield();
  {
    Writer w = bus.writer("imu");
    std::vector<uint64_t> rec(16);
    for (uint64_t n = 1; n <= kRecords; ++n) {
      fill(rec, n);
      w.write(rec.data(), rec.size() * 8);
    }
  }
  done.store(true, std::memory_order_release);
  for (auto& th : threads) th.join();
  for (const Result& res : results) {
    CHECK_EQ(res.torn, 0u);
    CHECK_EQ(res.disorder, 0u);
    CHECK_EQ(res.miscounted, 0u);
    CHECK_EQ(res.delivered + res.lost, kRecords);  // exact: every record delivered or counted lost
  }
  Bus::remove(ns);
}

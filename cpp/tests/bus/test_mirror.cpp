// Mirror writes (Writer::write_at, the sync daemon's): records keep the sequence numbers and publish times they
// had on another bus; a resend is dropped; a jump in numbers is delivered to readers as exactly that many lost
// records — also when the gap is larger than the ring, and with a reader running concurrently.
#include <atomic>
#include <random>
#include <thread>

#include "ballu/bus/bus.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace bus_test;

namespace {

struct Mirror {
  std::string ns;
  Bus bus;
  Writer w;
  explicit Mirror(const char* what, uint32_t cap = 16)
      : ns(unique_ns(what)), bus(Bus::create(ns, payload_table(2, cap))), w(bus.writer("imu")) {}
  ~Mirror() { Bus::remove(ns); }
  uint64_t put(uint64_t first, size_t count) {
    std::vector<uint64_t> recs(2 * count);
    std::vector<int64_t> t(count);
    for (size_t i = 0; i < count; ++i) {
      recs[2 * i] = first + i;
      recs[2 * i + 1] = mix(first + i, 1);
      t[i] = static_cast<int64_t>(1000 * (first + i));
    }
    return w.write_at(recs.data(), count, 16, first, t.data());
  }
};

}  // namespace

TEST(mirrored_records_keep_their_numbers_and_times) {
  Mirror m("mirror-keep");
  StreamReader r = m.bus.stream_reader("imu");
  CHECK_EQ(m.put(1, 5), 5u);
  std::vector<uint64_t> out(2 * 16), seqs(16);
  std::vector<int64_t> t(16);
  uint64_t lost = 0;
  CHECK_EQ(r.read(out.data(), seqs.data(), t.data(), 16, &lost), 5u);
  CHECK_EQ(lost, 0u);
  for (size_t i = 0; i < 5; ++i) {
    CHECK_EQ(seqs[i], i + 1);
    CHECK_EQ(out[2 * i], i + 1);
    CHECK_EQ(t[i], static_cast<int64_t>(1000 * (i + 1)));
  }
}

TEST(a_resend_is_dropped_and_a_jump_is_an_exact_loss) {
  Mirror m("mirror-gap");
  StreamReader r = m.bus.stream_reader("imu");
  m.put(1, 5);
  CHECK_EQ(m.put(3, 5), 7u);  // 3..5 again (a reconnect resent them), 6, 7 new
  CHECK_EQ(m.put(2, 2), 7u);  // all old: nothing
  CHECK_EQ(m.put(10, 2), 11u);  // 8 and 9 never arrived
  std::vector<uint64_t> out(2 * 16), seqs(16);
  uint64_t lost = 0;
  const size_t k = r.read(out.data(), seqs.data(), nullptr, 16, &lost);
  CHECK_EQ(k, 9u);  // 1..7, 10, 11
  CHECK_EQ(lost, 2u);
  CHECK_EQ(r.lost(), 2u);
  CHECK_EQ(seqs[6], 7u);
  CHECK_EQ(seqs[7], 10u);
  for (size_t i = 0; i < k; ++i) CHECK_EQ(out[2 * i], seqs[i]);  // no gap mark delivered as a record
  // A reader from the oldest sees the same ring the same way.
  StreamReader oldest = m.bus.stream_reader("imu", Start::kOldest);
  CHECK_EQ(oldest.read(out.data(), seqs.data(), nullptr, 16, &lost), 9u);
  CHECK_EQ(oldest.lost(), 2u);
}

TEST(a_gap_larger_than_the_ring_is_counted_exactly) {
  Mirror m("mirror-biggap", 8);
  StreamReader r = m.bus.stream_reader("imu");
  m.put(1, 3);
  std::vector<uint64_t> out(2 * 16), seqs(16);
  uint64_t lost = 0;
  CHECK_EQ(r.read(out.data(), seqs.data(), nullptr, 16, &lost), 3u);
  CHECK_EQ(m.put(1000, 1), 1000u);  // only the newest 8 numbers get gap marks; the rest is out of the ring
  CHECK_EQ(r.read(out.data(), seqs.data(), nullptr, 16, &lost), 1u);
  CHECK_EQ(seqs[0], 1000u);
  CHECK_EQ(lost, 996u);  // 4 .. 999
  CHECK_EQ(r.lost(), 996u);
  // A reader that had not read 1..3 yet lost them too, as with any writer that laps it.
  Mirror m2("mirror-biggap2", 8);
  StreamReader r2 = m2.bus.stream_reader("imu");
  m2.put(1, 3);
  m2.put(1000, 1);
  CHECK_EQ(r2.read(out.data(), seqs.data(), nullptr, 16, &lost), 1u);
  CHECK_EQ(lost, 999u);
}

TEST(latest_channels_jump_and_drop_old_numbers) {
  const std::string ns = unique_ns("mirror-latest");
  Bus bus = Bus::create(ns, payload_table(2, 8));
  Writer w = bus.writer("state");
  LatestReader r = bus.latest_reader("state");
  uint64_t rec[2] = {42, 43};
  const int64_t t5 = 555, t3 = 333, t9 = 999;
  CHECK_EQ(w.write_at(rec, 1, 16, 5, &t5), 5u);
  uint64_t out[2] = {};
  ReadResult res = r.read(out, 16);
  CHECK_EQ(res.seq, 5u);
  CHECK_EQ(res.t_ns, 555);
  CHECK_EQ(out[0], 42u);
  rec[0] = 7;
  CHECK_EQ(w.write_at(rec, 1, 16, 3, &t3), 5u);  // older: dropped
  CHECK_EQ(r.read(out, 16).seq, 5u);
  CHECK_EQ(out[0], 42u);
  CHECK_EQ(w.write_at(rec, 1, 16, 9, &t9), 9u);
  res = r.read(out, 16);
  CHECK_EQ(res.seq, 9u);
  CHECK_EQ(out[0], 7u);
  CHECK_THROWS_CODE(w.write_at(rec, 1, 16, 0, &t9), ErrorCode::kInvalidArgument);
  Bus::remove(ns);
}

TEST(a_concurrent_reader_sees_every_record_or_its_exact_loss) {
  Mirror m("mirror-race", 32);
  StreamReader r = m.bus.stream_reader("imu", Start::kOldest);
  constexpr uint64_t kLast = 200'000;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    std::mt19937_64 rng(7);
    uint64_t next = 1;
    while (next <= kLast) {
      const size_t count = 1 + rng() % 8;
      if (rng() % 16 == 0) next += rng() % 100;  // a gap
      if (rng() % 32 == 0 && next > 10) m.put(next - 5, 5);  // a resend: dropped
      const size_t n = static_cast<size_t>(std::min<uint64_t>(count, kLast + 1 - std::min(next, kLast + 1)));
      if (n == 0) break;
      m.put(next, n);
      next += n;
    }
    done = true;
  });
  std::vector<uint64_t> out(2 * 64), seqs(64);
  uint64_t delivered = 0, expected_next = 1, last_seq = 0;
  bool torn = false;
  while (!done.load() || r.available() > 0) {
    uint64_t lost = 0;
    const size_t k = r.read(out.data(), seqs.data(), nullptr, 64, &lost);
    for (size_t i = 0; i < k; ++i) {
      if (out[2 * i] != seqs[i] || out[2 * i + 1] != mix(seqs[i], 1)) torn = true;
      if (seqs[i] < expected_next) torn = true;  // out of order or delivered twice
      expected_next = seqs[i] + 1;
      last_seq = seqs[i];
    }
    delivered += k;
  }
  writer.join();
  CHECK(!torn);
  CHECK(last_seq > 0);
  CHECK_EQ(delivered + r.lost(), last_seq);  // every number up to the last: delivered or counted lost
}

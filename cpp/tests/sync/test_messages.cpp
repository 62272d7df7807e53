// The sync messages: round trips, and a mutation fuzzer (≥ 10⁵ inputs) that must get a status for every
// input, never a crash or an out-of-bounds read (run under ASan/UBSan by scripts/cpp-tests.sh).
#include <random>
#include <vector>

#include "ballu/sync/messages.hpp"
#include "check.hpp"

using namespace ballu::sync;

TEST(round_trips) {
  std::vector<std::byte> m;
  const uint64_t recs[3] = {11, 22, 33};
  const int64_t t[3] = {100, 200, 300};
  encode_data(m, 7, 2, 41, 3, 8, reinterpret_cast<const std::byte*>(recs), t);
  Msg msg;
  CHECK(parse(m, msg) == MsgStatus::kOk);
  CHECK(msg.type == MsgType::kData);
  CHECK_EQ(msg.data.channel, 7);
  CHECK_EQ(msg.data.first_seq, 41u);
  CHECK_EQ(msg.data.count, 3u);
  CHECK_EQ(msg.data.t_ns(2), 300);
  uint64_t v;
  std::memcpy(&v, msg.data.record(1), 8);
  CHECK_EQ(v, 22u);
  encode_seq(m, MsgType::kResume, 3, 99);
  CHECK(parse(m, msg) == MsgStatus::kOk && msg.type == MsgType::kResume && msg.channel == 3 && msg.seq == 99);
  encode_pong(m, 5, 6);
  CHECK(parse(m, msg) == MsgStatus::kOk && msg.t_send == 5 && msg.t_peer == 6);
  m.pop_back();
  CHECK(parse(m, msg) == MsgStatus::kTruncated);
  m.assign(3, std::byte{9});
  CHECK(parse(m, msg) == MsgStatus::kUnknownType);
}

TEST(fuzzed_messages_get_a_status) {
  std::mt19937_64 rng(12345);
  std::vector<std::vector<std::byte>> seeds(5);
  const uint64_t recs[4] = {1, 2, 3, 4};
  const int64_t t[4] = {1, 2, 3, 4};
  encode_data(seeds[0], 1, 2, 1, 4, 8, reinterpret_cast<const std::byte*>(recs), t);
  encode_seq(seeds[1], MsgType::kAck, 1, 7);
  encode_seq(seeds[2], MsgType::kResume, 2, 8);
  encode_ping(seeds[3], 9);
  encode_pong(seeds[4], 9, 10);
  size_t ok = 0, refused = 0;
  for (int i = 0; i < 200'000; ++i) {
    std::vector<std::byte> m = seeds[rng() % seeds.size()];
    const int edits = 1 + static_cast<int>(rng() % 4);
    for (int e = 0; e < edits; ++e) {
      switch (rng() % 5) {
        case 0:
          if (!m.empty()) m[rng() % m.size()] ^= std::byte{static_cast<unsigned char>(1u << (rng() % 8))};
          break;
        case 1:
          m.resize(rng() % (m.size() + 1));
          break;
        case 2:
          m.insert(m.begin() + static_cast<std::ptrdiff_t>(rng() % (m.size() + 1)),
                   std::byte{static_cast<unsigned char>(rng())});
          break;
        case 3:  // a length or count field set to an extreme
          if (m.size() >= 20) {  // count at 12..15, record_size at 16..19
            const uint32_t extreme = (rng() % 2) ? 0xFFFFFFFFu : 0u;
            std::memcpy(m.data() + 12 + 4 * (rng() % 2), &extreme, 4);
          }
          break;
        default:
          m.resize(m.size() + rng() % 64, std::byte{static_cast<unsigned char>(rng())});
      }
    }
    Msg msg;
    const MsgStatus s = parse(m, msg);
    if (s == MsgStatus::kOk) {
      ++ok;
      if (msg.type == MsgType::kData) {  // every view it returns lies inside the message
        const size_t end = kDataHeader + size_t{msg.data.count} * (8 + msg.data.record_size);
        CHECK(end == m.size());
        volatile int64_t sink = msg.data.t_ns(msg.data.count - 1);
        (void)sink;
      }
    } else {
      ++refused;
    }
  }
  CHECK(ok > 1000);
  CHECK(refused > 1000);
}

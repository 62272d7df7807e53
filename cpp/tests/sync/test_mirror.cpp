// Mirroring between two real buses (two namespaces, one process): a stream arrives complete with the sender's
// numbers and times; a link outage longer than the sender's ring gives the receiver exactly the gap; a
// reconnect resumes without duplicates; a latest channel is coalesced to its newest record.
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/sync/mirror.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace ballu;
using bus_test::field;
using bus_test::unique_ns;

namespace {

bus::Table table() {
  std::vector<bus::ChannelSpec> specs;
  specs.push_back({"imu", bus::Kind::kStream, 32, {field("t_ns", "int64"), field("v", "float64[3]")}});
  specs.push_back({"knee_cmd", bus::Kind::kLatest, 0, {field("t_ns", "int64"), field("target", "float64[2]")}});
  return bus::Table::from_specs(specs);
}

struct Two {
  std::string a_ns = unique_ns("mirror-a"), b_ns = unique_ns("mirror-b");
  bus::Bus a = bus::Bus::create(a_ns, table()), b = bus::Bus::create(b_ns, table());
  ~Two() {
    bus::Bus::remove(a_ns);
    bus::Bus::remove(b_ns);
  }
};

// Everything the outbound has, through the message encoding, into the inbound.
size_t pump(sync::Outbound& out, sync::Inbound& in) {
  std::vector<std::byte> m;
  size_t messages = 0;
  while (out.poll(m, 8)) {
    sync::Msg msg;
    CHECK(sync::parse(m, msg) == sync::MsgStatus::kOk);
    CHECK(in.apply(msg.data).empty());
    ++messages;
  }
  return messages;
}

void write_imu(bus::Writer& w, int64_t first, int64_t count) {
  for (int64_t i = first; i < first + count; ++i) {
    struct { int64_t t; double v[3]; } rec{i, {double(i), 0, 0}};
    w.write(&rec, sizeof rec);
  }
}

}  // namespace

TEST(a_stream_arrives_whole_with_the_senders_numbers) {
  Two t;
  auto w = t.a.writer("imu");
  sync::Outbound out(t.a, "imu", 0);
  sync::Inbound in(t.b, "imu", 0);
  auto r = t.b.stream_reader("imu", bus::Start::kOldest);
  auto src = t.a.stream_reader("imu", bus::Start::kOldest);
  write_imu(w, 1, 20);
  CHECK(pump(out, in) >= 3);  // 8 per message
  CHECK_EQ(in.head(), 20u);
  std::vector<std::byte> got(20 * 32), want(20 * 32);
  std::vector<uint64_t> gs(20), ws(20);
  std::vector<int64_t> gt(20), wt(20);
  CHECK_EQ(r.read(got.data(), gs.data(), gt.data(), 20), 20u);
  CHECK_EQ(src.read(want.data(), ws.data(), wt.data(), 20), 20u);
  CHECK(got == want);
  CHECK(gs == ws);
  CHECK(gt == wt);  // the original publish times
}

TEST(an_outage_longer_than_the_ring_is_an_exact_gap_and_resume_sends_no_duplicate) {
  Two t;
  auto w = t.a.writer("imu");
  auto r = t.b.stream_reader("imu", bus::Start::kOldest);
  {
    sync::Outbound out(t.a, "imu", 0);
    sync::Inbound in(t.b, "imu", 0);
    write_imu(w, 1, 10);
    pump(out, in);
    CHECK_EQ(in.head(), 10u);
  }  // the link goes down; the receiver keeps its bus (and head 10)
  std::vector<std::byte> got(64 * 32);
  std::vector<uint64_t> seqs(64);
  CHECK_EQ(r.read(got.data(), seqs.data(), nullptr, 64), 10u);
  write_imu(w, 11, 50);  // 50 more into a ring of 32: 11..28 are gone from the sender's ring
  sync::Outbound out(t.a, "imu", 0);  // the reconnect: a new session
  sync::Inbound in(t.b, "imu", 0);    // a restarted receiver takes its head from its bus
  CHECK_EQ(in.next_wanted(), 11u);
  out.resume(in.next_wanted());
  pump(out, in);
  CHECK_EQ(in.head(), 60u);
  CHECK_EQ(r.read(got.data(), seqs.data(), nullptr, 64), 32u);  // 29..60
  CHECK_EQ(r.lost(), 18u);                                        // exactly 11..28
  CHECK_EQ(seqs[0], 29u);
  // A second resume from an older point sends what is still there; the receiver drops it (no duplicate).
  out.resume(40);
  pump(out, in);
  CHECK_EQ(r.read(got.data(), seqs.data(), nullptr, 64), 0u);
}

TEST(latest_is_coalesced_to_the_newest) {
  Two t;
  auto w = t.a.writer("knee_cmd");
  sync::Outbound out(t.a, "knee_cmd", 1);
  sync::Inbound in(t.b, "knee_cmd", 1);
  for (int64_t i = 1; i <= 10; ++i) {
    struct { int64_t t; double target[2]; } rec{i, {double(i), 0}};
    w.write(&rec, sizeof rec);
  }
  CHECK_EQ(pump(out, in), 1u);  // one message: the newest
  CHECK_EQ(pump(out, in), 0u);  // nothing new
  auto r = t.b.latest_reader("knee_cmd");
  struct { int64_t t; double target[2]; } got{};
  const bus::ReadResult res = r.read(&got, sizeof got);
  CHECK_EQ(res.seq, 10u);
  CHECK_EQ(got.t, 10);
  // A record of another size is refused with the reason.
  sync::DataView bad;
  bad.kind = 1;
  bad.record_size = 8;
  bad.count = 1;
  CHECK(!in.apply(bad).empty());
}

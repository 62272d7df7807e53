// Segments: create / attach / remove, existing and stale segments, corrupt segments, schema mismatch.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>

#include "ballu/bus/bus.hpp"
#include "bus/common.hpp"
#include "check.hpp"

using namespace bus_test;

TEST(create_attach_remove) {
  const std::string ns = unique_ns("seg");
  const Table t = payload_table(4, 8);
  {
    Bus a = Bus::create(ns, t);
    Bus b = Bus::attach(ns, &t);
    CHECK_EQ(b.table().schema_hash(), t.schema_hash());
    CHECK_EQ(b.segment()->header().creator_pid, static_cast<int32_t>(::getpid()));
    CHECK(b.segment()->creator_alive());
    Writer w = a.writer("state");
    std::vector<uint64_t> rec(4, 7);
    w.write(rec.data(), 32);
    LatestReader r = b.latest_reader("state");
    std::vector<uint64_t> out(4);
    CHECK_EQ(r.read(out.data(), 32).seq, 1u);
    CHECK_EQ(out[3], 7u);
    CHECK_THROWS_CODE(b.writer("state"), ErrorCode::kWriterBusy);
    CHECK_THROWS_CODE(b.writer("nope"), ErrorCode::kInvalidArgument);
    const auto info = b.info();
    CHECK_EQ(info[0].seq, 1u);
    CHECK_EQ(info[0].writer_pid, static_cast<int32_t>(::getpid()));
    CHECK(info[0].writer_alive);
    w.close();
    CHECK_EQ(b.info()[0].writer_pid, 0);
    CHECK_THROWS_CODE(Bus::create(ns, t), ErrorCode::kSegmentExists);
    CHECK_THROWS_CODE(Bus::create(ns, t, /*replace_stale=*/true), ErrorCode::kSegmentExists);  // live creator
    Bus::remove(ns);
    CHECK(b.segment()->removed());  // attached processes can tell
  }
  CHECK_THROWS_CODE(Bus::attach(ns), ErrorCode::kSegmentNotFound);
  CHECK_THROWS_CODE(Bus::remove(ns), ErrorCode::kSegmentNotFound);
  CHECK_THROWS_CODE(Bus::attach("bad/name"), ErrorCode::kInvalidArgument);
}

TEST(stale_segment_of_dead_creator) {
  const std::string ns = unique_ns("stale");
  const Table t = payload_table(4, 8);
  const pid_t child = ::fork();
  if (child == 0) {
    try {
      Bus::create(ns, t);
    } catch (...) {
      ::_exit(1);
    }
    ::_exit(0);
  }
  int status = 0;
  ::waitpid(child, &status, 0);
  CHECK(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  const SegmentProbe p = Segment::probe(ns);
  CHECK(p.exists && p.complete && !p.creator_alive);
  CHECK_EQ(p.creator_pid, static_cast<int32_t>(child));
  CHECK_THROWS_CODE(Bus::create(ns, t), ErrorCode::kSegmentExists);
  try {
    Bus::create(ns, t);
  } catch (const Error& e) {
    CHECK(std::string(e.what()).find("stale") != std::string::npos);
  }
  Bus fresh = Bus::create(ns, t, /*replace_stale=*/true);
  CHECK(fresh.segment()->creator_alive());
  Bus::remove(ns);
}

TEST(schema_mismatch_names_channel_and_field) {
  const std::string ns = unique_ns("mismatch");
  Bus bus = Bus::create(ns, payload_table(4, 8));
  const Table other = payload_table(5, 8);
  try {
    Bus::attach(ns, &other);
    CHECK(false);
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::kSchemaMismatch);
    CHECK_EQ(e.channel(), std::string("state"));
    CHECK_EQ(e.field(), std::string("w"));
    CHECK(std::string(e.what()).find("uint64[4]") != std::string::npos);
  }
  Bus::remove(ns);
}

TEST(corrupt_segments_are_reported) {
  const std::string ns = unique_ns("corrupt");
  const std::string name = "/ballu." + ns;
  const int fd = ::shm_open(name.c_str(), O_RDWR | O_CREAT | O_EXCL, 0600);
  CHECK(fd >= 0);
  CHECK(::ftruncate(fd, 4096) == 0);
  void* p = ::mmap(nullptr, 4096, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  std::memcpy(p, "NOTABUS!", 8);
  CHECK_THROWS_CODE(Bus::attach(ns), ErrorCode::kCorrupt);
  // A valid magic with a garbage schema: also corrupt, never a crash.
  const Table t = payload_table(4, 8);
  ::shm_unlink(name.c_str());
  { Bus b = Bus::create(ns, t); }
  const int fd2 = ::shm_open(name.c_str(), O_RDWR, 0);
  auto* base = static_cast<char*>(::mmap(nullptr, t.segment_size(), PROT_READ | PROT_WRITE, MAP_SHARED, fd2, 0));
  base[t.schema_offset() + 3] ^= 0x55;
  CHECK_THROWS_CODE(Bus::attach(ns), ErrorCode::kCorrupt);
  ::munmap(base, t.segment_size());
  ::munmap(p, 4096);
  ::close(fd);
  ::close(fd2);
  Bus::remove(ns);
}

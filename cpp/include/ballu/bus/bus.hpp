// The bus as C++ nodes and drivers use it: a segment plus typed access to its channels.
//
//   auto bus = ballu::bus::Bus::attach("sim");
//   auto imu = bus.writer("imu");           // claims the channel: one writer per channel
//   imu.write(&sample, sizeof sample);      // the bytes of the channel's record (a C struct)
//   auto state = bus.latest_reader("state");
//   if (auto r = state.wait(&est, sizeof est, deadline_ns); r.seq != 0) { ... }
//
// Every call checks what it touches (segment.hpp): a damaged channel is kCorrupt naming it, a truncated
// segment kCorrupt, a removed or replaced one kRemoved. A writer belongs to the process that opened it: used
// in a forked child it throws kWriterBusy (the child opens its own writer: bus.writer(channel) in the child,
// after the parent's has been closed or the parent has exited).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "ballu/bus/futex.hpp"
#include "ballu/bus/layout.hpp"
#include "ballu/bus/ring.hpp"
#include "ballu/bus/segment.hpp"
#include "ballu/bus/seqlock.hpp"

namespace ballu::bus {

class Writer {
 public:
  Writer(std::shared_ptr<Segment> segment, size_t channel);
  Writer(Writer&& other) noexcept;
  Writer& operator=(Writer&&) = delete;
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;
  ~Writer() { close(); }

  // One record of exactly record_size() bytes; returns its sequence number. Timestamped here (publish time).
  uint64_t write(const void* record, size_t size);
  // `count` contiguous records (streams: one wake-up for all; latest: the last one wins).
  uint64_t write_many(const void* records, size_t count, size_t record_size);
  // Mirror writes (the sync daemon): records that keep the sequence numbers and publish times they had on
  // another bus: record i is number first_seq + i, published at t_ns[i]. Numbers at or below the channel's head
  // are dropped (a resend after a reconnect); numbers skipped over are lost records for this bus's readers
  // (streams: ring.hpp; latest channels just jump). Returns the channel's head after the write.
  uint64_t write_at(const void* records, size_t count, size_t record_size, uint64_t first_seq, const int64_t* t_ns);
  void close() noexcept;

  bool is_open() const noexcept { return segment_ != nullptr; }
  const ChannelLayout& channel() const noexcept { return *layout_; }
  size_t record_size() const noexcept { return layout_->record_size; }
  int32_t previous_pid() const noexcept { return previous_pid_; }  // non-zero: we took over a dead writer

 private:
  void check_open(size_t size) const;
  [[noreturn]] void corrupt_head(uint64_t head) const;

  std::shared_ptr<Segment> segment_;
  const ChannelLayout* layout_;
  ChannelControl* control_;
  uint64_t claim_word_ = 0;
  uint64_t generation_ = 0;  // fork generation of the process that holds the claim
  int32_t previous_pid_ = 0;
  std::optional<LatestSlot> latest_;
  std::optional<StreamRing> ring_;
};

enum class Start { kNow, kOldest };

class LatestReader {
 public:
  // kNow: a record counts as new once it is newer than the one there now; kOldest: the one there now is new.
  LatestReader(std::shared_ptr<Segment> segment, size_t channel, Start start = Start::kNow);

  // The newest record into `out` (record_size bytes); seq == 0 if the channel was never written.
  ReadResult read(void* out, size_t size);
  // Blocks until a record newer than the last one this reader returned is published, then reads it.
  // seq == 0 on timeout (or kInterrupted from `status`); deadline_ns is absolute CLOCK_MONOTONIC or kForever.
  ReadResult wait(void* out, size_t size, int64_t deadline_ns, WaitStatus* status = nullptr);
  bool has_new() const;
  // Only the waiting half of wait(): kReady once a record newer than last_seq() exists.
  WaitStatus wait_new(int64_t deadline_ns) const;

  uint64_t last_seq() const noexcept { return last_seq_; }
  const ChannelLayout& channel() const noexcept { return *layout_; }

 private:
  std::shared_ptr<Segment> segment_;
  const ChannelLayout* layout_;
  LatestSlot slot_;
  uint64_t last_seq_ = 0;
};

class StreamReader {
 public:
  using Start = ballu::bus::Start;
  StreamReader(std::shared_ptr<Segment> segment, size_t channel, Start start = Start::kNow);

  // Up to `max` new records (record_size bytes each) into out; seqs / t_ns may be null. *lost_now (may be
  // null) is the number of records lost just before these (ring.hpp: a batch's gaps, exactly).
  size_t read(void* out, uint64_t* seqs, int64_t* t_ns, size_t max, uint64_t* lost_now = nullptr);
  // Blocks until at least one new record is published (or the deadline); kReady when there is one.
  WaitStatus wait(int64_t deadline_ns) const;
  uint64_t available() const;

  // Deliver from record `next` on (a resume point: the sync daemon's receiver already has everything before
  // it). Records before `next` are not delivered and not counted lost; if `next` is no longer in the ring,
  // reading starts at the oldest record and the difference is counted lost, exactly. A `next` beyond the
  // newest record + 1 waits for that record.
  void seek(uint64_t next) noexcept { cursor_.next = next == 0 ? 1 : next; cursor_.pending = 0; }

  uint64_t lost() const noexcept { return cursor_.lost; }
  uint64_t next_seq() const noexcept { return cursor_.next; }
  const ChannelLayout& channel() const noexcept { return *layout_; }

 private:
  std::shared_ptr<Segment> segment_;
  const ChannelLayout* layout_;
  StreamRing ring_;
  StreamCursor cursor_;
};

struct ChannelInfo {
  std::string name;
  Kind kind;
  uint32_t capacity;
  uint32_t record_size;
  uint64_t seq;
  int64_t last_write_ns;  // 0: never written
  int32_t writer_pid;     // 0: no writer
  bool writer_alive;
  uint64_t lost_total;
  uint64_t takeovers;
  bool writing;  // a slot is stamped "being written": a write in progress, or the writer died mid-write
};

class Bus {
 public:
  static Bus create(const std::string& ns, const Table& table, bool replace_stale = false,
                    mode_t mode = kDefaultSegmentMode);
  // Attaches to an existing segment; with `expected`, a different schema is a kSchemaMismatch error naming the
  // first channel and field that differ.
  static Bus attach(const std::string& ns, const Table* expected = nullptr);
  static void remove(const std::string& ns) { Segment::remove(ns); }

  const Table& table() const noexcept { return segment_->table(); }
  const std::shared_ptr<Segment>& segment() const noexcept { return segment_; }
  size_t index(std::string_view channel) const;  // throws kInvalidArgument for an unknown channel

  Writer writer(std::string_view channel) const { return Writer(segment_, index(channel)); }
  LatestReader latest_reader(std::string_view channel, Start start = Start::kNow) const {
    return LatestReader(segment_, index(channel), start);
  }
  StreamReader stream_reader(std::string_view channel, Start start = Start::kNow) const {
    return StreamReader(segment_, index(channel), start);
  }

  std::vector<ChannelInfo> info() const;

 private:
  explicit Bus(std::shared_ptr<Segment> segment) noexcept : segment_(std::move(segment)) {}
  std::shared_ptr<Segment> segment_;
};

}  // namespace ballu::bus

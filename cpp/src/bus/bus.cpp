#include "ballu/bus/bus.hpp"

#include "ballu/bus/clock.hpp"
#include "ballu/bus/writer_claim.hpp"

namespace ballu::bus {
namespace {

const ChannelLayout& layout_of(const Segment& segment, size_t channel, Kind want, const char* role) {
  const ChannelLayout& ch = segment.table().channels().at(channel);
  if (ch.spec.kind != want) {
    throw Error(ErrorCode::kInvalidArgument,
                "channel '" + ch.spec.name + "' is a " + std::string(kind_name(ch.spec.kind)) +
                    " channel; a " + role + " needs a " + std::string(kind_name(want)) + " channel",
                ch.spec.name);
  }
  return ch;
}

void check_size(const ChannelLayout& ch, size_t size, const char* what) {
  if (size != ch.record_size) {
    throw Error(ErrorCode::kInvalidArgument,
                "channel '" + ch.spec.name + "': " + what + " of " + std::to_string(size) +
                    " bytes, but its record has " + std::to_string(ch.record_size) + " bytes",
                ch.spec.name);
  }
}

Error corrupt_channel(const Segment& segment, const ChannelLayout& ch, uint64_t seq, uint64_t stamp) {
  std::string why = seq >= kMaxSequence
                        ? "its head, " + std::to_string(seq) + ", is beyond any sequence number a writer can reach"
                        : "record " + std::to_string(seq) + " can never become whole (its slot is stamped " +
                              std::to_string(stamp) + ", expected " + std::to_string(whole_stamp(seq)) + ")";
  return Error(ErrorCode::kCorrupt,
               Segment::path(segment.ns()) + ": channel '" + ch.spec.name + "' is damaged: " + why +
                   " (remove the segment with `ballu-rt bus remove -n " + segment.ns() + "`)",
               ch.spec.name);
}

}  // namespace

Writer::Writer(std::shared_ptr<Segment> segment, size_t channel)
    : segment_(std::move(segment)),
      layout_(&segment_->table().channels().at(channel)),
      control_(segment_->control(channel)),
      generation_(fork_generation()) {
  const ProcessIdentity me = ProcessIdentity::self();
  ClaimResult claim;
  segment_->access([&] {
    claim = acquire_claim(control_->claim, me, layout_->spec.name);
    if (claim.previous_pid != 0) control_->takeovers.fetch_add(1, std::memory_order_relaxed);
  });
  claim_word_ = claim.word;
  previous_pid_ = claim.previous_pid;
  if (layout_->spec.kind == Kind::kLatest) {
    latest_.emplace(control_, segment_->slots(channel), layout_->slot_size, layout_->record_size);
  } else {
    ring_.emplace(control_, segment_->slots(channel), layout_->slot_size, layout_->record_size,
                  layout_->spec.capacity);
  }
}

Writer::Writer(Writer&& other) noexcept
    : segment_(std::move(other.segment_)),
      layout_(other.layout_),
      control_(other.control_),
      claim_word_(other.claim_word_),
      generation_(other.generation_),
      previous_pid_(other.previous_pid_),
      latest_(other.latest_),
      ring_(other.ring_) {
  other.segment_ = nullptr;
}

void Writer::check_open(size_t size) const {
  if (!segment_) throw Error(ErrorCode::kInvalidArgument, "the writer is closed");
  if (generation_ != fork_generation()) {
    throw Error(ErrorCode::kWriterBusy,
                "channel '" + layout_->spec.name + "': this writer was opened by the parent of this forked process; "
                    "the claim is the parent's. Open the child's own writer (bus.writer('" + layout_->spec.name +
                    "') in the child) once the parent has closed its writer or exited",
                layout_->spec.name);
  }
  check_size(*layout_, size, "a record");
}

void Writer::corrupt_head(uint64_t head) const { throw corrupt_channel(*segment_, *layout_, head, 0); }

uint64_t Writer::write(const void* record, size_t size) {
  check_open(size);
  const auto* bytes = static_cast<const std::byte*>(record);
  uint64_t seq = 0;
  uint64_t head = 0;
  const int64_t t = monotonic_ns();
  segment_->access([&] {
    seq = latest_ ? latest_->publish(bytes, t) : ring_->publish(bytes, 1, t);
    if (seq == 0) head = control_->head.load(std::memory_order_relaxed);
  });
  if (seq == 0) corrupt_head(head);
  return seq;
}

uint64_t Writer::write_many(const void* records, size_t count, size_t record_size) {
  check_open(record_size);
  const auto* bytes = static_cast<const std::byte*>(records);
  uint64_t seq = 0;
  if (count == 0) {
    segment_->access([&] { seq = control_->head.load(std::memory_order_relaxed); });
    return seq;
  }
  const int64_t t = monotonic_ns();
  uint64_t head = 0;
  segment_->access([&] {
    if (ring_) {
      seq = ring_->publish(bytes, count, t);
    } else {
      for (size_t i = 0; i < count && (i == 0 || seq != 0); ++i) seq = latest_->publish(bytes + i * record_size, t);
    }
    if (seq == 0) head = control_->head.load(std::memory_order_relaxed);
  });
  if (seq == 0) corrupt_head(head);
  return seq;
}

uint64_t Writer::write_at(const void* records, size_t count, size_t record_size, uint64_t first_seq,
                          const int64_t* t_ns) {
  check_open(record_size);
  if (first_seq == 0 || first_seq >= kMaxSequence - count) {
    throw Error(ErrorCode::kInvalidArgument, "channel '" + layout_->spec.name + "': a mirrored record's sequence "
                                                 "number must be 1 .. 2^62, got " + std::to_string(first_seq));
  }
  const auto* bytes = static_cast<const std::byte*>(records);
  uint64_t head = 0;
  uint64_t result = 0;
  segment_->access([&] {
    if (count == 0) {
      result = control_->head.load(std::memory_order_relaxed);
    } else if (ring_) {
      result = ring_->publish_at(bytes, count, first_seq, t_ns);
    } else {  // latest: only the newest matters
      result = latest_->publish_at(bytes + (count - 1) * record_size, first_seq + count - 1, t_ns[count - 1]);
    }
    if (result == 0) head = control_->head.load(std::memory_order_relaxed);
  });
  if (result == 0) corrupt_head(head);
  return result;
}

void Writer::close() noexcept {
  if (!segment_) return;
  // A forked child must not release the parent's claim: it only drops its copy.
  if (generation_ == fork_generation()) {
    try {
      segment_->access([&] { release_claim(control_->claim, claim_word_); }, /*allow_removed=*/true);
    } catch (...) {  // truncated under us: nothing left to release
    }
  }
  segment_.reset();
}

LatestReader::LatestReader(std::shared_ptr<Segment> segment, size_t channel, Start start)
    : segment_(std::move(segment)),
      layout_(&layout_of(*segment_, channel, Kind::kLatest, "latest reader")),
      slot_(segment_->control(channel), segment_->slots(channel), layout_->slot_size, layout_->record_size) {
  if (start == Start::kNow) {
    segment_->access([&] { last_seq_ = std::min(slot_.head(), kMaxSequence); });
  }
}

ReadResult LatestReader::read(void* out, size_t size) {
  check_size(*layout_, size, "a buffer");
  ReadResult r;
  segment_->access([&] { r = slot_.read(static_cast<std::byte*>(out)); });
  if (r.corrupt) throw corrupt_channel(*segment_, *layout_, r.bad_head, r.stamp);
  if (r.seq > last_seq_) last_seq_ = r.seq;
  return r;
}

bool LatestReader::has_new() const {
  bool yes = false;
  segment_->access([&] { yes = slot_.head() > last_seq_; });
  return yes;
}

WaitStatus LatestReader::wait_new(int64_t deadline_ns) const {
  WaitStatus s = WaitStatus::kTimeout;
  segment_->access([&] { s = slot_.wait_newer(last_seq_, deadline_ns); });
  return s;
}

ReadResult LatestReader::wait(void* out, size_t size, int64_t deadline_ns, WaitStatus* status) {
  check_size(*layout_, size, "a buffer");
  const WaitStatus s = wait_new(deadline_ns);
  if (status != nullptr) *status = s;
  if (s != WaitStatus::kReady) return {};
  return read(out, size);
}

StreamReader::StreamReader(std::shared_ptr<Segment> segment, size_t channel, Start start)
    : segment_(std::move(segment)),
      layout_(&layout_of(*segment_, channel, Kind::kStream, "stream reader")),
      ring_(segment_->control(channel), segment_->slots(channel), layout_->slot_size, layout_->record_size,
            layout_->spec.capacity) {
  segment_->access([&] { cursor_ = start == Start::kNow ? ring_.cursor_at_end() : ring_.cursor_at_oldest(); });
}

size_t StreamReader::read(void* out, uint64_t* seqs, int64_t* t_ns, size_t max, uint64_t* lost_now) {
  StreamRead r;
  segment_->access([&] { r = ring_.read(cursor_, static_cast<std::byte*>(out), seqs, t_ns, max); });
  if (r.corrupt) throw corrupt_channel(*segment_, *layout_, r.seq, r.stamp);
  if (lost_now != nullptr) *lost_now = r.lost_now;
  return r.count;
}

WaitStatus StreamReader::wait(int64_t deadline_ns) const {
  WaitStatus s = WaitStatus::kTimeout;
  segment_->access([&] { s = ring_.wait_new(cursor_, deadline_ns); });
  return s;
}

uint64_t StreamReader::available() const {
  uint64_t n = 0;
  segment_->access([&] { n = ring_.available(cursor_); });
  return n;
}

Bus Bus::create(const std::string& ns, const Table& table, bool replace_stale, mode_t mode) {
  return Bus(Segment::create(ns, table, replace_stale, mode));
}

Bus Bus::attach(const std::string& ns, const Table* expected) {
  Bus bus(Segment::attach(ns));
  if (expected != nullptr) {
    if (auto diff = bus.table().first_difference(*expected)) {
      throw Error(diff->code(), Segment::path(ns) + ": " + diff->what(), diff->channel(), diff->field());
    }
  }
  return bus;
}

size_t Bus::index(std::string_view channel) const {
  const ChannelLayout& ch = table().channel(channel);
  return static_cast<size_t>(&ch - table().channels().data());
}

std::vector<ChannelInfo> Bus::info() const {
  const auto& channels = table().channels();
  std::vector<ChannelInfo> out(channels.size());
  std::vector<uint64_t> claim_words(channels.size()), claim_ticks(channels.size());
  for (size_t i = 0; i < channels.size(); ++i) {  // what allocates, outside the guarded section
    out[i].name = channels[i].spec.name;
    out[i].kind = channels[i].spec.kind;
    out[i].capacity = channels[i].spec.capacity;
    out[i].record_size = channels[i].record_size;
  }
  segment_->access([&] {
    for (size_t i = 0; i < channels.size(); ++i) {
      const ChannelLayout& ch = channels[i];
      const ChannelControl* c = segment_->control(i);
      const uint64_t head = c->head.load(std::memory_order_acquire);
      // The next record's slot: record head + 1 goes to slot (head + 1) % slot_count (seqlock.hpp, ring.hpp).
      const size_t next_slot = ch.spec.kind == Kind::kLatest ? (head + 1) % LatestSlot::kSlots
                                                             : head % ch.spec.capacity;
      const uint64_t stamp = slot_header(segment_->slots(i) + next_slot * ch.slot_size)->stamp.load(
          std::memory_order_acquire);
      out[i].seq = head;
      out[i].last_write_ns = c->last_write_ns.load(std::memory_order_relaxed);
      out[i].lost_total = c->lost_total.load(std::memory_order_relaxed);
      out[i].takeovers = c->takeovers.load(std::memory_order_relaxed);
      out[i].writing = stamp == writing_stamp(head + 1);
      claim_words[i] = c->claim.word.load(std::memory_order_acquire);
      claim_ticks[i] = c->claim.start_ticks.load(std::memory_order_relaxed);
    }
  }, /*allow_removed=*/true);
  for (size_t i = 0; i < channels.size(); ++i) {  // liveness reads /proc: after the guarded section
    out[i].writer_pid = static_cast<int32_t>(claim_words[i] & kClaimPidMask);
    const uint64_t ticks = (claim_words[i] & kClaimPendingBit) ? 0 : claim_ticks[i];
    out[i].writer_alive = out[i].writer_pid != 0 && process_alive(out[i].writer_pid, ticks);
  }
  return out;
}

}  // namespace ballu::bus

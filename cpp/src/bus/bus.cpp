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

}  // namespace

Writer::Writer(std::shared_ptr<Segment> segment, size_t channel)
    : segment_(std::move(segment)),
      layout_(&segment_->table().channels().at(channel)),
      control_(segment_->control(channel)) {
  const ClaimResult claim = acquire_claim(control_->claim, ProcessIdentity::self(), layout_->spec.name);
  claim_word_ = claim.word;
  previous_pid_ = claim.previous_pid;
  if (previous_pid_ != 0) control_->takeovers.fetch_add(1, std::memory_order_relaxed);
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
      previous_pid_(other.previous_pid_),
      latest_(other.latest_),
      ring_(other.ring_) {
  other.segment_ = nullptr;
}

void Writer::check_open(size_t size) const {
  if (!segment_) throw Error(ErrorCode::kInvalidArgument, "the writer is closed");
  check_size(*layout_, size, "a record");
}

uint64_t Writer::write(const void* record, size_t size) {
  check_open(size);
  const auto* bytes = static_cast<const std::byte*>(record);
  if (latest_) return latest_->publish(bytes, monotonic_ns());
  return ring_->publish(bytes, 1, monotonic_ns());
}

uint64_t Writer::write_many(const void* records, size_t count, size_t record_size) {
  check_open(record_size);
  const auto* bytes = static_cast<const std::byte*>(records);
  if (count == 0) return control_->head.load(std::memory_order_relaxed);
  const int64_t t = monotonic_ns();
  if (ring_) return ring_->publish(bytes, count, t);
  uint64_t seq = 0;
  for (size_t i = 0; i < count; ++i) seq = latest_->publish(bytes + i * record_size, t);
  return seq;
}

void Writer::close() noexcept {
  if (!segment_) return;
  release_claim(control_->claim, claim_word_);
  segment_.reset();
}

LatestReader::LatestReader(std::shared_ptr<Segment> segment, size_t channel)
    : segment_(std::move(segment)),
      layout_(&layout_of(*segment_, channel, Kind::kLatest, "latest reader")),
      slot_(segment_->control(channel), segment_->slots(channel), layout_->slot_size, layout_->record_size) {}

ReadResult LatestReader::read(void* out, size_t size) {
  check_size(*layout_, size, "a buffer");
  const ReadResult r = slot_.read(static_cast<std::byte*>(out));
  if (r.seq > last_seq_) last_seq_ = r.seq;
  return r;
}

ReadResult LatestReader::wait(void* out, size_t size, int64_t deadline_ns, WaitStatus* status) {
  check_size(*layout_, size, "a buffer");
  const WaitStatus s = slot_.wait_newer(last_seq_, deadline_ns);
  if (status != nullptr) *status = s;
  if (s != WaitStatus::kReady) return {};
  return read(out, size);
}

StreamReader::StreamReader(std::shared_ptr<Segment> segment, size_t channel, Start start)
    : segment_(std::move(segment)),
      layout_(&layout_of(*segment_, channel, Kind::kStream, "stream reader")),
      ring_(segment_->control(channel), segment_->slots(channel), layout_->slot_size, layout_->record_size,
            layout_->spec.capacity),
      cursor_(start == Start::kNow ? ring_.cursor_at_end() : ring_.cursor_at_oldest()) {}

size_t StreamReader::read(void* out, uint64_t* seqs, int64_t* t_ns, size_t max, uint64_t* lost_now) {
  return ring_.read(cursor_, static_cast<std::byte*>(out), seqs, t_ns, max, lost_now);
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
  std::vector<ChannelInfo> out;
  for (size_t i = 0; i < table().channels().size(); ++i) {
    const ChannelLayout& ch = table().channels()[i];
    const ChannelControl* c = segment_->control(i);
    const ClaimHolder holder = claim_holder(c->claim);
    const uint64_t head = c->head.load(std::memory_order_acquire);
    // The next record's slot: record head + 1 goes to slot (head + 1) % slot_count (seqlock.hpp, ring.hpp).
    const size_t next_slot = ch.spec.kind == Kind::kLatest ? (head + 1) % LatestSlot::kSlots
                                                           : head % ch.spec.capacity;
    const uint64_t stamp = slot_header(segment_->slots(i) + next_slot * ch.slot_size)->stamp.load(
        std::memory_order_acquire);
    out.push_back(ChannelInfo{ch.spec.name, ch.spec.kind, ch.spec.capacity, ch.record_size, head,
                              c->last_write_ns.load(std::memory_order_relaxed), holder.pid, holder.alive,
                              c->lost_total.load(std::memory_order_relaxed),
                              c->takeovers.load(std::memory_order_relaxed), stamp == writing_stamp(head + 1)});
  }
  return out;
}

}  // namespace ballu::bus

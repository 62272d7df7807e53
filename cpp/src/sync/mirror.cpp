#include "ballu/sync/mirror.hpp"

#include <algorithm>

#include "ballu/bus/clock.hpp"

namespace ballu::sync {

namespace {
const bus::ChannelLayout& layout(const bus::Bus& b, const std::string& channel) {
  return b.table().channel(channel);
}
}  // namespace

Outbound::Outbound(const bus::Bus& b, const std::string& channel, uint16_t id)
    : name_(channel), id_(id), kind_(layout(b, channel).spec.kind), record_size_(layout(b, channel).record_size) {
  if (kind_ == bus::Kind::kLatest) {
    latest_.emplace(b.latest_reader(channel, bus::Start::kOldest));
  } else {
    stream_.emplace(b.stream_reader(channel, bus::Start::kOldest));
  }
}

bool Outbound::poll(std::vector<std::byte>& msg, uint32_t max_records) {
  max_records = std::clamp<uint32_t>(max_records, 1, kMaxRecords);
  if (latest_) {
    buf_.resize(record_size_);
    const bus::ReadResult r = latest_->read(buf_.data(), buf_.size());
    if (r.seq == 0 || r.corrupt || r.seq <= last_sent_seq_) return false;
    last_sent_seq_ = r.seq;
    encode_data(msg, id_, static_cast<uint8_t>(kind_), r.seq, 1, record_size_, buf_.data(), &r.t_ns);
    ++sent_;
    return true;
  }
  buf_.resize(size_t{max_records} * record_size_);
  seqs_.resize(max_records);
  t_.resize(max_records);
  const size_t n = stream_->read(buf_.data(), seqs_.data(), t_.data(), max_records);
  if (n == 0) return false;
  // One DATA message carries consecutive numbers: stop at the first jump (a loss here); the rest goes in
  // the next message.
  size_t run = 1;
  while (run < n && seqs_[run] == seqs_[run - 1] + 1) ++run;
  encode_data(msg, id_, static_cast<uint8_t>(kind_), seqs_[0], static_cast<uint32_t>(run), record_size_,
              buf_.data(), t_.data());
  if (run < n) stream_->seek(seqs_[run]);  // re-read the rest next time (still in the ring, or counted lost)
  sent_ += run;
  return true;
}

void Outbound::resume(uint64_t next_seq) {
  if (stream_) {
    stream_->seek(next_seq);
  } else {
    last_sent_seq_ = next_seq == 0 ? 0 : next_seq - 1;
  }
}

void Outbound::wait(int64_t deadline_ns) {
  if (latest_) {
    if (latest_->last_seq() <= last_sent_seq_ && !latest_->has_new()) latest_->wait_new(deadline_ns);
  } else {
    stream_->wait(deadline_ns);
  }
}

bool Outbound::ready() const {
  if (latest_) return latest_->has_new();
  return stream_->available() > 0;
}

uint64_t Outbound::lost_here() const noexcept { return stream_ ? stream_->lost() : 0; }

Inbound::Inbound(const bus::Bus& b, const std::string& channel, uint16_t id)
    : name_(channel), id_(id), writer_(b.writer(channel)), kind_(writer_.channel().spec.kind) {
  for (const bus::ChannelInfo& c : b.info()) {
    if (c.name == channel) head_ = c.seq;  // a restarted receiver continues from what its bus holds
  }
}

std::string Inbound::apply(const DataView& d) {
  if (d.kind != static_cast<uint8_t>(kind_)) {
    return "channel '" + name_ + "': the peer sends it as a " + (d.kind == 1 ? "latest" : "stream") + " channel";
  }
  if (d.record_size != writer_.record_size()) {
    return "channel '" + name_ + "': the peer's records are " + std::to_string(d.record_size) + " bytes, ours " +
           std::to_string(writer_.record_size());
  }
  recs_.resize(size_t{d.count} * d.record_size);
  t_.resize(d.count);
  for (uint32_t i = 0; i < d.count; ++i) {
    std::copy_n(d.record(i), d.record_size, recs_.data() + size_t{i} * d.record_size);
    t_[i] = d.t_ns(i);
  }
  head_ = writer_.write_at(recs_.data(), d.count, d.record_size, d.first_seq + base_, t_.data());
  last_t_ = t_[d.count - 1];
  received_ += d.count;
  return "";
}

}  // namespace ballu::sync

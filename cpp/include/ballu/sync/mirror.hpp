// Mirroring one channel across the link: the sending side's `Outbound` turns what is new on a local channel
// into DATA messages, the receiving side's `Inbound` writes them into the same channel of its own bus with the
// sender's sequence numbers and publish times (Writer::write_at, ring.hpp).
//
//   latest  coalesced: only the newest record is sent, and only when it changed (freshness over completeness);
//           the receiver's head jumps to the sender's number.
//   stream  every record, in order, in batches; a record the sender's own reader lost (its ring lapped it:
//           the link was slower than the writer) is not sent, and shows on the receiver as a jump in numbers,
//           i.e. as exactly that many lost records; after a reconnect the receiver says where it is (RESUME
//           with its head + 1) and the sender seeks there: nothing it still holds is lost, nothing is sent
//           twice (a resend would be dropped anyway: write_at ignores numbers it has).
//
// Not thread-safe: one thread per Outbound (it blocks in wait()), one receiving thread for all Inbounds.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "ballu/bus/bus.hpp"
#include "ballu/sync/messages.hpp"

namespace ballu::sync {

class Outbound {
 public:
  Outbound(const bus::Bus& bus, const std::string& channel, uint16_t id);

  // What is new since the last call, as one DATA message in `msg`; false when nothing is new.
  bool poll(std::vector<std::byte>& msg, uint32_t max_records = 256);
  // The receiver holds everything before `next_seq` (RESUME): stream — send from there on; latest — send the
  // newest again if it is at least that new.
  void resume(uint64_t next_seq);
  // Blocks until something new may be there (or the deadline, CLOCK_MONOTONIC ns).
  void wait(int64_t deadline_ns);
  // Whether poll() may have something: a cheap check, for a short busy wait before wait().
  bool ready() const;

  uint16_t id() const noexcept { return id_; }
  const std::string& name() const noexcept { return name_; }
  bus::Kind kind() const noexcept { return kind_; }
  uint64_t records_sent() const noexcept { return sent_; }
  uint64_t lost_here() const noexcept;  // stream: records this side's reader lost (the link too slow)

 private:
  std::string name_;
  uint16_t id_;
  bus::Kind kind_;
  uint32_t record_size_;
  std::optional<bus::LatestReader> latest_;
  std::optional<bus::StreamReader> stream_;
  uint64_t last_sent_seq_ = 0;  // latest
  uint64_t sent_ = 0;
  std::vector<std::byte> buf_;
  std::vector<uint64_t> seqs_;
  std::vector<int64_t> t_;
};

class Inbound {
 public:
  Inbound(const bus::Bus& bus, const std::string& channel, uint16_t id);  // claims the channel's writer

  // Writes a DATA message's records (numbered first_seq + base() here); "" on success, else why it was
  // refused (wrong kind or record size).
  std::string apply(const DataView& d);
  uint64_t head() const noexcept { return head_; }  // the newest local number held (0: none)
  // Local numbers are the sender's + base (epoch_store.hpp: a new base when the sender's bus was recreated).
  uint64_t base() const noexcept { return base_; }
  void set_base(uint64_t base) noexcept { base_ = base <= head_ ? base : head_; }
  // The sender's number to resume from (RESUME): everything before it is here.
  uint64_t next_wanted() const noexcept { return head_ - base_ + 1; }
  int64_t last_remote_t_ns() const noexcept { return last_t_; }  // the sender's publish time of the newest
  uint64_t records_received() const noexcept { return received_; }
  const std::string& name() const noexcept { return name_; }

 private:
  std::string name_;
  uint16_t id_;
  bus::Writer writer_;
  bus::Kind kind_;
  uint64_t head_ = 0;
  uint64_t base_ = 0;
  int64_t last_t_ = 0;
  uint64_t received_ = 0;
  std::vector<std::byte> recs_;
  std::vector<int64_t> t_;
};

}  // namespace ballu::sync

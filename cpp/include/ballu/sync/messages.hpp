// The sync daemon's messages, inside the secure channel (one message per sealed frame; the frame layer bounds
// their size). Little-endian, fixed layouts, every read bounds-checked: a malformed message is a status, never
// an out-of-bounds read (fuzzed in cpp/tests/sync/test_messages.cpp).
//
//   DATA    type 1 | u16 channel id | u8 kind | u64 first_seq | u32 count | u32 record_size |
//           count × (i64 publish t_ns | record bytes)
//           consecutive records of one channel, numbered first_seq, first_seq + 1, ... on the sender's bus;
//           kind is the channel's (1 latest, 2 stream), checked against the receiver's table
//   ACK     type 2 | u16 channel id | u64 seq         the receiver holds every record up to seq (its head)
//   RESUME  type 3 | u16 channel id | u64 next_seq    after a (re)connect: send from next_seq on
//   PING    type 4 | i64 t_send                        sender's CLOCK_MONOTONIC
//   PONG    type 5 | i64 t_send | i64 t_peer           the echoed t_send and the peer's clock at the echo:
//           RTT = now − t_send; clock offset (peer − us) ≈ t_peer − (t_send + now) / 2 (NTP's estimate)
// Control sessions (daemon.hpp) carry only these three:
//   CONTROL       type 6 | bytes (at least 1)   a piece of the byte stream to or from the robot's agent
//   CONTROL_ERROR type 7 | text                 the server's reason for ending the session (the agent's
//                                               socket cannot be connected...), sent as its final message
//   CONTROL_END   type 8                        the agent closed its end: nothing more will come (final)
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

namespace ballu::sync {

enum class MsgType : uint8_t {
  kData = 1, kAck = 2, kResume = 3, kPing = 4, kPong = 5, kControl = 6, kControlError = 7, kControlEnd = 8
};

enum class MsgStatus : uint8_t { kOk = 0, kTruncated, kUnknownType, kBadLength, kBadCount };

inline const char* to_string(MsgStatus s) noexcept {
  switch (s) {
    case MsgStatus::kOk: return "ok";
    case MsgStatus::kTruncated: return "truncated message";
    case MsgStatus::kUnknownType: return "unknown message type";
    case MsgStatus::kBadLength: return "message length does not match its contents";
    case MsgStatus::kBadCount: return "record count or size out of range";
  }
  return "?";
}

inline constexpr size_t kDataHeader = 1 + 2 + 1 + 8 + 4 + 4;
inline constexpr uint32_t kMaxRecordSize = 1u << 20;
inline constexpr uint32_t kMaxRecords = 4096;

struct DataView {  // a parsed DATA message: views into the message buffer
  uint16_t channel = 0;
  uint8_t kind = 0;
  uint64_t first_seq = 0;
  uint32_t count = 0;
  uint32_t record_size = 0;
  const std::byte* body = nullptr;  // count × (8 + record_size) bytes
  int64_t t_ns(size_t i) const noexcept {
    int64_t t;
    std::memcpy(&t, body + i * (8 + record_size), 8);
    return t;
  }
  const std::byte* record(size_t i) const noexcept { return body + i * (8 + record_size) + 8; }
};

struct Msg {
  MsgType type{};
  DataView data;        // kData
  uint16_t channel = 0;  // kAck, kResume
  uint64_t seq = 0;      // kAck: held up to; kResume: next wanted
  int64_t t_send = 0;    // kPing, kPong
  int64_t t_peer = 0;    // kPong
  std::span<const std::byte> payload;  // kControl: the bytes; kControlError: the text
};

namespace detail {
template <class T>
void put(std::vector<std::byte>& out, T v) {
  const auto* p = reinterpret_cast<const std::byte*>(&v);
  out.insert(out.end(), p, p + sizeof v);
}
template <class T>
T get(const std::byte* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
}  // namespace detail

// DATA with `count` records: `records` contiguous (record_size each), `t_ns` their publish times.
inline void encode_data(std::vector<std::byte>& out, uint16_t channel, uint8_t kind, uint64_t first_seq,
                        uint32_t count, uint32_t record_size, const std::byte* records, const int64_t* t_ns) {
  out.clear();
  out.reserve(kDataHeader + count * (8 + size_t{record_size}));
  detail::put(out, MsgType::kData);
  detail::put(out, channel);
  detail::put(out, kind);
  detail::put(out, first_seq);
  detail::put(out, count);
  detail::put(out, record_size);
  for (uint32_t i = 0; i < count; ++i) {
    detail::put(out, t_ns[i]);
    out.insert(out.end(), records + size_t{i} * record_size, records + size_t{i + 1} * record_size);
  }
}

inline void encode_seq(std::vector<std::byte>& out, MsgType type, uint16_t channel, uint64_t seq) {
  out.clear();
  detail::put(out, type);
  detail::put(out, channel);
  detail::put(out, seq);
}

inline void encode_ping(std::vector<std::byte>& out, int64_t t_send) {
  out.clear();
  detail::put(out, MsgType::kPing);
  detail::put(out, t_send);
}

inline void encode_pong(std::vector<std::byte>& out, int64_t t_send, int64_t t_peer) {
  out.clear();
  detail::put(out, MsgType::kPong);
  detail::put(out, t_send);
  detail::put(out, t_peer);
}

// CONTROL (bytes) or CONTROL_ERROR (text): the type, then the bytes as they are.
inline void encode_control(std::vector<std::byte>& out, MsgType type, std::span<const std::byte> bytes) {
  out.resize(1 + bytes.size());  // sized first: GCC 12's -Wstringop-overflow misreads insert-after-put here
  out[0] = static_cast<std::byte>(type);
  if (!bytes.empty()) std::memcpy(out.data() + 1, bytes.data(), bytes.size());
}

inline MsgStatus parse(std::span<const std::byte> m, Msg& out) noexcept {
  using detail::get;
  if (m.empty()) return MsgStatus::kTruncated;
  const auto type = static_cast<uint8_t>(m[0]);
  const std::byte* p = m.data() + 1;
  const size_t n = m.size();
  switch (type) {
    case static_cast<uint8_t>(MsgType::kData): {
      if (n < kDataHeader) return MsgStatus::kTruncated;
      DataView d;
      d.channel = get<uint16_t>(p);
      d.kind = get<uint8_t>(p + 2);
      d.first_seq = get<uint64_t>(p + 3);
      d.count = get<uint32_t>(p + 11);
      d.record_size = get<uint32_t>(p + 15);
      if (d.count == 0 || d.count > kMaxRecords || d.record_size == 0 || d.record_size > kMaxRecordSize) {
        return MsgStatus::kBadCount;
      }
      const uint64_t body = uint64_t{d.count} * (8 + uint64_t{d.record_size});
      if (n - kDataHeader != body) return MsgStatus::kBadLength;
      d.body = m.data() + kDataHeader;
      out.type = MsgType::kData;
      out.data = d;
      return MsgStatus::kOk;
    }
    case static_cast<uint8_t>(MsgType::kAck):
    case static_cast<uint8_t>(MsgType::kResume):
      if (n != 1 + 2 + 8) return n < 11 ? MsgStatus::kTruncated : MsgStatus::kBadLength;
      out.type = static_cast<MsgType>(type);
      out.channel = get<uint16_t>(p);
      out.seq = get<uint64_t>(p + 2);
      return MsgStatus::kOk;
    case static_cast<uint8_t>(MsgType::kPing):
      if (n != 1 + 8) return n < 9 ? MsgStatus::kTruncated : MsgStatus::kBadLength;
      out.type = MsgType::kPing;
      out.t_send = get<int64_t>(p);
      return MsgStatus::kOk;
    case static_cast<uint8_t>(MsgType::kPong):
      if (n != 1 + 16) return n < 17 ? MsgStatus::kTruncated : MsgStatus::kBadLength;
      out.type = MsgType::kPong;
      out.t_send = get<int64_t>(p);
      out.t_peer = get<int64_t>(p + 8);
      return MsgStatus::kOk;
    case static_cast<uint8_t>(MsgType::kControl):
      if (n < 2) return MsgStatus::kTruncated;
      [[fallthrough]];
    case static_cast<uint8_t>(MsgType::kControlError):
      out.type = static_cast<MsgType>(type);
      out.payload = m.subspan(1);
      return MsgStatus::kOk;
    case static_cast<uint8_t>(MsgType::kControlEnd):
      if (n != 1) return MsgStatus::kBadLength;
      out.type = MsgType::kControlEnd;
      return MsgStatus::kOk;
    default:
      return MsgStatus::kUnknownType;
  }
}

}  // namespace ballu::sync

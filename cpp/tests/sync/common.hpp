// Helpers shared by the sync protocol tests: byte spans, a channel table, and an in-memory handshake.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <vector>

#include "ballu/bus/layout.hpp"
#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/key.hpp"
#include "ballu/sync/secure_channel.hpp"

namespace sync_test {

using namespace ballu::sync;
using ballu::bus::ChannelSpec;
using ballu::bus::Kind;
using ballu::bus::Table;

inline std::vector<std::byte> bytes(std::string_view s) {
  std::vector<std::byte> out(s.size());
  if (!s.empty()) std::memcpy(out.data(), s.data(), s.size());
  return out;
}
inline std::string text(std::span<const std::byte> b) { return std::string(reinterpret_cast<const char*>(b.data()), b.size()); }

inline bool contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

inline Psk test_psk(uint8_t seed) {
  Psk p;
  for (size_t i = 0; i < p.bytes.size(); ++i) p.bytes[i] = static_cast<uint8_t>(seed * 31 + i);
  return p;
}

inline Table robot_table(const char* accel_type = "float32[3]") {
  using ballu::bus::parse_field;
  return Table::from_specs(
      {ChannelSpec{"imu", Kind::kStream, 64, {parse_field("t_ns", "int64"), parse_field("accel_m_per_s2", accel_type)}},
       ChannelSpec{"servo_cmd", Kind::kLatest, 0, {parse_field("t_ns", "int64"), parse_field("pulse_us", "float32[2]")}}});
}

inline Hello local_hello(const Table& table, const char* ns = "robot") {
  Hello h;
  h.ns = ns;
  h.channels = channel_schemas(table);
  return h;
}

// Runs two handshakes against each other in memory until neither has frames to send. `tamper` may change
// frame number n (counting all frames both ways, from 0) before delivery.
template <class Tamper>
void run(Handshake& client, Handshake& server, Tamper tamper) {
  int n = 0;
  for (int round = 0; round < 8; ++round) {
    auto c = client.outgoing();
    auto s = server.outgoing();
    if (c.empty() && s.empty()) break;
    for (auto& f : c) {
      tamper(n++, f);
      server.receive(f);
    }
    for (auto& f : s) {
      tamper(n++, f);
      client.receive(f);
    }
  }
}
inline void run(Handshake& client, Handshake& server) {
  run(client, server, [](int, std::vector<std::byte>&) {});
}

}  // namespace sync_test

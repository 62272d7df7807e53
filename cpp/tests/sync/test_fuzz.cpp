// A deterministic mutation fuzzer over the protocol's parsers: valid HELLOs, AUTHs, framed streams and
// secure-channel frames, mutated by a seeded PRNG (bit flips, byte sets, truncations, insertions, deletions,
// duplications, length fields set to extremes), through FrameReader, parse_hello, Handshake::receive and
// SecureChannel::open. Each input must give a status (no crash, no sanitizer report, no exception), and the
// results must be consistent: a HELLO that parses re-encodes to the same bytes, a mutated AUTH never
// authenticates, frames never exceed the limit. BALLU_FUZZ_ITERATIONS overrides the count (default 100 000).
#include <chrono>
#include <cstdio>
#include <cstdlib>

#include "check.hpp"
#include "sync/common.hpp"

using namespace sync_test;

namespace {

// splitmix64: small, seeded, the same sequence on every platform.
struct Rng {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9E37'79B9'7F4A'7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58'476D'1CE4'E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D0'49BB'1331'11EBULL;
    return z ^ (z >> 31);
  }
  size_t below(size_t n) { return n == 0 ? 0 : static_cast<size_t>(next() % n); }
  std::byte byte() { return static_cast<std::byte>(next() & 0xff); }
};

void put_le(std::vector<std::byte>& v, size_t at, uint64_t value, size_t width) {
  for (size_t i = 0; i < width && at + i < v.size(); ++i) v[at + i] = static_cast<std::byte>((value >> (8 * i)) & 0xff);
}

// One to four mutations of `in`. `length_offsets`: where the format has length fields (so the extremes hit them
// often, not only by chance).
std::vector<std::byte> mutate(Rng& rng, std::vector<std::byte> v, const std::vector<std::pair<size_t, size_t>>& length_offsets) {
  const size_t n = 1 + rng.below(4);
  for (size_t m = 0; m < n; ++m) {
    switch (rng.below(9)) {
      case 0:  // bit flip
        if (!v.empty()) v[rng.below(v.size())] ^= static_cast<std::byte>(1u << rng.below(8));
        break;
      case 1:  // random byte
        if (!v.empty()) v[rng.below(v.size())] = rng.byte();
        break;
      case 2:  // truncation
        v.resize(rng.below(v.size() + 1));
        break;
      case 3: {  // insertion of 1..16 random bytes
        const size_t at = rng.below(v.size() + 1), k = 1 + rng.below(16);
        std::vector<std::byte> ins(k);
        for (auto& b : ins) b = rng.byte();
        v.insert(v.begin() + static_cast<std::ptrdiff_t>(at), ins.begin(), ins.end());
        break;
      }
      case 4: {  // deletion of a range
        if (v.empty()) break;
        const size_t at = rng.below(v.size()), k = 1 + rng.below(std::min<size_t>(32, v.size() - at));
        v.erase(v.begin() + static_cast<std::ptrdiff_t>(at), v.begin() + static_cast<std::ptrdiff_t>(at + k));
        break;
      }
      case 5: {  // duplication of a chunk
        if (v.empty() || v.size() > 4096) break;
        const size_t at = rng.below(v.size()), k = 1 + rng.below(std::min<size_t>(64, v.size() - at));
        const std::vector<std::byte> chunk(v.begin() + static_cast<std::ptrdiff_t>(at),
                                           v.begin() + static_cast<std::ptrdiff_t>(at + k));
        v.insert(v.begin() + static_cast<std::ptrdiff_t>(rng.below(v.size() + 1)), chunk.begin(), chunk.end());
        break;
      }
      case 6:
      case 7: {  // a length field set to an extreme
        static const uint64_t kExtremes[] = {0, 1, 0x7f, 0xff, 0xffff, 0x7fff'ffff, 0xffff'ffff, kMaxFrame,
                                             kMaxFrame + 1, kMaxSchemaTextBytes, kMaxSchemaTextBytes + 1, 48, 49, 63, 64,
                                             256, 257};
        const uint64_t value = kExtremes[rng.below(std::size(kExtremes))] + (rng.below(4) == 0 ? rng.below(3) : 0);
        if (!length_offsets.empty() && rng.below(4) != 0) {
          const auto& [at, width] = length_offsets[rng.below(length_offsets.size())];
          put_le(v, at, value, width);
        } else if (!v.empty()) {
          put_le(v, rng.below(v.size()), value, rng.below(2) ? 2 : 4);
        }
        break;
      }
      default:  // a random byte string
        v.resize(rng.below(64));
        for (auto& b : v) b = rng.byte();
        break;
    }
  }
  return v;
}

// The offsets of the length fields of an encoded HELLO (u16 ns, u16 count, per channel u16 name + u32 text),
// and of the version and the session kinds.
std::vector<std::pair<size_t, size_t>> hello_lengths(const Hello& h) {
  std::vector<std::pair<size_t, size_t>> out;
  size_t at = 8 + 2 + 1 + 1 + 32 + 32 + 8;  // magic, version, role, sessions, nonce, key, bus epoch
  out.push_back({at, 2});
  at += 2 + h.ns.size();
  out.push_back({at, 2});
  at += 2;
  for (const auto& ch : h.channels) {
    out.push_back({at, 2});
    at += 2 + ch.name.size();
    out.push_back({at, 4});
    at += 4 + ch.canonical_text.size();
  }
  out.push_back({8, 2});   // the version
  out.push_back({11, 1});  // the session kinds
  return out;
}

}  // namespace

TEST(mutated_inputs_always_give_a_status) {
  const char* env = std::getenv("BALLU_FUZZ_ITERATIONS");
  const size_t iterations = env ? std::strtoull(env, nullptr, 10) : 100'000;
  const auto start = std::chrono::steady_clock::now();

  // The seeds: a real exchange, captured.
  const Table t = robot_table();
  const Handshake client0(Role::kClient, test_psk(5), local_hello(t, "workstation"));
  const Handshake server0(Role::kServer, test_psk(5), local_hello(t, "robot"));
  Handshake client = client0, server = server0;
  std::vector<std::vector<std::byte>> wire;
  run(client, server, [&](int, std::vector<std::byte>& f) { wire.push_back(f); });
  CHECK(client.status() == HandshakeStatus::kDone);
  CHECK_EQ(wire.size(), size_t{4});
  const std::vector<std::byte>& client_hello = wire[0];
  const std::vector<std::byte>& client_auth = wire[2];
  Handshake server_awaiting_auth = server0;
  (void)server_awaiting_auth.outgoing();
  CHECK(server_awaiting_auth.receive(client_hello) == HandshakeStatus::kContinue);
  // A framed stream: all four handshake frames, the stream header, two sealed records.
  SecureChannel sender(client.keys());
  std::vector<std::byte> record(200), sealed_record;
  for (size_t i = 0; i < record.size(); ++i) record[i] = static_cast<std::byte>(i);
  CHECK(sender.seal(record, sealed_record) == ChannelStatus::kOk);
  std::vector<std::byte> stream;
  std::vector<std::pair<size_t, size_t>> stream_lengths;
  for (const auto& f : wire) {
    stream_lengths.push_back({stream.size(), 4});
    append_frame(stream, f);
  }
  stream_lengths.push_back({stream.size(), 4});
  append_frame(stream, sender.header());
  stream_lengths.push_back({stream.size(), 4});
  append_frame(stream, sealed_record);
  const auto hello_len = hello_lengths(client0.local_hello());
  // A control client's HELLO (no namespace, no channels) as a second seed.
  Hello control;
  control.sessions = session_bit(SessionKind::kControl);
  Handshake control0(Role::kClient, test_psk(5), control);
  const std::vector<std::byte> control_hello = control0.outgoing().at(0);
  const auto control_len = hello_lengths(control0.local_hello());

  Rng rng{0xBA11'0005'EEDULL};
  size_t hello_ok = 0, hello_bad = 0, frames_failed = 0, auth_rejected = 0, open_rejected = 0;
  for (size_t it = 0; it < iterations; ++it) {
    // 1. The frame reader, fed the mutated stream in random pieces.
    {
      const auto s = mutate(rng, stream, stream_lengths);
      FrameReader reader(rng.below(8) == 0 ? 64 : kMaxFrame, rng.below(2) == 0);
      std::span<const std::byte> rest(s);
      while (!rest.empty()) {
        const size_t k = std::min(rest.size(), 1 + rng.below(300));
        const FrameStatus st = reader.push(rest.first(k));
        CHECK(st == FrameStatus::kOk || st == FrameStatus::kOversized || st == FrameStatus::kEmpty);
        rest = rest.subspan(k);
      }
      if (reader.failed()) {
        ++frames_failed;
        CHECK(!reader.error().empty());
      }
      while (auto f = reader.pop()) CHECK(f->size() <= reader.max_frame());
      (void)reader.truncated_at_eof();
    }
    // 2. The HELLO parser, and the server's Handshake::receive awaiting a HELLO.
    {
      const bool ctl = rng.below(4) == 0;
      const auto h = mutate(rng, ctl ? control_hello : client_hello, ctl ? control_len : hello_len);
      const HelloParse p = parse_hello(h);
      CHECK(p.ok() == p.error.empty());
      if (p.ok()) {
        ++hello_ok;
        CHECK(encode_hello(p.hello) == h);  // the encoding is canonical: parse then encode is the identity
      } else {
        ++hello_bad;
      }
      Handshake hs = server0;
      const HandshakeStatus st = hs.receive(h);
      CHECK(st != HandshakeStatus::kDone);
      CHECK((st == HandshakeStatus::kFailed) == !hs.error().empty());
      if (st == HandshakeStatus::kContinue) CHECK(p.ok());
    }
    // 3. Handshake::receive awaiting the AUTH: a mutated AUTH (or HELLO, or random bytes) never authenticates.
    {
      const auto& seed = rng.below(4) == 0 ? client_hello : client_auth;
      const auto a = mutate(rng, seed, {});
      Handshake hs = server_awaiting_auth;
      const HandshakeStatus st = hs.receive(a);
      if (a == client_auth) {
        CHECK(st == HandshakeStatus::kDone);
      } else {
        CHECK(st == HandshakeStatus::kFailed);
        CHECK(!hs.error().empty());
        ++auth_rejected;
      }
    }
    // 4. SecureChannel::open of a mutated record (every 4th iteration: a fresh receiver costs a stream init).
    if (it % 4 == 0) {
      const auto f = mutate(rng, sealed_record, {});
      SecureChannel receiver(server.keys());
      std::vector<std::byte> out;
      CHECK(receiver.open(sender.header(), out) == ChannelStatus::kHeader);
      const ChannelStatus st = receiver.open(f, out);
      if (f == sealed_record) {
        CHECK(st == ChannelStatus::kOk);
      } else {
        CHECK(st == ChannelStatus::kBadFrame || st == ChannelStatus::kTooLarge);
        CHECK(out.empty());
        ++open_rejected;
      }
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("fuzz: %zu iterations in %.1f s: HELLO %zu parsed / %zu refused, %zu streams refused, %zu AUTH "
              "refused, %zu records refused\n",
              iterations, seconds, hello_ok, hello_bad, frames_failed, auth_rejected, open_rejected);
  CHECK(hello_ok > 0 && hello_bad > 0 && frames_failed > 0);
}

// The secure channel: round trip both ways after a real handshake; tampered, replayed, reordered, truncated and
// reflected frames fail with a status and close the receiving side; oversized plaintext is refused; final; and a
// whole session (handshake, headers, records) over one framed byte stream each way, delivered a byte at a time.
#include <optional>

#include "check.hpp"
#include "sync/common.hpp"

using namespace sync_test;

namespace {

struct Pair {
  SecureChannel client;
  SecureChannel server;
};

Pair connected() {
  const Table t = robot_table();
  Handshake c(Role::kClient, test_psk(3), local_hello(t));
  Handshake s(Role::kServer, test_psk(3), local_hello(t));
  run(c, s);
  CHECK(c.status() == HandshakeStatus::kDone);
  Pair p{SecureChannel(c.keys()), SecureChannel(s.keys())};
  std::vector<std::byte> out;
  CHECK(p.server.open(p.client.header(), out) == ChannelStatus::kHeader);
  CHECK(p.client.open(p.server.header(), out) == ChannelStatus::kHeader);
  return p;
}

std::vector<std::byte> sealed(SecureChannel& ch, std::string_view msg) {
  std::vector<std::byte> frame;
  CHECK(ch.seal(bytes(msg), frame) == ChannelStatus::kOk);
  return frame;
}

}  // namespace

TEST(round_trip_both_ways) {
  Pair p = connected();
  std::vector<std::byte> out;
  for (int i = 0; i < 100; ++i) {
    const std::string msg = "record " + std::to_string(i);
    CHECK(p.server.open(sealed(p.client, msg), out) == ChannelStatus::kOk);
    CHECK_EQ(text(out), msg);
    CHECK(p.client.open(sealed(p.server, msg + " back"), out) == ChannelStatus::kOk);
    CHECK_EQ(text(out), msg + " back");
  }
  CHECK(p.server.open(sealed(p.client, ""), out) == ChannelStatus::kOk);  // empty message
  CHECK(out.empty());
  std::vector<std::byte> big(kMaxPlaintext, std::byte{0x5a}), frame;
  CHECK(p.client.seal(big, frame) == ChannelStatus::kOk);
  CHECK_EQ(frame.size(), kMaxPlaintext + kSealOverhead);
  CHECK(p.server.open(frame, out) == ChannelStatus::kOk);
  CHECK(out == big);
  CHECK_EQ(p.client.sealed(), uint64_t{102});
  // The ciphertext is not the plaintext.
  const auto f = sealed(p.client, "secret secret secret");
  CHECK(!contains(text(f), "secret"));
}

TEST(a_tampered_byte_anywhere_fails) {
  const auto probe = [] {
    Pair p = connected();
    return sealed(p.client, "the knee command");
  }();
  for (size_t at = 0; at < probe.size(); ++at) {
    Pair p = connected();
    auto frame = sealed(p.client, "the knee command");
    frame[at] ^= std::byte{0x04};
    std::vector<std::byte> out;
    CHECK(p.server.open(frame, out) == ChannelStatus::kBadFrame);
    CHECK(out.empty());
    CHECK(contains(p.server.error(), "tampered"));
    CHECK(p.server.receive_closed());
    // Sticky: even the genuine next frame is refused now.
    CHECK(p.server.open(sealed(p.client, "next"), out) == ChannelStatus::kClosed);
  }
}

TEST(replayed_reordered_reflected_and_truncated_frames_fail) {
  std::vector<std::byte> out;
  {
    Pair p = connected();
    const auto f1 = sealed(p.client, "one");
    CHECK(p.server.open(f1, out) == ChannelStatus::kOk);
    CHECK(p.server.open(f1, out) == ChannelStatus::kBadFrame);  // replay
  }
  {
    Pair p = connected();
    const auto f1 = sealed(p.client, "one");
    const auto f2 = sealed(p.client, "two");
    CHECK(p.server.open(f2, out) == ChannelStatus::kBadFrame);  // reordered
    (void)f1;
  }
  {
    Pair p = connected();
    (void)sealed(p.client, "dropped");
    CHECK(p.server.open(sealed(p.client, "after a drop"), out) == ChannelStatus::kBadFrame);  // a gap
  }
  {
    Pair p = connected();
    const auto f = sealed(p.client, "to the server");
    CHECK(p.client.open(f, out) == ChannelStatus::kBadFrame);  // reflected to its sender
  }
  {
    Pair p = connected();
    auto f = sealed(p.client, "truncated frame");
    f.pop_back();
    CHECK(p.server.open(f, out) == ChannelStatus::kBadFrame);
  }
  {
    Pair p = connected();
    auto f = sealed(p.client, "x");
    f.resize(kSealOverhead - 1);
    CHECK(p.server.open(f, out) == ChannelStatus::kBadFrame);
    CHECK(contains(p.server.error(), "truncated"));
  }
  {
    // Another session's frame (same PSK) does not open here.
    Pair a = connected();
    Pair b = connected();
    CHECK(b.server.open(sealed(a.client, "cross"), out) == ChannelStatus::kBadFrame);
  }
}

TEST(header_is_required_first) {
  const Table t = robot_table();
  Handshake c(Role::kClient, test_psk(3), local_hello(t));
  Handshake s(Role::kServer, test_psk(3), local_hello(t));
  run(c, s);
  SecureChannel client(c.keys()), server(s.keys());
  std::vector<std::byte> out, frame;
  CHECK(client.seal(bytes("early"), frame) == ChannelStatus::kOk);
  CHECK(server.open(frame, out) == ChannelStatus::kBadFrame);  // not the header
  CHECK(contains(server.error(), "stream header"));
  SecureChannel server2(s.keys());
  auto header = client.header();
  header[3] ^= std::byte{1};
  CHECK(server2.open(header, out) == ChannelStatus::kHeader);  // a header is not authenticated by itself...
  CHECK(server2.open(frame, out) == ChannelStatus::kBadFrame);   // ...but then nothing decrypts
}

TEST(oversized_plaintext_and_frames_are_refused) {
  Pair p = connected();
  std::vector<std::byte> big(kMaxPlaintext + 1), frame, out;
  CHECK(p.client.seal(big, frame) == ChannelStatus::kTooLarge);
  CHECK(contains(p.client.error(), "limit"));
  CHECK(p.client.seal(bytes("still usable"), frame) == ChannelStatus::kOk);
  std::vector<std::byte> huge(kMaxPlaintext + kSealOverhead + 1);
  CHECK(p.server.open(huge, out) == ChannelStatus::kTooLarge);
  CHECK(p.server.receive_closed());
}

TEST(final_message_closes_the_stream) {
  Pair p = connected();
  std::vector<std::byte> frame, out;
  CHECK(p.client.seal(bytes("bye"), frame, true) == ChannelStatus::kOk);
  CHECK(p.client.send_closed());
  std::vector<std::byte> more;
  CHECK(p.client.seal(bytes("more"), more) == ChannelStatus::kClosed);
  CHECK(p.server.open(frame, out) == ChannelStatus::kFinal);
  CHECK_EQ(text(out), std::string("bye"));
  CHECK(p.server.open(frame, out) == ChannelStatus::kClosed);
  SecureChannel moved = std::move(p.server);
  CHECK(moved.receive_closed());
  CHECK(p.client.open(sealed(moved, "after move"), out) == ChannelStatus::kOk);
}

TEST(a_whole_session_over_one_byte_stream) {
  // Both directions as TCP would carry them: framed, then delivered one byte at a time through FrameReader.
  const Table t = robot_table();
  Handshake hc(Role::kClient, test_psk(4), local_hello(t));
  Handshake hs(Role::kServer, test_psk(4), local_hello(t));
  std::vector<std::byte> to_server, to_client;
  FrameReader rs, rc;
  std::optional<SecureChannel> cs, ss;
  std::vector<std::string> got_by_server, got_by_client;
  const auto pump = [](std::vector<std::byte>& wire, FrameReader& reader, auto&& on_frame) {
    for (const std::byte b : wire) {
      CHECK(reader.push(std::span<const std::byte>(&b, 1)) == FrameStatus::kOk);
      while (auto f = reader.pop()) on_frame(*f);
    }
    wire.clear();
  };
  const auto side = [](Handshake& h, std::optional<SecureChannel>& ch, std::vector<std::byte>& out,
                       std::vector<std::string>& got) {
    return [&h, &ch, &out, &got](const std::vector<std::byte>& f) {
      if (!ch) {
        const HandshakeStatus st = h.receive(f);
        CHECK(st != HandshakeStatus::kFailed);
        for (const auto& o : h.outgoing()) append_frame(out, o);
        if (st == HandshakeStatus::kDone) {
          ch.emplace(h.keys());
          append_frame(out, ch->header());
          for (int i = 0; i < 3; ++i) {
            std::vector<std::byte> sealed;
            CHECK(ch->seal(bytes(std::string(role_name(h.role())) + " " + std::to_string(i)), sealed) ==
                  ChannelStatus::kOk);
            append_frame(out, sealed);
          }
        }
        return;
      }
      std::vector<std::byte> plain;
      const ChannelStatus st = ch->open(f, plain);
      CHECK(st == ChannelStatus::kOk || st == ChannelStatus::kHeader);
      if (st == ChannelStatus::kOk) got.push_back(text(plain));
    };
  };
  for (const auto& o : hc.outgoing()) append_frame(to_server, o);
  for (const auto& o : hs.outgoing()) append_frame(to_client, o);
  auto on_server = side(hs, ss, to_client, got_by_server);
  auto on_client = side(hc, cs, to_server, got_by_client);
  for (int round = 0; round < 6 && !(to_server.empty() && to_client.empty()); ++round) {
    pump(to_server, rs, on_server);
    pump(to_client, rc, on_client);
  }
  CHECK(got_by_server == (std::vector<std::string>{"client 0", "client 1", "client 2"}));
  CHECK(got_by_client == (std::vector<std::string>{"server 0", "server 1", "server 2"}));
  CHECK(!rs.truncated_at_eof() && !rc.truncated_at_eof());
}

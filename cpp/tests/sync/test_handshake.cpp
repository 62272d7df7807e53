// The handshake in memory: equal keys both ways; wrong PSK, version mismatch, role clash, schema mismatch (naming
// channel and field) all fail with their message; a tampered byte anywhere in any handshake frame fails; the
// HELLO encoding round-trips and its parser refuses malformed input.
#include <sodium.h>

#include "check.hpp"
#include "sync/common.hpp"

using namespace sync_test;

TEST(full_handshake_gives_equal_keys_both_ways) {
  const Table t = robot_table();
  Handshake client(Role::kClient, test_psk(1), local_hello(t, "workstation"));
  Handshake server(Role::kServer, test_psk(1), local_hello(t, "robot"));
  run(client, server);
  CHECK(client.status() == HandshakeStatus::kDone);
  CHECK(server.status() == HandshakeStatus::kDone);
  CHECK_EQ(client.error(), std::string());
  CHECK(client.keys().tx == server.keys().rx);
  CHECK(client.keys().rx == server.keys().tx);
  CHECK(client.keys().tx != client.keys().rx);
  CHECK(client.keys().transcript == server.keys().transcript);
  CHECK_EQ(client.peer_hello().ns, std::string("robot"));
  CHECK_EQ(server.peer_hello().ns, std::string("workstation"));
  CHECK_EQ(server.peer_hello().channels.size(), size_t{2});
  CHECK(server.peer_hello().channels[0].canonical_text == channel_schemas(t, {"imu"})[0].canonical_text);

  // A second session with the same PSK has different keys (fresh ephemeral keys and nonces).
  Handshake c2(Role::kClient, test_psk(1), local_hello(t));
  Handshake s2(Role::kServer, test_psk(1), local_hello(t));
  run(c2, s2);
  CHECK(c2.status() == HandshakeStatus::kDone);
  CHECK(c2.keys().tx != client.keys().tx);
}

TEST(transcript_and_auth_follow_the_documented_construction) {
  // Recomputed here with libsodium directly, from the frames on the wire.
  const Table t = robot_table();
  Handshake client(Role::kClient, test_psk(1), local_hello(t));
  Handshake server(Role::kServer, test_psk(1), local_hello(t));
  std::vector<std::vector<std::byte>> wire;
  run(client, server, [&](int, std::vector<std::byte>& f) { wire.push_back(f); });
  CHECK_EQ(wire.size(), size_t{4});
  crypto_generichash_state st;
  crypto_generichash_init(&st, nullptr, 0, 32);
  for (int i = 0; i < 2; ++i) {
    const auto n = static_cast<uint32_t>(wire[static_cast<size_t>(i)].size());
    const uint8_t len[4] = {uint8_t(n), uint8_t(n >> 8), uint8_t(n >> 16), uint8_t(n >> 24)};
    crypto_generichash_update(&st, len, 4);
    crypto_generichash_update(&st, reinterpret_cast<const unsigned char*>(wire[static_cast<size_t>(i)].data()), n);
  }
  std::array<uint8_t, 32> transcript{};
  crypto_generichash_final(&st, transcript.data(), transcript.size());
  CHECK(transcript == client.keys().transcript);
  const Psk psk = test_psk(1);
  for (const Role role : {Role::kClient, Role::kServer}) {
    std::array<uint8_t, 32> key{}, tag{};
    crypto_kdf_derive_from_key(key.data(), key.size(), static_cast<uint64_t>(role), "BALLUAUT", psk.bytes.data());
    crypto_auth(tag.data(), transcript.data(), transcript.size(), key.data());
    const auto& frame = wire[role == Role::kClient ? 2 : 3];
    CHECK_EQ(frame.size(), size_t{32});
    CHECK(std::memcmp(frame.data(), tag.data(), 32) == 0);
  }
}

TEST(wrong_psk_fails_on_both_sides_with_the_message) {
  const Table t = robot_table();
  Handshake client(Role::kClient, test_psk(1), local_hello(t));
  Handshake server(Role::kServer, test_psk(2), local_hello(t));
  run(client, server);
  CHECK(client.status() == HandshakeStatus::kFailed);
  CHECK(server.status() == HandshakeStatus::kFailed);
  CHECK(client.failure() == HandshakeFailure::kAuth);
  CHECK(server.failure() == HandshakeFailure::kAuth);
  CHECK_EQ(client.error(), std::string("authentication failed (wrong key, or not a ballu-rt peer)"));
  CHECK_EQ(server.error(), client.error());
  CHECK_THROWS_CODE(client.keys(), ballu::bus::ErrorCode::kInvalidArgument);
}

TEST(version_mismatch_names_both_versions) {
  const Table t = robot_table();
  Hello future = local_hello(t);
  future.version = kProtocolVersion + 1;
  Handshake client(Role::kClient, test_psk(1), future);
  Handshake server(Role::kServer, test_psk(1), local_hello(t));
  run(client, server);
  CHECK(server.status() == HandshakeStatus::kFailed);
  CHECK(server.failure() == HandshakeFailure::kVersion);
  CHECK(contains(server.error(), "protocol version " + std::to_string(kProtocolVersion + 1) + ", this side speaks " +
                                     std::to_string(kProtocolVersion)));
  CHECK(client.status() == HandshakeStatus::kFailed);
  CHECK(client.failure() == HandshakeFailure::kVersion);

  // A future HELLO whose layout after the version changed entirely still gets the version message.
  std::vector<std::byte> v9 = bytes("BALLUSYN");
  v9.push_back(std::byte{9});
  v9.push_back(std::byte{0});
  v9.push_back(std::byte{0xee});
  const HelloParse p = parse_hello(v9);
  CHECK(p.status == HelloStatus::kVersionMismatch);
  CHECK_EQ(p.error, "protocol version 9, this side speaks " + std::to_string(kProtocolVersion));
}

TEST(two_clients_are_refused) {
  const Table t = robot_table();
  Handshake a(Role::kClient, test_psk(1), local_hello(t));
  Handshake b(Role::kClient, test_psk(1), local_hello(t));
  run(a, b);
  CHECK(a.failure() == HandshakeFailure::kRole);
  CHECK(contains(a.error(), "client too"));
}

TEST(schema_mismatch_names_channel_and_field) {
  Handshake client(Role::kClient, test_psk(1), local_hello(robot_table("float32[3]")));
  Handshake server(Role::kServer, test_psk(1), local_hello(robot_table("float64[3]")));
  run(client, server);
  CHECK(client.failure() == HandshakeFailure::kSchema);
  CHECK(server.failure() == HandshakeFailure::kSchema);
  CHECK(client.schema_error().has_value());
  CHECK_EQ(client.schema_error()->channel(), std::string("imu"));
  CHECK_EQ(client.schema_error()->field(), std::string("accel_m_per_s2"));
  CHECK(contains(client.error(), "this side has float32[3], the peer float64[3]"));
  CHECK(contains(server.error(), "this side has float64[3], the peer float32[3]"));

  // A channel mirrored by one side only.
  const Table t = robot_table();
  const auto both = channel_schemas(t);
  const auto imu_only = channel_schemas(t, {"imu"});
  auto d = compare_schemas(both, imu_only);
  CHECK(d.has_value());
  CHECK_EQ(d->channel(), std::string("servo_cmd"));
  CHECK(contains(d->what(), "mirrored by this side, not by the peer"));
  d = compare_schemas(imu_only, both);
  CHECK(contains(d->what(), "mirrored by the peer, not by this side"));
  CHECK(!compare_schemas(both, both).has_value());
  // A kind change, and a peer's garbled text.
  const Table latest = Table::from_specs({ChannelSpec{"imu", Kind::kLatest, 0, t.channels()[0].spec.fields}});
  d = compare_schemas(imu_only, channel_schemas(latest));
  CHECK(contains(d->what(), "kind"));
  d = compare_schemas(imu_only, {ChannelSchema{"imu", "garbage"}});
  CHECK(contains(d->what(), "the peer's schema text is invalid"));
  // A handshake can leave the comparison to the daemon.
  Handshake c2(Role::kClient, test_psk(1), local_hello(robot_table("float32[3]")), {.check_schemas = false});
  Handshake s2(Role::kServer, test_psk(1), local_hello(robot_table("float64[3]")), {.check_schemas = false});
  run(c2, s2);
  CHECK(c2.status() == HandshakeStatus::kDone);
}

TEST(a_tampered_byte_in_any_handshake_frame_fails) {
  const Table t = robot_table();
  // Frames in run(): 0 client HELLO, 1 server HELLO, 2 client AUTH, 3 server AUTH.
  size_t sizes[4] = {};
  {
    Handshake c(Role::kClient, test_psk(1), local_hello(t));
    Handshake s(Role::kServer, test_psk(1), local_hello(t));
    run(c, s, [&](int n, std::vector<std::byte>& f) { sizes[n] = f.size(); });
  }
  int cases = 0;
  for (int frame = 0; frame < 4; ++frame) {
    for (size_t at = 0; at < sizes[frame]; ++at) {
      for (const uint8_t flip : {uint8_t{0x01}, uint8_t{0x80}}) {
        Handshake c(Role::kClient, test_psk(1), local_hello(t));
        Handshake s(Role::kServer, test_psk(1), local_hello(t));
        run(c, s, [&](int n, std::vector<std::byte>& f) {
          if (n == frame) f[at] ^= static_cast<std::byte>(flip);
        });
        // At least one side fails, and no side completes with keys the other does not have.
        const bool both_done = c.status() == HandshakeStatus::kDone && s.status() == HandshakeStatus::kDone;
        CHECK(!both_done);
        CHECK(c.status() != HandshakeStatus::kContinue || s.status() == HandshakeStatus::kFailed);
        if (c.status() == HandshakeStatus::kFailed) CHECK(!c.error().empty());
        ++cases;
      }
    }
  }
  CHECK(cases > 500);
}

TEST(hello_round_trips_and_refuses_malformed_input) {
  const Table t = robot_table();
  Hello h = local_hello(t, "sim-1");
  h.role = Role::kServer;
  h.nonce[0] = 7;
  h.kx_public[31] = 9;
  const auto wire = encode_hello(h);
  const HelloParse ok = parse_hello(wire);
  CHECK(ok.ok());
  CHECK(ok.hello == h);
  // Every truncation is refused with a message.
  for (size_t n = 0; n < wire.size(); ++n) {
    const HelloParse p = parse_hello(std::span<const std::byte>(wire).first(n));
    CHECK(!p.ok());
    CHECK(!p.error.empty());
  }
  auto extra = wire;
  extra.push_back(std::byte{0});
  CHECK(contains(parse_hello(extra).error, "1 trailing bytes"));
  auto bad_magic = wire;
  bad_magic[0] = std::byte{'X'};
  CHECK(contains(parse_hello(bad_magic).error, "magic"));
  // The encoder refuses what the parser would.
  Hello dup = h;
  dup.channels.push_back(dup.channels[0]);
  CHECK_THROWS_CODE(encode_hello(dup), ballu::bus::ErrorCode::kInvalidArgument);
  Hello bad_ns = h;
  bad_ns.ns = "a b";
  CHECK_THROWS_CODE(encode_hello(bad_ns), ballu::bus::ErrorCode::kInvalidArgument);
  CHECK_THROWS_CODE(Handshake(Role::kClient, test_psk(1), bad_ns), ballu::bus::ErrorCode::kInvalidArgument);
}

TEST(frames_after_done_or_failure) {
  const Table t = robot_table();
  Handshake c(Role::kClient, test_psk(1), local_hello(t));
  Handshake s(Role::kServer, test_psk(1), local_hello(t));
  run(c, s);
  CHECK(c.receive(bytes("junk")) == HandshakeStatus::kFailed);
  CHECK(c.failure() == HandshakeFailure::kUnexpected);
  Handshake f(Role::kClient, test_psk(1), local_hello(t));
  CHECK(f.receive(bytes("junk")) == HandshakeStatus::kFailed);
  CHECK(f.failure() == HandshakeFailure::kMalformed);
  CHECK(f.receive(bytes("more")) == HandshakeStatus::kFailed);  // sticky
  CHECK(f.outgoing().empty());
}

// Control sessions: a control client declares no channels, the schema comparison is skipped, and a client asking
// for a kind the server does not offer is refused on both sides with the same sentence.
Hello control_client_hello() {
  Hello h;
  h.sessions = session_bit(SessionKind::kControl);
  return h;  // no namespace, no channels
}

TEST(a_control_session_skips_the_schemas) {
  const Table t = robot_table();
  Hello offer = local_hello(t, "robot");
  offer.sessions = session_bit(SessionKind::kMirror) | session_bit(SessionKind::kControl);
  offer.bus_epoch = 77;
  Handshake client(Role::kClient, test_psk(1), control_client_hello());
  Handshake server(Role::kServer, test_psk(1), offer);
  run(client, server);
  CHECK(client.status() == HandshakeStatus::kDone);
  CHECK(server.status() == HandshakeStatus::kDone);
  CHECK(client.session() == SessionKind::kControl);
  CHECK(server.session() == SessionKind::kControl);
  CHECK(client.keys().tx == server.keys().rx);
  CHECK_EQ(client.peer_hello().bus_epoch, uint64_t{77});
  // The same server takes a mirror client too (and compares its schemas).
  Handshake mirror(Role::kClient, test_psk(1), local_hello(t, "ws"));
  Handshake server2(Role::kServer, test_psk(1), offer);
  run(mirror, server2);
  CHECK(mirror.status() == HandshakeStatus::kDone);
  CHECK(server2.session() == SessionKind::kMirror);
  Handshake other(Role::kClient, test_psk(1), local_hello(robot_table("float64[3]"), "ws"));
  Handshake server3(Role::kServer, test_psk(1), offer);
  run(other, server3);
  CHECK(other.failure() == HandshakeFailure::kSchema);
}

TEST(a_kind_the_server_does_not_offer_is_refused_on_both_sides) {
  const Table t = robot_table();
  // A control client against a mirror-only daemon.
  Handshake client(Role::kClient, test_psk(1), control_client_hello());
  Handshake server(Role::kServer, test_psk(1), local_hello(t, "robot"));
  run(client, server);
  CHECK(client.failure() == HandshakeFailure::kSession);
  CHECK(server.failure() == HandshakeFailure::kSession);
  CHECK_EQ(client.error(), std::string("this daemon does not offer control (no --control-socket)"));
  CHECK_EQ(server.error(), client.error());
  // A mirror client against a control-only daemon (no namespace, no channels).
  Hello control_only;
  control_only.sessions = session_bit(SessionKind::kControl);
  Handshake m(Role::kClient, test_psk(1), local_hello(t, "ws"));
  Handshake s(Role::kServer, test_psk(1), control_only);
  run(m, s);
  CHECK(m.failure() == HandshakeFailure::kSession);
  CHECK_EQ(m.error(), std::string("this daemon serves control sessions only"));
  CHECK_EQ(s.error(), m.error());
  // The wrong key is still the first thing said.
  Handshake c2(Role::kClient, test_psk(2), control_client_hello());
  Handshake s2(Role::kServer, test_psk(1), local_hello(t, "robot"));
  run(c2, s2);
  CHECK(c2.failure() == HandshakeFailure::kAuth);
}

TEST(hello_session_kinds_epoch_and_namespace_rules) {
  const Table t = robot_table();
  Hello h = local_hello(t, "robot");
  h.role = Role::kServer;
  h.sessions = 3;
  h.bus_epoch = 0x0123'4567'89ab'cdefULL;
  const HelloParse ok = parse_hello(encode_hello(h));
  CHECK(ok.ok());
  CHECK(ok.hello == h);
  // A control client: no namespace.
  Hello c = control_client_hello();
  const HelloParse pc = parse_hello(encode_hello(c));
  CHECK(pc.ok());
  CHECK(pc.hello.ns.empty());
  // A mirror HELLO needs a namespace; a client asks for exactly one kind; unknown bits are refused.
  Hello no_ns = local_hello(t, "robot");
  no_ns.ns.clear();
  CHECK_THROWS_CODE(encode_hello(no_ns), ballu::bus::ErrorCode::kInvalidArgument);
  Hello both = control_client_hello();
  both.sessions = 3;
  CHECK_THROWS_CODE(encode_hello(both), ballu::bus::ErrorCode::kInvalidArgument);
  auto wire = encode_hello(h);
  wire[11] = std::byte{4};  // the sessions byte: magic 8, version 2, role 1
  CHECK(contains(parse_hello(wire).error, "unknown session kinds 4"));
  wire = encode_hello(h);
  wire[10] = std::byte{1};  // a client offering both
  CHECK(contains(parse_hello(wire).error, "a client asks for one session kind"));
  // A renamed channel's schema: the local channel's fields under the wire name.
  const auto as = channel_schema_as(t, "imu", "robot_imu");
  CHECK_EQ(as.name, std::string("robot_imu"));
  const Table renamed = Table::from_specs({ChannelSpec{"robot_imu", Kind::kStream, 64, t.channels()[0].spec.fields}});
  CHECK(as.canonical_text == channel_schemas(renamed)[0].canonical_text);
  CHECK(!compare_schemas({as}, channel_schemas(renamed)).has_value());
}

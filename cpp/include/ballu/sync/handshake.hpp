// The sync link's handshake: mutual authentication with the pre-shared key (key.hpp), fresh session keys, and
// the exchange of the mirrored channels' schemas. A state machine without sockets: the daemon moves frames.
//
//   Handshake hs(Role::kClient, psk, local);          // local: namespace and mirrored channels
//   send(hs.outgoing());                              // the HELLO
//   for each received frame: switch (hs.receive(frame)) {
//     case kContinue: send(hs.outgoing()); break;     // the AUTH, once the peer's HELLO is in
//     case kDone: send(hs.outgoing()); keys = hs.keys(); break;
//     case kFailed: log(hs.error()); close(); }
//
// Messages (each one frame, framing in frame.hpp):
//   1. both sides: HELLO = "BALLUSYN" | u16 version | u8 role | u8 sessions | 32-byte nonce |
//      32-byte crypto_kx public key | u64 bus epoch | u16 len + namespace | u16 count |
//      count x (u16 len + channel name | u32 len + canonical text), all integers little-endian, every length
//      bounded (below) and the frame consumed exactly. Plaintext: it holds nothing secret. parse_hello()
//      checks magic and version first, so a future version that changes the rest of the layout still gets
//      "protocol version X, this side speaks Y".
//      sessions: a set of SessionKind bits. The client's has exactly one: the session it asks for (mirror:
//      the channels; control: a byte tunnel to the robot's agent, daemon.hpp). The server's has the kinds
//      it offers (it sends its HELLO before it has seen the client's). Both sides check, once the peer
//      authenticated, that the server offers what the client asks for, so both fail with the same clear
//      message ("this daemon serves control sessions only", "this daemon does not offer control (no
//      --control-socket)"). A control session declares no channels and skips the schema comparison.
//      The namespace may be empty only in a HELLO without the mirror kind (a control client, a control-only
//      daemon: no bus). The bus epoch identifies the sender's bus segment (bus_epoch(), daemon.hpp: a
//      recreated bus numbers its records from 1 again); 0 without a bus. The channel names are the wire
//      names (a side may write a channel under another local name; the canonical text is then that of its
//      local channel renamed to the wire name, so the comparison is still field by field).
//   2. both sides, once the peer's HELLO is in: AUTH = crypto_auth(transcript hash, auth key of the sender's
//      role): 32 bytes.
//
// The construction (Noise-NNpsk-like; only libsodium's standard primitives):
//   transcript = BLAKE2b-256( u32 len(C) | C | u32 len(S) | S )   C, S: the client's and server's HELLO frames
//   (rx, tx)   = crypto_kx_{client,server}_session_keys(ephemeral keys; X25519 + BLAKE2b-512)
//   rx' = BLAKE2b-256(rx | psk | transcript),  tx' = BLAKE2b-256(tx | psk | transcript)
//   auth key of role r = crypto_kdf_derive_from_key(psk, id = 1 client / 2 server, ctx "BALLUAUT")
//   AUTH of role r = crypto_auth (HMAC-SHA-512-256) of the transcript under r's auth key; the receiver checks
//   it with crypto_auth_verify (constant time).
// Why it is sound: the ephemeral X25519 exchange gives forward secrecy (the session keys do not follow from
// the PSK alone; the ephemeral secrets never leave the Handshake object and are wiped). The PSK authenticates:
// a peer that does not know it cannot produce the AUTH tag of the transcript, and the session keys also depend
// on it, so even a man in the middle who completed both DH exchanges cannot read or forge traffic. The
// transcript binds everything in both HELLOs (nonces, public keys, versions, roles, schemas), so a tampered,
// replayed or reflected HELLO gives different transcripts on the two sides and the AUTH check fails. Role-
// specific auth keys stop a reflected AUTH. The nonces make every transcript unique per connection on their own
// (the ephemeral keys already do; the nonces keep that true if the key exchange is ever changed). Sending our
// AUTH before checking the peer's gives an attacker a MAC of a transcript he chose half of; with a 256-bit random
// key that allows no useful offline guessing. Both AUTHs cross in flight, so one side can reach kDone while the
// other fails on the AUTH it received: that side closes the connection, and the first one sees it at its first
// read (its secure channel never receives a valid stream header). There is no third confirmation message.
//
// Failures are statuses with a message (malformed input, "protocol version X, this side speaks Y", "authentication
// failed (wrong key, or not a ballu-rt peer)", a schema mismatch naming channel and field); a failed handshake
// stays failed. The schema check runs only after the peer authenticated, so an unauthenticated peer learns
// nothing from it beyond the (plaintext) HELLO it already saw.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "ballu/bus/error.hpp"
#include "ballu/bus/layout.hpp"
#include "ballu/sync/frame.hpp"
#include "ballu/sync/key.hpp"

namespace ballu::sync {

// 2: the session kinds and the bus epoch in the HELLO (control sessions, bus recreation).
inline constexpr uint16_t kProtocolVersion = 2;
inline constexpr std::string_view kHelloMagic = "BALLUSYN";
inline constexpr size_t kNonceBytes = 32;
inline constexpr size_t kKxPublicBytes = 32;  // crypto_kx_PUBLICKEYBYTES (static_assert in the .cpp)
inline constexpr size_t kSessionKeyBytes = 32;
inline constexpr size_t kTranscriptBytes = 32;
inline constexpr size_t kAuthBytes = 32;  // crypto_auth_BYTES
// Bounds of the HELLO (on top of the bus's own: kMaxNamespaceLength, kMaxNameLength, kMaxChannels).
inline constexpr size_t kMaxSchemaTextBytes = 64 * 1024;  // one channel's canonical text
inline constexpr size_t kMaxHelloBytes = 1024 * 1024;      // the whole HELLO frame (<= kMaxFrame)

enum class Role : uint8_t { kClient = 1, kServer = 2 };
std::string_view role_name(Role role) noexcept;

// The kinds of session (bits of the HELLO's `sessions`).
enum class SessionKind : uint8_t { kMirror = 1, kControl = 2 };
inline constexpr uint8_t kSessionBits = 0x3;  // every known kind
inline constexpr uint8_t session_bit(SessionKind kind) noexcept { return static_cast<uint8_t>(kind); }
std::string_view session_name(SessionKind kind) noexcept;

// One mirrored channel: its name and the canonical text of a table holding just that channel.
struct ChannelSchema {
  std::string name;
  std::string canonical_text;
  bool operator==(const ChannelSchema&) const = default;
};

// The schemas of `channels` of `table` (all of them if `channels` is empty). Throws bus::Error
// (kInvalidArgument) for a channel the table does not have.
std::vector<ChannelSchema> channel_schemas(const bus::Table& table, const std::vector<std::string>& channels = {});
// The schema of the local channel `local` of `table` under the wire name `wire` (a renamed channel).
ChannelSchema channel_schema_as(const bus::Table& table, const std::string& local, const std::string& wire);

struct Hello {
  uint16_t version = kProtocolVersion;
  Role role = Role::kClient;
  uint8_t sessions = session_bit(SessionKind::kMirror);  // client: the one it asks for; server: those offered
  std::array<uint8_t, kNonceBytes> nonce{};
  std::array<uint8_t, kKxPublicBytes> kx_public{};
  uint64_t bus_epoch = 0;  // the sender's bus segment (0: no bus)
  std::string ns;
  std::vector<ChannelSchema> channels;
  bool operator==(const Hello&) const = default;
};

// Encodes a HELLO. Throws bus::Error(kInvalidArgument) if it breaks a bound (the parser would refuse it).
std::vector<std::byte> encode_hello(const Hello& hello);

enum class HelloStatus { kOk, kMalformed, kVersionMismatch };
struct HelloParse {
  HelloStatus status = HelloStatus::kMalformed;
  std::string error;  // empty when kOk
  Hello hello;        // valid when kOk (version also when kVersionMismatch)
  bool ok() const noexcept { return status == HelloStatus::kOk; }
};
// Never reads outside `frame`; every malformed input is a kMalformed status naming what is wrong.
HelloParse parse_hello(std::span<const std::byte> frame) noexcept;

// Compares the peer's channel list with ours: every channel on both sides, with the same canonical text.
// Returns a kSchemaMismatch error naming the first differing channel and (when the difference is in one) field.
std::optional<bus::Error> compare_schemas(const std::vector<ChannelSchema>& local,
                                          const std::vector<ChannelSchema>& peer);

struct SessionKeys {
  std::array<uint8_t, kSessionKeyBytes> rx{};  // decrypts what the peer sends
  std::array<uint8_t, kSessionKeyBytes> tx{};  // encrypts what we send
  std::array<uint8_t, kTranscriptBytes> transcript{};
};

enum class HandshakeStatus { kContinue, kDone, kFailed };
enum class HandshakeFailure { kNone, kMalformed, kVersion, kRole, kAuth, kSession, kSchema, kUnexpected };

struct HandshakeOptions {
  bool check_schemas = true;  // compare_schemas() after authentication (mirror sessions); a mismatch fails
};

class Handshake {
 public:
  // `local`: namespace and channels; its role, nonce and key are set here (fresh randomness). Its version is
  // kept (tests set another one to check the mismatch message). Throws bus::Error if `local` breaks a bound.
  Handshake(Role role, const Psk& psk, Hello local, HandshakeOptions options = {});
  Handshake(const Handshake&) = default;  // copies the state (the fuzz test forks one prepared handshake)
  Handshake& operator=(const Handshake&) = default;
  ~Handshake();

  // The frame payloads to send now (then cleared): the HELLO at first, the AUTH after the peer's HELLO.
  std::vector<std::vector<std::byte>> outgoing();
  // One received frame payload. kDone: keys() are ready (send outgoing() first: it holds our AUTH).
  HandshakeStatus receive(std::span<const std::byte> frame) noexcept;

  HandshakeStatus status() const noexcept { return status_; }
  HandshakeFailure failure() const noexcept { return failure_; }
  const std::string& error() const noexcept { return error_; }
  // The schema error when failure() == kSchema (channel() and field() name the culprit).
  const std::optional<bus::Error>& schema_error() const noexcept { return schema_error_; }
  Role role() const noexcept { return role_; }
  const Hello& local_hello() const noexcept { return local_; }
  const Hello& peer_hello() const noexcept { return peer_; }  // after the peer's HELLO was accepted
  // The session agreed on (the client's kind), once kDone.
  SessionKind session() const noexcept;
  // Throws bus::Error(kInvalidArgument) unless status() == kDone.
  const SessionKeys& keys() const;

 private:
  enum class State { kAwaitHello, kAwaitAuth, kDone, kFailed };
  HandshakeStatus fail(HandshakeFailure why, std::string message) noexcept;
  HandshakeStatus on_hello(std::span<const std::byte> frame);
  HandshakeStatus on_auth(std::span<const std::byte> frame);

  Role role_;
  HandshakeOptions options_;
  std::array<uint8_t, kPskBytes> psk_{};
  std::array<uint8_t, 32> kx_secret_{};
  Hello local_;
  Hello peer_;
  std::vector<std::byte> local_frame_;
  std::vector<std::vector<std::byte>> outgoing_;
  SessionKeys keys_;
  State state_ = State::kAwaitHello;
  HandshakeStatus status_ = HandshakeStatus::kContinue;
  HandshakeFailure failure_ = HandshakeFailure::kNone;
  std::string error_;
  std::optional<bus::Error> schema_error_;
};

}  // namespace ballu::sync

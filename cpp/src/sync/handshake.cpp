#include "ballu/sync/handshake.hpp"

#include <sodium.h>

#include <algorithm>
#include <set>

namespace ballu::sync {
namespace {

static_assert(kKxPublicBytes == crypto_kx_PUBLICKEYBYTES);
static_assert(crypto_kx_SECRETKEYBYTES == 32);
static_assert(kSessionKeyBytes == crypto_kx_SESSIONKEYBYTES);
static_assert(kAuthBytes == crypto_auth_BYTES);
static_assert(crypto_auth_KEYBYTES == 32);
static_assert(kPskBytes == crypto_kdf_KEYBYTES);
static_assert(kTranscriptBytes >= crypto_generichash_BYTES_MIN && kTranscriptBytes <= crypto_generichash_BYTES_MAX);
static_assert(kMaxHelloBytes <= kMaxFrame);
static_assert(sizeof("BALLUAUT") - 1 == crypto_kdf_CONTEXTBYTES);

using bus::Error;
using bus::ErrorCode;

std::string quoted(std::string_view s) { return "'" + std::string(s) + "'"; }

bool valid_namespace(std::string_view ns) {
  if (ns.empty() || ns.size() > bus::kMaxNamespaceLength) return false;
  return std::all_of(ns.begin(), ns.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

bool valid_identifier(std::string_view name) {
  if (name.empty() || name.size() > bus::kMaxNameLength) return false;
  for (size_t i = 0; i < name.size(); ++i) {
    const char c = name[i];
    const bool alpha = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_';
    const bool digit = c >= '0' && c <= '9';
    if (!(alpha || (i > 0 && digit))) return false;
  }
  return true;
}

// A printable excerpt of untrusted text for error messages.
std::string printable(std::string_view s) {
  std::string out;
  for (const char c : s.substr(0, 64)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (s.size() > 64) out += "...";
  return "'" + out + "'";
}

void put_u16(std::vector<std::byte>& out, uint16_t v) {
  out.push_back(static_cast<std::byte>(v & 0xff));
  out.push_back(static_cast<std::byte>(v >> 8));
}
void put_u32(std::vector<std::byte>& out, uint32_t v) {
  for (int shift = 0; shift < 32; shift += 8) out.push_back(static_cast<std::byte>((v >> shift) & 0xff));
}
void put_bytes(std::vector<std::byte>& out, const void* data, size_t n) {
  const auto* p = static_cast<const std::byte*>(data);
  out.insert(out.end(), p, p + n);
}

// Bounds-checked little-endian reader over an untrusted frame: every read checks the remaining size first.
class Reader {
 public:
  explicit Reader(std::span<const std::byte> data) noexcept : data_(data) {}
  size_t remaining() const noexcept { return data_.size() - pos_; }
  size_t pos() const noexcept { return pos_; }
  bool u8(uint8_t& v) noexcept {
    if (remaining() < 1) return false;
    v = static_cast<uint8_t>(data_[pos_++]);
    return true;
  }
  bool u16(uint16_t& v) noexcept {
    if (remaining() < 2) return false;
    v = static_cast<uint16_t>(static_cast<unsigned>(data_[pos_]) | static_cast<unsigned>(data_[pos_ + 1]) << 8);
    pos_ += 2;
    return true;
  }
  bool u32(uint32_t& v) noexcept {
    if (remaining() < 4) return false;
    v = 0;
    for (size_t i = 0; i < 4; ++i) v |= static_cast<uint32_t>(data_[pos_ + i]) << (8 * i);
    pos_ += 4;
    return true;
  }
  bool bytes(void* out, size_t n) noexcept {
    if (remaining() < n) return false;
    if (n != 0) std::copy_n(data_.data() + pos_, n, static_cast<std::byte*>(out));
    pos_ += n;
    return true;
  }
  bool text(std::string& out, size_t n) {
    if (remaining() < n) return false;
    out.assign(reinterpret_cast<const char*>(data_.data() + pos_), n);
    pos_ += n;
    return true;
  }

 private:
  std::span<const std::byte> data_;
  size_t pos_ = 0;
};

void hash_framed(crypto_generichash_state& st, std::span<const std::byte> msg) {
  uint8_t len[4];
  const auto n = static_cast<uint32_t>(msg.size());
  for (size_t i = 0; i < 4; ++i) len[i] = static_cast<uint8_t>(n >> (8 * i));
  crypto_generichash_update(&st, len, sizeof len);
  crypto_generichash_update(&st, reinterpret_cast<const unsigned char*>(msg.data()), msg.size());
}

// key' = BLAKE2b-256(key | psk | transcript)
void mix_key(std::array<uint8_t, kSessionKeyBytes>& key, const std::array<uint8_t, kPskBytes>& psk,
             const std::array<uint8_t, kTranscriptBytes>& transcript) {
  crypto_generichash_state st;
  crypto_generichash_init(&st, nullptr, 0, key.size());
  crypto_generichash_update(&st, key.data(), key.size());
  crypto_generichash_update(&st, psk.data(), psk.size());
  crypto_generichash_update(&st, transcript.data(), transcript.size());
  crypto_generichash_final(&st, key.data(), key.size());
  sodium_memzero(&st, sizeof st);
}

// The auth key of a role: crypto_kdf_derive_from_key(psk, id 1 client / 2 server, context "BALLUAUT").
std::array<uint8_t, crypto_auth_KEYBYTES> auth_key(const std::array<uint8_t, kPskBytes>& psk, Role role) {
  std::array<uint8_t, crypto_auth_KEYBYTES> key{};
  crypto_kdf_derive_from_key(key.data(), key.size(), static_cast<uint64_t>(role), "BALLUAUT", psk.data());
  return key;
}

}  // namespace

std::string_view role_name(Role role) noexcept {
  switch (role) {
    case Role::kClient: return "client";
    case Role::kServer: return "server";
  }
  return "unknown";
}

std::string_view session_name(SessionKind kind) noexcept {
  switch (kind) {
    case SessionKind::kMirror: return "mirror";
    case SessionKind::kControl: return "control";
  }
  return "unknown";
}

ChannelSchema channel_schema_as(const bus::Table& table, const std::string& local, const std::string& wire) {
  bus::ChannelSpec spec = table.channel(local).spec;  // throws naming the table's channels
  spec.name = wire;
  return {wire, bus::Table::from_specs({spec}).canonical_text()};
}

std::vector<ChannelSchema> channel_schemas(const bus::Table& table, const std::vector<std::string>& channels) {
  std::vector<ChannelSchema> out;
  const auto one = [&](const bus::ChannelLayout& ch) {
    out.push_back({ch.spec.name, bus::Table::from_specs({ch.spec}).canonical_text()});
  };
  if (channels.empty()) {
    for (const auto& ch : table.channels()) one(ch);
  } else {
    for (const auto& name : channels) one(table.channel(name));  // throws naming the table's channels
  }
  return out;
}

std::vector<std::byte> encode_hello(const Hello& hello) {
  const auto invalid = [](const std::string& m) { return Error(ErrorCode::kInvalidArgument, "sync HELLO: " + m); };
  const bool mirror = (hello.sessions & session_bit(SessionKind::kMirror)) != 0;
  if (!(hello.ns.empty() && !mirror) && !valid_namespace(hello.ns)) {
    throw invalid("namespace " + printable(hello.ns) + " is not [A-Za-z0-9_-]{1,48}");
  }
  if (hello.sessions == 0 || (hello.sessions & ~kSessionBits) != 0 ||
      (hello.role == Role::kClient && hello.sessions != session_bit(SessionKind::kMirror) &&
       hello.sessions != session_bit(SessionKind::kControl))) {
    throw invalid("session kinds " + std::to_string(hello.sessions) + " (a client asks for one kind, a server "
                  "offers some)");
  }
  if (hello.channels.size() > bus::kMaxChannels) {
    throw invalid(std::to_string(hello.channels.size()) + " channels, limit " + std::to_string(bus::kMaxChannels));
  }
  std::vector<std::byte> out;
  put_bytes(out, kHelloMagic.data(), kHelloMagic.size());
  put_u16(out, hello.version);
  out.push_back(static_cast<std::byte>(hello.role));
  out.push_back(static_cast<std::byte>(hello.sessions));
  put_bytes(out, hello.nonce.data(), hello.nonce.size());
  put_bytes(out, hello.kx_public.data(), hello.kx_public.size());
  put_u32(out, static_cast<uint32_t>(hello.bus_epoch));
  put_u32(out, static_cast<uint32_t>(hello.bus_epoch >> 32));
  put_u16(out, static_cast<uint16_t>(hello.ns.size()));
  put_bytes(out, hello.ns.data(), hello.ns.size());
  put_u16(out, static_cast<uint16_t>(hello.channels.size()));
  std::set<std::string_view> seen;
  for (const auto& ch : hello.channels) {
    if (!valid_identifier(ch.name)) throw invalid("channel name " + printable(ch.name) + " is not an identifier");
    if (!seen.insert(ch.name).second) throw invalid("channel " + quoted(ch.name) + " is listed twice");
    if (ch.canonical_text.size() > kMaxSchemaTextBytes) {
      throw invalid("the schema text of channel " + quoted(ch.name) + " has " +
                    std::to_string(ch.canonical_text.size()) + " bytes, limit " +
                    std::to_string(kMaxSchemaTextBytes));
    }
    put_u16(out, static_cast<uint16_t>(ch.name.size()));
    put_bytes(out, ch.name.data(), ch.name.size());
    put_u32(out, static_cast<uint32_t>(ch.canonical_text.size()));
    put_bytes(out, ch.canonical_text.data(), ch.canonical_text.size());
  }
  if (out.size() > kMaxHelloBytes) {
    throw invalid("the HELLO has " + std::to_string(out.size()) + " bytes, limit " + std::to_string(kMaxHelloBytes));
  }
  return out;
}

HelloParse parse_hello(std::span<const std::byte> frame) noexcept {
  HelloParse r;
  try {
    const auto bad = [&r](const std::string& why) {
      r.status = HelloStatus::kMalformed;
      r.error = "malformed HELLO: " + why;
      return r;
    };
    if (frame.size() > kMaxHelloBytes) {
      return bad(std::to_string(frame.size()) + " bytes, limit " + std::to_string(kMaxHelloBytes));
    }
    Reader in(frame);
    char magic[8];
    static_assert(sizeof magic == kHelloMagic.size());
    if (!in.bytes(magic, sizeof magic) || std::string_view(magic, sizeof magic) != kHelloMagic) {
      return bad("no \"BALLUSYN\" magic (not a ballu-rt sync peer?)");
    }
    if (!in.u16(r.hello.version)) return bad("truncated in the version");
    if (r.hello.version != kProtocolVersion) {
      r.status = HelloStatus::kVersionMismatch;
      r.error = "protocol version " + std::to_string(r.hello.version) + ", this side speaks " +
                std::to_string(kProtocolVersion);
      return r;
    }
    uint8_t role = 0;
    if (!in.u8(role)) return bad("truncated in the role");
    if (role != static_cast<uint8_t>(Role::kClient) && role != static_cast<uint8_t>(Role::kServer)) {
      return bad("unknown role " + std::to_string(role));
    }
    r.hello.role = static_cast<Role>(role);
    if (!in.u8(r.hello.sessions)) return bad("truncated in the session kinds");
    if (r.hello.sessions == 0 || (r.hello.sessions & ~kSessionBits) != 0) {
      return bad("unknown session kinds " + std::to_string(r.hello.sessions));
    }
    if (r.hello.role == Role::kClient && r.hello.sessions != session_bit(SessionKind::kMirror) &&
        r.hello.sessions != session_bit(SessionKind::kControl)) {
      return bad("a client asks for one session kind, not " + std::to_string(r.hello.sessions));
    }
    const bool mirror = (r.hello.sessions & session_bit(SessionKind::kMirror)) != 0;
    if (!in.bytes(r.hello.nonce.data(), r.hello.nonce.size())) return bad("truncated in the nonce");
    if (!in.bytes(r.hello.kx_public.data(), r.hello.kx_public.size())) return bad("truncated in the public key");
    uint32_t epoch_lo = 0, epoch_hi = 0;
    if (!in.u32(epoch_lo) || !in.u32(epoch_hi)) return bad("truncated in the bus epoch");
    r.hello.bus_epoch = uint64_t{epoch_hi} << 32 | epoch_lo;
    uint16_t ns_len = 0;
    if (!in.u16(ns_len)) return bad("truncated in the namespace length");
    if ((ns_len == 0 && mirror) || ns_len > bus::kMaxNamespaceLength) {
      return bad("namespace length " + std::to_string(ns_len) + " (" + (mirror ? "1" : "0") + " to " +
                 std::to_string(bus::kMaxNamespaceLength) + ")");
    }
    if (!in.text(r.hello.ns, ns_len)) return bad("truncated in the namespace");
    if (ns_len != 0 && !valid_namespace(r.hello.ns)) {
      return bad("namespace " + printable(r.hello.ns) + " is not [A-Za-z0-9_-]+");
    }
    uint16_t count = 0;
    if (!in.u16(count)) return bad("truncated in the channel count");
    if (count > bus::kMaxChannels) {
      return bad(std::to_string(count) + " channels, limit " + std::to_string(bus::kMaxChannels));
    }
    std::set<std::string> seen;
    r.hello.channels.reserve(count);
    for (size_t i = 0; i < count; ++i) {
      const std::string at = "channel #" + std::to_string(i + 1);
      ChannelSchema ch;
      uint16_t name_len = 0;
      if (!in.u16(name_len)) return bad("truncated in the name length of " + at);
      if (name_len == 0 || name_len > bus::kMaxNameLength) {
        return bad(at + ": name length " + std::to_string(name_len) + " (1 to " +
                   std::to_string(bus::kMaxNameLength) + ")");
      }
      if (!in.text(ch.name, name_len)) return bad("truncated in the name of " + at);
      if (!valid_identifier(ch.name)) return bad(at + ": name " + printable(ch.name) + " is not an identifier");
      if (!seen.insert(ch.name).second) return bad("channel " + quoted(ch.name) + " is listed twice");
      uint32_t text_len = 0;
      if (!in.u32(text_len)) return bad("truncated in the schema length of channel " + quoted(ch.name));
      if (text_len > kMaxSchemaTextBytes) {
        return bad("channel " + quoted(ch.name) + ": schema text of " + std::to_string(text_len) + " bytes, limit " +
                   std::to_string(kMaxSchemaTextBytes));
      }
      if (!in.text(ch.canonical_text, text_len)) return bad("truncated in the schema text of channel " + quoted(ch.name));
      r.hello.channels.push_back(std::move(ch));
    }
    if (in.remaining() != 0) return bad(std::to_string(in.remaining()) + " trailing bytes");
    r.status = HelloStatus::kOk;
    return r;
  } catch (const std::exception& e) {  // std::bad_alloc: still a status, never an escape
    HelloParse f;
    f.status = HelloStatus::kMalformed;
    f.error = std::string("malformed HELLO: ") + e.what();
    return f;
  }
}

std::optional<bus::Error> compare_schemas(const std::vector<ChannelSchema>& local,
                                          const std::vector<ChannelSchema>& peer) {
  const auto mismatch = [](const std::string& m, const std::string& channel, const std::string& field = {}) {
    return Error(ErrorCode::kSchemaMismatch, "schema mismatch with the peer: " + m, channel, field);
  };
  const auto find = [](const std::vector<ChannelSchema>& list, const std::string& name) -> const ChannelSchema* {
    for (const auto& ch : list) {
      if (ch.name == name) return &ch;
    }
    return nullptr;
  };
  for (const auto& l : local) {
    if (!find(peer, l.name)) return mismatch("channel " + quoted(l.name) + " is mirrored by this side, not by the peer", l.name);
  }
  for (const auto& p : peer) {
    if (!find(local, p.name)) return mismatch("channel " + quoted(p.name) + " is mirrored by the peer, not by this side", p.name);
  }
  for (const auto& l : local) {
    const ChannelSchema& p = *find(peer, l.name);
    if (l.canonical_text == p.canonical_text) continue;
    std::optional<bus::Table> lt, pt;
    try {
      lt = bus::Table::parse(l.canonical_text);
    } catch (const Error& e) {
      return mismatch("channel " + quoted(l.name) + ": this side's schema text is invalid: " + e.what(), l.name);
    }
    try {
      pt = bus::Table::parse(p.canonical_text);
    } catch (const Error& e) {
      return mismatch("channel " + quoted(l.name) + ": the peer's schema text is invalid: " + e.what(), l.name);
    }
    const auto diff = lt->first_difference(*pt);
    if (!diff) return mismatch("channel " + quoted(l.name) + ": the schema texts differ", l.name);
    // first_difference() speaks of "the segment" (here: this side) and "your table" (here: the peer).
    std::string m = diff->what();
    const auto replace_all = [&m](std::string_view from, std::string_view to) {
      for (size_t at = m.find(from); at != std::string::npos; at = m.find(from, at + to.size())) {
        m.replace(at, from.size(), to);
      }
    };
    replace_all("schema mismatch: ", "");
    replace_all("in your table", "on the peer");
    replace_all("in the segment", "on this side");
    replace_all("the segment has", "this side has");
    replace_all("your table", "the peer");
    return mismatch(m, diff->channel().empty() ? l.name : diff->channel(), diff->field());
  }
  return std::nullopt;
}

Handshake::Handshake(Role role, const Psk& psk, Hello local, HandshakeOptions options)
    : role_(role), options_(options), psk_(psk.bytes), local_(std::move(local)) {
  ensure_sodium();
  local_.role = role;
  crypto_kx_keypair(local_.kx_public.data(), kx_secret_.data());
  randombytes_buf(local_.nonce.data(), local_.nonce.size());
  local_frame_ = encode_hello(local_);
  outgoing_.push_back(local_frame_);
}

Handshake::~Handshake() {
  sodium_memzero(psk_.data(), psk_.size());
  sodium_memzero(kx_secret_.data(), kx_secret_.size());
  sodium_memzero(keys_.rx.data(), keys_.rx.size());
  sodium_memzero(keys_.tx.data(), keys_.tx.size());
}

std::vector<std::vector<std::byte>> Handshake::outgoing() {
  std::vector<std::vector<std::byte>> out;
  out.swap(outgoing_);
  return out;
}

const SessionKeys& Handshake::keys() const {
  if (state_ != State::kDone) {
    throw Error(ErrorCode::kInvalidArgument, "Handshake::keys() before the handshake finished: " +
                                                 (error_.empty() ? std::string("still in progress") : error_));
  }
  return keys_;
}

HandshakeStatus Handshake::fail(HandshakeFailure why, std::string message) noexcept {
  state_ = State::kFailed;
  status_ = HandshakeStatus::kFailed;
  failure_ = why;
  error_ = std::move(message);
  outgoing_.clear();
  sodium_memzero(kx_secret_.data(), kx_secret_.size());
  sodium_memzero(keys_.rx.data(), keys_.rx.size());
  sodium_memzero(keys_.tx.data(), keys_.tx.size());
  return status_;
}

HandshakeStatus Handshake::receive(std::span<const std::byte> frame) noexcept {
  try {
    switch (state_) {
      case State::kAwaitHello: return on_hello(frame);
      case State::kAwaitAuth: return on_auth(frame);
      case State::kDone:
        return fail(HandshakeFailure::kUnexpected,
                    "a frame for the handshake after it finished (the secure channel takes those)");
      case State::kFailed: return status_;
    }
    return fail(HandshakeFailure::kUnexpected, "unknown handshake state");
  } catch (const std::exception& e) {
    return fail(HandshakeFailure::kUnexpected, std::string("handshake: ") + e.what());
  }
}

SessionKind Handshake::session() const noexcept {
  const Hello& client = role_ == Role::kClient ? local_ : peer_;
  return client.sessions == session_bit(SessionKind::kControl) ? SessionKind::kControl : SessionKind::kMirror;
}

HandshakeStatus Handshake::on_hello(std::span<const std::byte> frame) {
  HelloParse parsed = parse_hello(frame);
  if (parsed.status == HelloStatus::kVersionMismatch) {
    return fail(HandshakeFailure::kVersion, "protocol version " + std::to_string(parsed.hello.version) +
                                                ", this side speaks " + std::to_string(kProtocolVersion) +
                                                " (upgrade the older side of the link)");
  }
  if (!parsed.ok()) return fail(HandshakeFailure::kMalformed, parsed.error);
  if (local_.version != kProtocolVersion) {  // only tests build such a Handshake
    return fail(HandshakeFailure::kVersion, "protocol version " + std::to_string(local_.version) +
                                                " (this side's HELLO), this library speaks " +
                                                std::to_string(kProtocolVersion));
  }
  if (parsed.hello.role == role_) {
    return fail(HandshakeFailure::kRole, "the peer is a " + std::string(role_name(role_)) +
                                             " too (one end of a link must connect, the other listen)");
  }
  peer_ = std::move(parsed.hello);

  // transcript = BLAKE2b-256(u32 len | client HELLO | u32 len | server HELLO)
  const std::span<const std::byte> mine(local_frame_);
  crypto_generichash_state st;
  crypto_generichash_init(&st, nullptr, 0, keys_.transcript.size());
  hash_framed(st, role_ == Role::kClient ? mine : frame);
  hash_framed(st, role_ == Role::kClient ? frame : mine);
  crypto_generichash_final(&st, keys_.transcript.data(), keys_.transcript.size());

  const int rc = role_ == Role::kClient
                     ? crypto_kx_client_session_keys(keys_.rx.data(), keys_.tx.data(), local_.kx_public.data(),
                                                     kx_secret_.data(), peer_.kx_public.data())
                     : crypto_kx_server_session_keys(keys_.rx.data(), keys_.tx.data(), local_.kx_public.data(),
                                                     kx_secret_.data(), peer_.kx_public.data());
  sodium_memzero(kx_secret_.data(), kx_secret_.size());  // forward secrecy: the ephemeral secret is used once
  if (rc != 0) return fail(HandshakeFailure::kMalformed, "malformed HELLO: the peer's ephemeral public key is invalid");
  mix_key(keys_.rx, psk_, keys_.transcript);
  mix_key(keys_.tx, psk_, keys_.transcript);

  auto key = auth_key(psk_, role_);
  std::vector<std::byte> tag(kAuthBytes);
  crypto_auth(reinterpret_cast<unsigned char*>(tag.data()), keys_.transcript.data(), keys_.transcript.size(),
              key.data());
  sodium_memzero(key.data(), key.size());
  outgoing_.push_back(std::move(tag));
  state_ = State::kAwaitAuth;
  return status_;
}

HandshakeStatus Handshake::on_auth(std::span<const std::byte> frame) {
  constexpr const char* kAuthFailed = "authentication failed (wrong key, or not a ballu-rt peer)";
  if (frame.size() != kAuthBytes) return fail(HandshakeFailure::kAuth, kAuthFailed);
  auto key = auth_key(psk_, role_ == Role::kClient ? Role::kServer : Role::kClient);
  const int rc = crypto_auth_verify(reinterpret_cast<const unsigned char*>(frame.data()), keys_.transcript.data(),
                                    keys_.transcript.size(), key.data());
  sodium_memzero(key.data(), key.size());
  if (rc != 0) return fail(HandshakeFailure::kAuth, kAuthFailed);
  // The session: the client's kind, if the server offers it (both sides check, so both say the same).
  const Hello& client = role_ == Role::kClient ? local_ : peer_;
  const Hello& server = role_ == Role::kClient ? peer_ : local_;
  if ((server.sessions & client.sessions) == 0) {
    return fail(HandshakeFailure::kSession, client.sessions == session_bit(SessionKind::kControl)
                                                ? "this daemon does not offer control (no --control-socket)"
                                                : "this daemon serves control sessions only");
  }
  if (options_.check_schemas && session() == SessionKind::kMirror) {
    if (auto diff = compare_schemas(local_.channels, peer_.channels)) {
      std::string message = diff->what();
      schema_error_ = std::move(diff);
      return fail(HandshakeFailure::kSchema, std::move(message));
    }
  }
  state_ = State::kDone;
  status_ = HandshakeStatus::kDone;
  return status_;
}

}  // namespace ballu::sync

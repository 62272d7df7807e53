// The encrypted, authenticated channel of a sync link, once the handshake (handshake.hpp) gave session keys:
// one libsodium crypto_secretstream_xchacha20poly1305 stream per direction (XChaCha20 + Poly1305 per message).
//
//   SecureChannel ch(hs.keys());
//   send(ch.header());                         // the first frame after our AUTH
//   ch.seal(record_bytes, frame);  send(frame);
//   for each received frame: switch (ch.open(frame, plaintext)) { kHeader: continue; kOk: use(plaintext); ... }
//
// Correctness argument: every frame is authenticated (a 16-byte Poly1305 tag over the ciphertext and the tag
// byte), so a tampered or truncated frame fails. The stream keeps an implicit message counter in its state (the
// nonce of message i is derived from the header's nonce and i, never sent): a frame decrypts only at its own
// position in the stream, so a reordered, replayed or dropped frame fails too -- with no sequence numbers on
// the wire and no replay window to get wrong. Each direction has its own key (rx/tx of the handshake) and its
// own random header, so a frame reflected back to its sender fails as well. A failure is sticky: after one
// bad frame the receiving side of the channel is closed (the daemon drops the connection and reconnects with
// a new handshake), because the stream's position is no longer known to match the sender's.
//
// The sender may end its stream with a final frame (seal(..., final = true)); the receiver reports kFinal and
// then refuses further frames, so a truncation of the stream *after* a final frame is detectable. Rekeying is
// left to libsodium's automatic counter-driven rekey (every 2^32 messages); a new session means a new handshake.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"

namespace ballu::sync {

inline constexpr size_t kMaxPlaintext = size_t{1} << 20;
inline constexpr size_t kSealOverhead = 17;      // crypto_secretstream_xchacha20poly1305_ABYTES
inline constexpr size_t kStreamHeaderBytes = 24;  // crypto_secretstream_xchacha20poly1305_HEADERBYTES
static_assert(kMaxPlaintext + kSealOverhead <= kMaxFrame);

enum class ChannelStatus {
  kOk,        // sealed / opened one message
  kHeader,    // open(): the peer's stream header was accepted (no plaintext)
  kFinal,     // open(): the peer's last message (plaintext valid); the receiving side is closed after it
  kTooLarge,  // seal(): plaintext above kMaxPlaintext / open(): frame above kMaxPlaintext + overhead
  kBadFrame,  // open(): tampered, truncated, reordered, replayed or not a frame of this stream
  kClosed,    // after a failure or a final message (or seal() after a final seal)
};
std::string_view channel_status_name(ChannelStatus status) noexcept;

class SecureChannel {
 public:
  explicit SecureChannel(const SessionKeys& keys);
  SecureChannel(const SecureChannel&) = delete;
  SecureChannel& operator=(const SecureChannel&) = delete;
  SecureChannel(SecureChannel&& other) noexcept;  // the moved-from channel is closed
  SecureChannel& operator=(SecureChannel&& other) noexcept;
  ~SecureChannel();

  // Our stream's header: the first frame to send after the handshake.
  const std::vector<std::byte>& header() const noexcept { return header_; }
  // Encrypts `plaintext` into `frame` (replaced): kOk, kTooLarge or kClosed.
  ChannelStatus seal(std::span<const std::byte> plaintext, std::vector<std::byte>& frame, bool final = false);
  // Decrypts one received frame into `plaintext` (replaced). The first frame must be the peer's header.
  ChannelStatus open(std::span<const std::byte> frame, std::vector<std::byte>& plaintext);

  // Why the last call failed ("" after a success). seal() and open() may run in two threads at once (the
  // daemon's sender and receiver threads): each keeps its own error, seal_error() / open_error().
  const std::string& error() const noexcept { return last_was_seal_.load(std::memory_order_relaxed) ? tx_error_ : rx_error_; }
  const std::string& seal_error() const noexcept { return tx_error_; }
  const std::string& open_error() const noexcept { return rx_error_; }
  bool receive_closed() const noexcept { return rx_closed_; }
  bool send_closed() const noexcept { return tx_closed_; }
  uint64_t sealed() const noexcept { return sealed_; }
  uint64_t opened() const noexcept { return opened_; }

 private:
  struct State;  // the two crypto_secretstream states (sodium.h stays out of this header)
  struct WipeState {
    void operator()(State* state) const noexcept;
  };
  std::unique_ptr<State, WipeState> state_;
  std::array<uint8_t, kSessionKeyBytes> rx_key_{};
  std::vector<std::byte> header_;
  bool have_peer_header_ = false;
  bool rx_closed_ = false;
  bool tx_closed_ = false;
  uint64_t sealed_ = 0;
  uint64_t opened_ = 0;
  std::string tx_error_, rx_error_;
  std::atomic<bool> last_was_seal_{false};
};

}  // namespace ballu::sync

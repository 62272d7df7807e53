#include "ballu/sync/secure_channel.hpp"

#include <sodium.h>

#include <utility>

namespace ballu::sync {

static_assert(kSealOverhead == crypto_secretstream_xchacha20poly1305_ABYTES);
static_assert(kStreamHeaderBytes == crypto_secretstream_xchacha20poly1305_HEADERBYTES);
static_assert(kSessionKeyBytes == crypto_secretstream_xchacha20poly1305_KEYBYTES);

struct SecureChannel::State {
  crypto_secretstream_xchacha20poly1305_state tx;
  crypto_secretstream_xchacha20poly1305_state rx;
};

std::string_view channel_status_name(ChannelStatus status) noexcept {
  switch (status) {
    case ChannelStatus::kOk: return "ok";
    case ChannelStatus::kHeader: return "header";
    case ChannelStatus::kFinal: return "final";
    case ChannelStatus::kTooLarge: return "too large";
    case ChannelStatus::kBadFrame: return "bad frame";
    case ChannelStatus::kClosed: return "closed";
  }
  return "unknown";
}

SecureChannel::SecureChannel(const SessionKeys& keys) : state_(new State{}), rx_key_(keys.rx) {
  ensure_sodium();
  header_.resize(kStreamHeaderBytes);
  crypto_secretstream_xchacha20poly1305_init_push(&state_->tx, reinterpret_cast<unsigned char*>(header_.data()),
                                                  keys.tx.data());
}

void SecureChannel::WipeState::operator()(State* state) const noexcept {
  sodium_memzero(state, sizeof *state);
  delete state;
}

SecureChannel::~SecureChannel() { sodium_memzero(rx_key_.data(), rx_key_.size()); }

SecureChannel::SecureChannel(SecureChannel&& other) noexcept { *this = std::move(other); }

SecureChannel& SecureChannel::operator=(SecureChannel&& other) noexcept {
  if (this == &other) return *this;
  state_ = std::move(other.state_);
  rx_key_ = other.rx_key_;
  sodium_memzero(other.rx_key_.data(), other.rx_key_.size());
  header_ = std::move(other.header_);
  have_peer_header_ = other.have_peer_header_;
  rx_closed_ = other.rx_closed_;
  tx_closed_ = other.tx_closed_;
  sealed_ = other.sealed_;
  opened_ = other.opened_;
  tx_error_ = std::move(other.tx_error_);
  rx_error_ = std::move(other.rx_error_);
  last_was_seal_.store(other.last_was_seal_.load(std::memory_order_relaxed), std::memory_order_relaxed);
  return *this;
}

ChannelStatus SecureChannel::seal(std::span<const std::byte> plaintext, std::vector<std::byte>& frame, bool final) {
  last_was_seal_.store(true, std::memory_order_relaxed);
  std::string& error_ = tx_error_;
  error_.clear();
  if (tx_closed_ || !state_) {
    error_ = "seal() after the sending side was closed (a final message was sent)";
    return ChannelStatus::kClosed;
  }
  if (plaintext.size() > kMaxPlaintext) {
    error_ = "plaintext of " + std::to_string(plaintext.size()) + " bytes, limit " + std::to_string(kMaxPlaintext);
    return ChannelStatus::kTooLarge;
  }
  frame.resize(plaintext.size() + kSealOverhead);
  unsigned long long len = 0;
  const unsigned char tag =
      final ? crypto_secretstream_xchacha20poly1305_TAG_FINAL : crypto_secretstream_xchacha20poly1305_TAG_MESSAGE;
  crypto_secretstream_xchacha20poly1305_push(&state_->tx, reinterpret_cast<unsigned char*>(frame.data()), &len,
                                             reinterpret_cast<const unsigned char*>(plaintext.data()),
                                             plaintext.size(), nullptr, 0, tag);
  frame.resize(static_cast<size_t>(len));
  ++sealed_;
  if (final) tx_closed_ = true;
  return ChannelStatus::kOk;
}

ChannelStatus SecureChannel::open(std::span<const std::byte> frame, std::vector<std::byte>& plaintext) {
  last_was_seal_.store(false, std::memory_order_relaxed);
  std::string& error_ = rx_error_;
  error_.clear();
  plaintext.clear();
  const auto close_with = [this, &error_](ChannelStatus status, std::string message) {
    rx_closed_ = true;
    error_ = std::move(message);
    return status;
  };
  if (rx_closed_ || !state_) {
    error_ = "open() after the receiving side was closed (by a bad or a final frame)";
    return ChannelStatus::kClosed;
  }
  if (!have_peer_header_) {
    if (frame.size() != kStreamHeaderBytes ||
        crypto_secretstream_xchacha20poly1305_init_pull(
            &state_->rx, reinterpret_cast<const unsigned char*>(frame.data()), rx_key_.data()) != 0) {
      return close_with(ChannelStatus::kBadFrame, "the peer's first frame is not a stream header (" +
                                                      std::to_string(frame.size()) + " bytes, expected " +
                                                      std::to_string(kStreamHeaderBytes) + ")");
    }
    sodium_memzero(rx_key_.data(), rx_key_.size());  // the pull state holds what it needs
    have_peer_header_ = true;
    return ChannelStatus::kHeader;
  }
  if (frame.size() > kMaxPlaintext + kSealOverhead) {
    return close_with(ChannelStatus::kTooLarge, "encrypted frame of " + std::to_string(frame.size()) +
                                                    " bytes, limit " + std::to_string(kMaxPlaintext + kSealOverhead));
  }
  if (frame.size() < kSealOverhead) {
    return close_with(ChannelStatus::kBadFrame, "encrypted frame of " + std::to_string(frame.size()) +
                                                    " bytes is shorter than its " + std::to_string(kSealOverhead) +
                                                    "-byte tag (truncated)");
  }
  plaintext.resize(frame.size() - kSealOverhead);
  unsigned long long len = 0;
  unsigned char tag = 0;
  if (crypto_secretstream_xchacha20poly1305_pull(&state_->rx, reinterpret_cast<unsigned char*>(plaintext.data()),
                                                 &len, &tag, reinterpret_cast<const unsigned char*>(frame.data()),
                                                 frame.size(), nullptr, 0) != 0) {
    plaintext.clear();
    return close_with(ChannelStatus::kBadFrame,
                      "decryption failed: the frame was tampered with, truncated, reordered or replayed");
  }
  plaintext.resize(static_cast<size_t>(len));
  ++opened_;
  if (tag == crypto_secretstream_xchacha20poly1305_TAG_FINAL) {
    rx_closed_ = true;
    return ChannelStatus::kFinal;
  }
  return ChannelStatus::kOk;
}

}  // namespace ballu::sync

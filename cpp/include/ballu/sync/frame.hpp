// Framing of the sync link's TCP stream: each frame is a u32 little-endian length, then that many bytes.
//
// TCP delivers a byte stream, so recv() returns any split of it: half a length, three frames and a half, one
// byte. FrameReader is an incremental parser fed exactly what recv() returned; pop() yields complete payloads
// in order. Its correctness argument is local: bytes are appended in arrival order, a frame is taken only when
// its 4 length bytes and all `length` payload bytes are buffered, and the length is checked against the limit
// as soon as its 4 bytes are there -- before any payload is buffered -- so a peer cannot make the reader
// buffer more than max_frame + 4 bytes beyond the frames already complete, whatever it sends.
//
// A length above the limit (or 0 when empty frames are not allowed) is a protocol error: the reader stops
// (sticky status; it refuses further input, since nothing after a bad length can be framed) and the daemon
// drops the connection. truncated_at_eof() tells the daemon, when recv() returned 0, whether the peer closed
// in the middle of a frame (an error worth reporting) or between frames (a clean close).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace ballu::sync {

inline constexpr size_t kFrameHeaderBytes = 4;
// The largest payload: a 1 MiB plaintext record batch plus the secure channel's overhead (secure_channel.hpp).
inline constexpr size_t kMaxFrame = (size_t{1} << 20) + 64;

enum class FrameStatus {
  kOk,         // consumed (complete frames may be ready in pop())
  kOversized,  // a length above the limit: the reader refuses further input
  kEmpty,      // a zero length where empty frames are not allowed: the reader refuses further input
};

class FrameReader {
 public:
  explicit FrameReader(size_t max_frame = kMaxFrame, bool allow_empty = false) noexcept
      : max_frame_(max_frame), allow_empty_(allow_empty) {}

  // Feeds the bytes recv() returned. After an error every call returns that error and ignores its input.
  FrameStatus push(std::span<const std::byte> data);
  // The next complete payload, in arrival order (also after an error: frames completed before it).
  std::optional<std::vector<std::byte>> pop();

  FrameStatus status() const noexcept { return status_; }
  bool failed() const noexcept { return status_ != FrameStatus::kOk; }
  // "oversized frame: N bytes, limit M" / "empty frame (length 0)"; empty while ok.
  const std::string& error() const noexcept { return error_; }
  // Call when recv() returned 0: true if the peer closed mid-frame (bytes of an incomplete frame are buffered).
  bool truncated_at_eof() const noexcept { return length_.has_value() || !partial_.empty(); }
  size_t ready() const noexcept { return ready_.size(); }
  size_t max_frame() const noexcept { return max_frame_; }

 private:
  size_t max_frame_;
  bool allow_empty_;
  FrameStatus status_ = FrameStatus::kOk;
  std::string error_;
  std::vector<std::byte> partial_;  // the bytes of the incomplete frame at the end of the stream
  std::optional<uint32_t> length_;  // its length, once its 4 length bytes arrived (and were checked)
  std::deque<std::vector<std::byte>> ready_;
};

// Appends one frame (length + payload) to `out`. The payload must not exceed kMaxFrame (throws
// ballu::bus::Error(kInvalidArgument) if it does: a bug of the caller, which checks sizes before sealing).
void append_frame(std::vector<std::byte>& out, std::span<const std::byte> payload);

}  // namespace ballu::sync
